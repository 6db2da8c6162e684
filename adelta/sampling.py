"""Per-parameter default random-variable scales (paper section 7.2).

Aδ finds a discontinuity only where two neighbouring pixels branch
differently.  A parameter whose edges lie in the image (a centre, a
radius) is sampled by the image grid; a depth order (``z1 > z2`` with the
same margin at every pixel), a visibility choice or a discrete selection
is not: no pixel's branch changes when it moves a little, its gradient is
exactly 0, and random variables of 5% of the range do not help when the
comparison is 30% of the range away from flipping.

The rule, for each free Dirac component i (not one a ray march depends on,
paper D.4), at the current parameters and the image size:

Sampled?
    One noiseless Aδ gradient pass and one AD pass over all those
    components (seeds of one: d(R+G+B)/d theta_i per pixel).  Their
    difference is the discontinuity part of the gradient; the component
    is *sampled* when its total magnitude over the image, times the
    component's range width (the image change of a range-wide move), is at
    least ``SAMPLED_FRACTION`` of the largest component's.  Not merely
    non-zero: a depth test ``za > best`` whose ``best`` jumps at another
    shape's edge picks up a small spurious term there (0.6 against 1300
    for a centre on three 40x40 discs) while its own flip is never seen.  A sampled component keeps the small
    default, ``DEFAULT_RV_SCALE`` of its range.

How far to a flip?
    For an unsampled component, forward renders with theta_i moved by each
    fraction of ``LADDER`` of its range, both ways (clipped into the range):
    a pixel's needed move is the smallest move that changed its colour (by
    more than ``CHANGE_TOL``), over the pixels some move changed (where the
    parameter matters).  The move is the ``QUANTILE`` of those needed moves,
    and the scale is ``SAFETY`` times it (noise u * scale, u in [-0.5, 0.5),
    then reaches past the move at about half the pixels of that quantile),
    at least the small default and at most ``MAX_FRACTION`` of the range.
    A component no move in reach changes keeps the small default.

Cost: two gradient passes at the image size plus ``2 * len(LADDER)``
renders per unsampled component at most ``LADDER_MAX_PX`` pixels wide.  The numpy backend is the reference evaluator; ``fit`` passes
its own backend.  ``--rv-scale S`` (a global fraction) replaces the whole
rule; ``NAME=S`` replaces it for one parameter or component.
"""

from __future__ import annotations

import numpy as np

DEFAULT_RV_SCALE = 0.05  # random-variable scale as a fraction of the range width (where the grid samples)

SAMPLED_FRACTION = 1e-2
LADDER = (0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0)
CHANGE_TOL = 1e-3
QUANTILE = 0.25
SAFETY = 4.0
MAX_FRACTION = 2.0
LADDER_MAX_PX = 96


def candidates(shader, components=None) -> list[int]:
    """The components that get random variables: Dirac, not ray-marched
    (and among ``components`` when given)."""
    comps = list(shader.random_variable_components)
    if components is not None:
        keep = set(int(c) for c in components)
        comps = [i for i in comps if i in keep]
    return comps


def sampled_components(shader, size, theta, components=None, backend: str = "numpy",
                       time: float = 0.0, uniforms=None) -> dict[int, bool]:
    """For each candidate component: does the image grid sample its
    discontinuities at ``theta`` (see the module docstring)?  ``uniforms``
    are set over the shader's own (a fit's pruning switches: its dropped
    blocks stay dropped)."""
    from adelta.ir.ops import Op
    from adelta.transform.gradient import Wrt
    comps = candidates(shader, components)
    if not comps:
        return {}
    w, h = size
    ev = shader.evaluator(size, backend, time)
    wrt = [Wrt(Op.PARAM, int(i)) for i in comps]
    names = [x.name for x in wrt]
    ones = np.ones((h, w, 3))
    parts = []
    for method in ("adelta", "ad"):
        prog = shader.gradient_program(wrt, method, False)
        out = ev.gradient(prog, theta, ones, names, uniforms=uniforms, reduce=False)
        parts.append(np.stack([np.asarray(out[n], dtype=np.float64) for n in names]))
    jump = np.abs(np.nan_to_num(parts[0] - parts[1], nan=0.0, posinf=0.0, neginf=0.0))
    width = shader.range_widths()[comps]
    total = jump.reshape(len(comps), -1).sum(axis=1) * width   # image change per range-wide move
    tol = SAMPLED_FRACTION * max(float(total.max()), 1e-30)
    return {i: bool(total[k] > tol) for k, i in enumerate(comps)}


