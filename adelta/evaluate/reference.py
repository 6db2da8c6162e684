"""Independent references for gradient maps: supersampled central differences.

The Aδ gradient of a pixel is the derivative of its pre-filtered value; a
k x k-supersampled render box-filters each pixel, so the central difference
of two such renders (parameter moved by +-h) estimates the same quantity
without any of the gradient rules.  Tests and benchmarks compare maps with
it after a 3x3 blur (``box3``), which averages out where along a pixel
pair each method puts an edge's Dirac term.
"""

from __future__ import annotations

import math

import numpy as np


def supersampled_difference(shader, comp: str, size, k: int = 8, h: float = 2e-2,
                            backend: str = "opencl", jitter: int = 1) -> np.ndarray:
    """Central difference (step ``h``, in the component's own units) of the
    k x k-supersampled render's R+G+B at the file's parameters: HxW
    float64, top row first.

    With ``jitter`` M > 1 each render is the mean of M renders whose
    sub-samples are shifted by the points of a rank-1 lattice over one
    sub-sample's square (``lattice_offsets``): k*M sample positions along
    each axis.  An edge aligned with the sample grid (a box's side seen
    face on) moves across whole columns of sub-samples at once, so the
    difference of a plain k x k render is quantised: off by up to
    1/(2 k v h) of the edge's term for an edge moving v pixels per unit
    (with k = 6 and a move of 0.2 px, 40%); the lattice divides that by M."""
    from adelta.evaluate.metric import OX, OY, jittered

    base = shader.layout.init_vector()
    e = np.zeros_like(base)
    e[shader.layout.component(comp)] = h
    w, hh = size[0] * k, size[1] * k
    if jitter > 1:
        evaluator = shader.evaluator((w, hh), backend, program=jittered(shader.program))

    def image(v):
        if jitter <= 1:
            im = shader.render((w, hh), v, backend=backend).astype(np.float64)
        else:
            im = 0.0
            for ox, oy in lattice_offsets(jitter):
                im = im + evaluator.render(shader.values(v), uniforms={OX: ox, OY: oy}, image_dtype=np.float64)
            im = im / jitter
        return im.reshape(size[1], k, size[0], k, -1).mean(axis=(1, 3)).sum(-1)
    return (image(base + e) - image(base - e)) / (2 * h)


def lattice_offsets(m: int) -> list[tuple[float, float]]:
    """m points of a rank-1 (Korobov) lattice in [-0.5, 0.5)^2, centred on
    0: every one of m columns and m rows holds one point."""
    a = max(1, round(m * 0.618034)) if m > 2 else 1
    while math.gcd(a, m) != 1:
        a += 1
    return [((i + 0.5) / m - 0.5, ((i * a) % m + 0.5) / m - 0.5) for i in range(m)]


def box3(a: np.ndarray) -> np.ndarray:
    """3x3 box blur, edges repeated."""
    p = np.pad(a, 1, mode="edge")
    h, w = a.shape
    return sum(p[i:i + h, j:j + w] for i in range(3) for j in range(3)) / 9.0
