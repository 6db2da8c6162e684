"""Flip search: the discrete move of a fit along the components the image
grid does not sample (see ``adelta.fit.optimize``).

Once a restart's random-variable noise has decayed, a discontinuity that
no pixel pair straddles has no edge on the grid: a depth order that is
wrong over a whole overlap (one square in front of the other, a crossing of
two rings with the wrong one over), a visibility choice, a discrete
selection.  Neither Aδ nor any other gradient of the noiseless image can
flip it back: the loss is flat along that component until the flip.  The
flip search looks for the flip directly, where Aδ's own sampling test
(``adelta.sampling.sampled_components``) says the grid cannot:

1. At the point given (a restart's best), the free Dirac components that
   get random variables and that the fit still draws (not only read by a
   dropped ``@prunable`` block) are tested; the *unsampled* ones are the
   candidates (the first ``MAX_CANDIDATES`` of them in the layout's
   order).
2. Each candidate is moved alone, both ways, by each fraction of
   ``MOVES`` of its range width (clipped into the range), and the
   noiseless image is rendered at the fit's size: a move that changes no
   pixel costs one render and says nothing, a move past a flip changes
   the whole region that the order decides.
3. The move with the lowest full-resolution L2 is kept when that L2 is
   below the point's by more than ``IMPROVE_TOL`` (0.1%); then the search
   sweeps again from the new point (at most ``MAX_SWEEPS`` sweeps), since
   one flip can make another one pay.

A move is kept only when it lowers the L2 itself, so the search never
makes a fit worse; the fit goes on from the point it returns (the
gradient then refines what the flip moved).  Cost per sweep: two gradient
passes at the fit's size (the sampling test) and ``2 * len(MOVES)``
renders per candidate.
"""

from __future__ import annotations

import numpy as np

from adelta.fit.config import NonFiniteError
from adelta.fit.schedule import IMPROVE_TOL

# fractions of a component's range width, each tried both ways: geometric, 1.5x apart, so that a
# flip whose window is narrower than a step of sampling.LADDER is still met
MOVES = tuple(round(0.01 * 1.5 ** k, 4) for k in range(12))   # 0.01 .. 0.86
MAX_SWEEPS = 3
MAX_CANDIDATES = 24


def candidates(problem, theta) -> np.ndarray:
    """The free components whose discontinuities the grid does not sample
    at ``theta`` (the fit's uniforms: its dropped blocks stay dropped)."""
    from adelta.sampling import sampled_components
    if problem.rv.size == 0:
        return np.zeros(0, dtype=int)
    gone = set(problem.dropped_components().tolist()) if problem.pruned else set()
    # the test over all of ``problem.rv``: the programs the restart's first analysis built (a
    # subset would build, and compile, programs of its own)
    sampled = sampled_components(problem.shader, (problem.width, problem.height), theta, problem.rv,
                                 problem.config.backend, problem.config.time, uniforms=problem.uniforms)
    out = [int(i) for i in problem.rv if int(i) not in gone and not sampled.get(int(i), True)]
    return np.array(out[:MAX_CANDIDATES], dtype=int)


def flip_search(problem, theta, loss: float, ctx=(0, 0)):
    """Search for flips from ``theta`` (whose noiseless L2 is ``loss``).
    Returns ``(theta, loss, image, moved)``: the point reached, its L2 and
    noiseless image (None when nothing moved) and the names of the
    components moved, in order; ``theta`` itself when no move lowers the
    L2."""
    theta = np.asarray(theta, dtype=np.float64)
    names = problem.layout.component_names
    best_img, moved = None, []
    for _ in range(MAX_SWEEPS):
        found = None   # (loss, theta, image, component)
        for i in candidates(problem, theta):
            width = problem.width_norm[i]
            for f in MOVES:
                for sign in (1.0, -1.0):
                    v = min(max(theta[i] + sign * f * width, problem.range_lo[i]), problem.range_hi[i])
                    if v == theta[i]:
                        continue
                    trial = theta.copy()
                    trial[i] = v
                    try:
                        img = problem.render(trial, ctx=ctx)
                    except NonFiniteError:
                        continue   # a point the fit may never visit
                    value = problem.l2.value(img)
                    if value < loss * (1.0 - IMPROVE_TOL) and (found is None or value < found[0]):
                        found = (value, trial, img, int(i))
        if found is None:
            break
        loss, theta, best_img, i = found
        moved.append(names[i])
    return theta, loss, best_img, moved
