"""Pruning ``@prunable`` blocks after a fit (the paper's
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
"""

from __future__ import annotations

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


def prune_blocks(shader, vec, target: np.ndarray, size, backend: str = "numpy", time: float = 0.0,
                 fp64: bool = False, tolerance: float = TOLERANCE) -> PruneResult:
    """Try removing each ``@prunable`` block of ``shader`` (loaded from a
    file); ``target`` is HxWx3 top row first."""
    from adelta.api import Shader
    target = np.asarray(target, dtype=np.float64)

    def loss_of(s) -> float:
        return l2(s.render(size, vec, backend=backend, time=time, fp64=fp64), target)

    base = loss_of(shader)
    labels = [label for label, _ in shader.prunable]
    kept_out: list[str] = []
    current, current_loss = shader, base
    if not np.isfinite(base):
        return PruneResult([], shader, base, base)
    limit = base * (1.0 + tolerance) + ABSOLUTE
    for label in labels:
        try:
            candidate = Shader.load(shader.source.path, pruned=frozenset(kept_out + [label]))
        except AdeltaError:
            continue
        if candidate.layout.component_names != shader.layout.component_names:
            continue
        loss = loss_of(candidate)
        if np.isfinite(loss) and loss <= limit:
            kept_out.append(label)
            current, current_loss = candidate, loss
    return PruneResult(kept_out, current, current_loss, base)
