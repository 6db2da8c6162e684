"""Independent references for gradient maps: supersampled central differences.

The Aδ gradient of a pixel is the derivative of its pre-filtered value; a
k x k-supersampled render box-filters each pixel, so the central difference
of two such renders (parameter moved by +-h) estimates the same quantity
without any of the gradient rules.  Tests and benchmarks compare maps with
it after a 3x3 blur (``box3``), which averages out where along a pixel
pair each method puts an edge's Dirac term.
"""

from __future__ import annotations

import numpy as np


def supersampled_difference(shader, comp: str, size, k: int = 8, h: float = 2e-2,
                            backend: str = "opencl") -> np.ndarray:
    """Central difference (step ``h``, in the component's own units) of the
    k x k-supersampled render's R+G+B at the file's parameters: HxW
    float64, top row first."""
    base = shader.layout.init_vector()
    e = np.zeros_like(base)
    e[shader.layout.component(comp)] = h

    def image(v):
        im = shader.render((size[0] * k, size[1] * k), v, backend=backend).astype(np.float64)
        return im.reshape(size[1], k, size[0], k, -1).mean(axis=(1, 3)).sum(-1)
    return (image(base + e) - image(base - e)) / (2 * h)


def box3(a: np.ndarray) -> np.ndarray:
    """3x3 box blur, edges repeated."""
    p = np.pad(a, 1, mode="edge")
    h, w = a.shape
    return sum(p[i:i + h, j:j + w] for i in range(3) for j in range(3)) / 9.0
