"""Pruning ``@prunable`` blocks during and after a fit (the paper's
``EliminateIfUnused()``, section 8.2.1).

Greedily, in source order, each labelled block is tried: the shader is
recompiled without it (and without the blocks already removed), rendered at
the fitting size with the fitted parameters, and the block stays removed
when the L2 against the target rises by no more than ``tolerance`` (1%)
relative to the unpruned fit's L2 (plus 1e-12 absolute, so that an exact
fit can still drop blocks that draw nothing).  Comparing every candidate
with the unpruned L2, not with the previous step's, keeps the total rise
within the tolerance however many blocks go.  A candidate that fails to
compile, changes the parameter layout or renders NaN/Inf is kept.

During a fit (``adelta.fit.optimize``), ``best_first_prune`` runs
between cycles of stages at the restart's best point, on two measures:
the L2 and the whole multi-scale loss (``adelta.fit.loss.PyramidLoss``,
all nine terms).  A block whose removal raises neither (a ring that left
the canvas, one hidden behind others or duplicating one, one drawing
where the target has nothing, one the first cycle left off every target
ring) is dropped for the rest of that restart, and later stages fit
without it (the fit's programs are built ``switchable``: a dropped
block's switch is a uniform, so that dropping one compiles nothing).
Best first: each round removes the block whose removal lowers the
measures most (the sum of their relative changes), so that spare rings go
before a ring that only looks spare because of them.  Measured on
celtic6 (six rings) with ``corpus/celtic_knot.adsl`` (ten) at 128x128, 4
restarts, 60 s: requiring every one of the nine terms not to rise never
dropped a ring at a restart's best point (final L2 0.112, after the
after-fit pruning); the two measures dropped four rings in restart 0
(L2 0.0193) and 1-5 in the others.  A ring that is still off its
target ring by a fraction of a band width when a cycle ends can go too
(its removal lowers both measures on thin strokes).
``prune_blocks`` after the fit starts from the blocks the best
restart dropped (``already``).  It declines (prunes nothing further,
``PruneResult.declined``; ``fit`` warns) when the fit's L2 is above that
of the empty picture: every block removed, where that leaves no Dirac
parameter read (nothing fitted drawn).  Then each removal lowers the L2
down to the empty picture, which would replace the fit's result by
nothing (a failed FD or SPSA fit of ``corpus/celtic_knot.adsl`` to a
knot ended as a blank canvas).  Where the blocks sit on a fitted
picture of their own (a spare block over a non-prunable shape) the rule
is the usual one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from adelta.diagnostics import AdeltaError
from adelta.fit.loss import l2

TOLERANCE = 0.01
ABSOLUTE = 1e-12
@dataclass
class PruneResult:
    pruned: list[str]      # labels removed, in source order
    shader: object         # the shader compiled without them
    loss: float            # its L2
    base_loss: float       # the unpruned shader's L2
    empty_loss: float = float("nan")   # the L2 with every block removed, where that draws nothing fitted
    declined: bool = False  # nothing tried: the fit is worse than that empty picture


def greedy_prune(shader, loss_of, base: float, tolerance: float = TOLERANCE, already=(),
                 load=None):
    """Greedy removal of ``shader``'s ``@prunable`` blocks in source order,
    beyond the labels ``already`` removed (whose L2 is ``base``): each
    candidate (``load(frozenset of labels)``, default ``Shader.load`` of
    the shader's file) stays removed when ``loss_of(candidate)`` is finite
    and at most ``base * (1 + tolerance) + ABSOLUTE`` (``loss_of`` and
    ``base`` may be arrays of measures: every one must hold).  Returns (labels
    removed, ``already`` first; their shader or None when nothing more was
    removed; its L2)."""
    from adelta.api import Shader
    if load is None:
        def load(labels):
            return Shader.load(shader.source.path, pruned=labels)
    kept_out = list(already)
    current, current_loss = None, base
    base = np.asarray(base, dtype=np.float64)
    if not np.isfinite(base).all():
        return kept_out, None, base
    limit = base * (1.0 + tolerance) + ABSOLUTE
    for label, _ in shader.prunable:
        if label in kept_out:
            continue
        try:
            candidate = load(frozenset(kept_out + [label]))
        except AdeltaError:
            continue
        if candidate.layout.component_names != shader.layout.component_names:
            continue
        loss = np.asarray(loss_of(candidate), dtype=np.float64)
        if np.isfinite(loss).all() and (loss <= limit).all():
            kept_out.append(label)
            current, current_loss = candidate, loss
    return kept_out, current, current_loss


def best_first_prune(labels, loss_of, base, already=()):
    """Best-first removal of the blocks ``labels`` beyond ``already``
    (whose measures are ``base``): each round tries every label not yet
    removed (``loss_of(frozenset of removed labels)``: an array of
    measures, each must not rise above the current one) and removes the
    one whose measures fall most, summed relative to the current ones;
    until none passes.  Returns (labels removed, ``already`` first; their
    measures)."""
    kept_out = list(already)
    current = np.asarray(base, dtype=np.float64)
    if not np.isfinite(current).all():
        return kept_out, current
    while True:
        best = None
        for label in labels:
            if label in kept_out:
                continue
            loss = np.asarray(loss_of(frozenset(kept_out + [label])), dtype=np.float64)
            if not (np.isfinite(loss).all() and (loss <= current + ABSOLUTE).all()):
                continue
            gain = float(np.sum((loss - current) / np.maximum(current, ABSOLUTE)))
            if best is None or gain < best[0]:
                best = (gain, label, loss)
        if best is None:
            return kept_out, current
        kept_out.append(best[1])
        current = best[2]


def prune_blocks(shader, vec, target: np.ndarray, size, backend: str = "numpy", time: float = 0.0,
                 fp64: bool = False, tolerance: float = TOLERANCE, already=()) -> PruneResult:
    """Try removing each ``@prunable`` block of ``shader`` (loaded from a
    file, every block in) beyond the labels ``already`` removed during the
    fit; ``target`` is HxWx3 top row first.  The tolerance is relative to
    the L2 with ``already`` removed."""
    from adelta.api import Shader
    target = np.asarray(target, dtype=np.float64)

    def loss_of(s) -> float:
        return l2(s.render(size, vec, backend=backend, time=time, fp64=fp64), target)

    start = shader
    if already:
        start = Shader.load(shader.source.path, pruned=frozenset(already))
    base = loss_of(start)
    empty = math.nan
    try:
        nothing = Shader.load(shader.source.path, pruned=frozenset(label for label, _ in shader.prunable))
        # "empty": no block left and nothing geometric drawn (no Dirac parameter read)
        if nothing.layout.component_names == shader.layout.component_names and not nothing.dirac_components:
            empty = loss_of(nothing)
    except AdeltaError:
        pass
    if math.isfinite(empty) and empty < base - ABSOLUTE:
        # the fit is worse than drawing no block at all: every removal would "improve" it,
        # down to the empty picture, which says nothing about which blocks the fit uses
        return PruneResult(list(already), start, float(base), base, empty, declined=True)
    labels, current, loss = greedy_prune(shader, loss_of, base, tolerance, already)
    return PruneResult(labels, current if current is not None else start, float(loss), base, empty)
