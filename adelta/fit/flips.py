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
MAX_SWEEPS = 4
MAX_CANDIDATES = 24
PAIR_BEAM = 6        # single moves (the lowest L2 each, of distinct components) a pair starts from ...
SIDE_TOL = 0.15      # ... among those that change the image and raise the L2 by at most 15%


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
                                 problem.config.backend, problem.config.time, uniforms=problem.switches)
    out = [int(i) for i in problem.rv if int(i) not in gone and not sampled.get(int(i), True)]
    return np.array(out[:MAX_CANDIDATES], dtype=int)


def _single_moves(problem, theta, comps, ctx):
    """(L2, component, value, image) of every single move of ``comps``
    from ``theta`` (``MOVES`` both ways, clipped into the range)."""
    out = []
    for i in comps:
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
                out.append((problem.l2.value(img), int(i), float(v), img))
    return out


def _moved(theta, i, v):
    out = theta.copy()
    out[i] = v
    return out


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
        comps = candidates(problem, theta)
        singles = _single_moves(problem, theta, comps, ctx)
        goal = loss * (1.0 - IMPROVE_TOL)
        found = min(singles, key=lambda m: m[0], default=None)
        path = None
        if found is not None and found[0] < goal:
            path = [found]
        else:
            # pairs: a flip that puts one order right and another wrong costs about nothing;
            # from the best such moves (one per component), a second move
            side = {}
            for m in sorted(singles, key=lambda m: m[0]):
                if m[0] != loss and m[0] <= loss * (1.0 + SIDE_TOL) and m[1] not in side:
                    side[m[1]] = m
            for first in list(side.values())[:PAIR_BEAM]:
                start = _moved(theta, first[1], first[2])
                second = min(_single_moves(problem, start, [i for i in comps if i != first[1]], ctx),
                             key=lambda m: m[0], default=None)
                if second is not None and second[0] < goal and (path is None or second[0] < path[-1][0]):
                    path = [first, second]
        if path is None:
            break
        for m in path:
            theta = _moved(theta, m[1], m[2])
            moved.append(names[m[1]])
        loss, best_img = path[-1][0], path[-1][3]
    return theta, loss, best_img, moved
