"""How far a parameter step moves the image's edges, in pixels.

Adam's steps are a fixed fraction of each parameter's range (``lr`` in
range-normalised units), whatever the image: a ring centre with range
[0, 2] at 120 pixels of height moves 2.4 pixels per step, more than half
of a 3.3-pixel half-width.  ``edge_motion`` measures, from two noiseless
renders, how many pixels the edges moved between them; the optimiser
(``adelta.fit.problem.Problem.step_caps``) renders each free Dirac component moved by
one nominal step and caps that component's step so that no edge moves
more than ``MAX_EDGE_PX`` pixels per iteration.

The measure: F, the pixels whose colour changed (by more than a quarter of
the largest change, so that smooth shading does not count); E, the pixels
of the first render that differ from a 4-neighbour by as much (edge
pixels, on both sides of each edge).  An edge of length L moved by
d >= 1 pixel flips a band of L * d pixels, and the edge pixels next to
that band are the 2 L pixels on both sides of its old position, so
``d = 2 |F| / |E near F|``.  Below a pixel the estimate saturates at
about 0.5-1 (a pixel either flips or not), which is all a cap needs: it
only has to tell "at most about a pixel" from "several pixels".
"""

from __future__ import annotations

import numpy as np

MAX_EDGE_PX = 1.0   # pixels an edge may move in one step
CHANGE_FRACTION = 0.25


def _dilate(mask: np.ndarray) -> np.ndarray:
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    return out


def _edge_pixels(img: np.ndarray, threshold: float) -> np.ndarray:
    edge = np.zeros(img.shape[:2], dtype=bool)
    dy = np.abs(np.diff(img, axis=0)).max(axis=-1) > threshold
    dx = np.abs(np.diff(img, axis=1)).max(axis=-1) > threshold
    edge[1:] |= dy
    edge[:-1] |= dy
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    return edge


def edge_motion(before: np.ndarray, after: np.ndarray) -> float:
    """Pixels the edges of ``before`` (HxWx3) moved to give ``after``
    (see the module docstring); 0.0 when nothing visible changed or no
    edge of ``before`` is involved."""
    change = np.abs(np.asarray(after, dtype=np.float64) - np.asarray(before, dtype=np.float64)).max(axis=-1)
    biggest = float(change.max()) if change.size else 0.0
    if not np.isfinite(biggest) or biggest <= 1e-6:
        return 0.0
    threshold = CHANGE_FRACTION * biggest
    flipped = change > threshold
    near = int((_edge_pixels(np.asarray(before, dtype=np.float64), threshold) & _dilate(flipped)).sum())
    if near == 0:
        return 0.0
    return 2.0 * float(flipped.sum()) / near