def ladder_size(size) -> tuple[int, int]:
    """The size the ladder renders at: ``size`` scaled down (aspect kept)
    to at most ``LADDER_MAX_PX`` on its long side; a needed move is in
    parameter units, so it hardly depends on the resolution."""
    w, h = size
    k = min(1.0, LADDER_MAX_PX / max(w, h))
    return max(1, round(w * k)), max(1, round(h * k))


def needed_move(shader, size, theta, component: int, backend: str = "numpy", time: float = 0.0) -> float | None:
    """The ``QUANTILE`` of the moves (parameter units) of ``component``
    that first change each pixel's colour, from renders along ``LADDER``
    (at ``ladder_size(size)``); None when no move in reach changes any
    pixel."""
    size = ladder_size(size)
    w, h = size
    ev = shader.evaluator(size, backend, time)
    theta = np.asarray(theta, dtype=np.float64)
    lo, hi = shader.layout.lo_hi()
    width = float(shader.range_widths()[component])

    def render(vec):
        return ev.render(vec, image_dtype=np.float64)

    base = render(theta)
    first = np.full((h, w), np.inf)
    for f in LADDER:
        for sign in (1.0, -1.0):
            v = theta[component] + sign * f * width
            if np.isfinite(lo[component]):
                v = min(max(v, lo[component]), hi[component])
            if v == theta[component]:
                continue
            moved = theta.copy()
            moved[component] = v
            change = np.abs(render(moved) - base).max(axis=-1)
            hit = np.nan_to_num(change, nan=0.0) > CHANGE_TOL
            first[hit & (first > abs(v - theta[component]))] = abs(v - theta[component])
    reached = first[np.isfinite(first)]
    if reached.size == 0:
        return None
    return float(np.quantile(reached, QUANTILE))


def automatic_scales(shader, size, theta, components=None, backend: str = "numpy", time: float = 0.0,
                     sampled: dict[int, bool] | None = None) -> np.ndarray:
    """Initial random-variable scale of every component (parameter units):
    the module docstring's rule on the candidate components, 0 elsewhere."""
    theta = np.asarray(theta, dtype=np.float64)
    width = shader.range_widths()
    scales = np.zeros(shader.layout.size)
    if sampled is None:
        sampled = sampled_components(shader, size, theta, components, backend, time)
    for i, is_sampled in sampled.items():
        small = DEFAULT_RV_SCALE * width[i]
        scales[i] = small
        if is_sampled:
            continue
        move = needed_move(shader, size, theta, i, backend, time)
        if move is not None:
            scales[i] = min(MAX_FRACTION * width[i], max(small, SAFETY * move))
    return scales


def initial_scales(shader, size, theta, rv_scale=None, overrides=(), components=None,
                   backend: str = "numpy", time: float = 0.0, sampled=None) -> np.ndarray:
    """What ``fit``, ``grad --random-vars`` and ``bench`` start from: a
    global ``rv_scale`` (fraction of each range) replaces the automatic
    rule for all; ``overrides`` (name, fraction) pairs replace it for those
    components."""
    if rv_scale is not None:
        scales = shader.default_scales(rv_scale, overrides)
    else:
        scales = automatic_scales(shader, size, theta, components, backend, time, sampled)
        if overrides:
            fixed = shader.default_scales(1.0, overrides)
            named = set()
            for name, _ in overrides:
                named.update(shader.components_of(name, "rv_scale"))
            for i in named:
                scales[i] = fixed[i]
    if components is not None:
        keep = np.zeros(shader.layout.size, dtype=bool)
        keep[list(components)] = True
        scales = np.where(keep, scales, 0.0)
    return scales
