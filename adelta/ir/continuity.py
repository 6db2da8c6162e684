"""Continuity analysis of a forward program (paper sections 4.1, 4.2, 6.2).

For every IR value it computes:

``disc``   the value statically depends on a discontinuous operation
           (a comparison, a piecewise-constant function such as ``floor``,
           or the branch cut of ``atan(y, x)``); ``min``/``max``/``abs``
           are continuous and do not make their result discontinuous;
``xdep``   the value depends on the sampling axes (``fragCoord``) or on the
           per-pixel noise of random variables;
``pdep``   which parameter components it depends on (a bit set).

*Dirac parameters* are the parameters that the operands of any
discontinuity depend on.  The gradient transform uses ``disc`` and
``xdep`` to choose between the AD rule (statically differentiable values)
and the paper's sampled rules.
"""

from __future__ import annotations

from dataclasses import dataclass

from adelta.ir.ops import Op, OPS, COMPARES, JUMPS
from adelta.ir.program import Program

DISCONTINUITY_SOURCES = COMPARES | JUMPS | {Op.ATAN2}


@dataclass
class Continuity:
    disc: list[bool]
    xdep: list[bool]
    pdep: list[int]
    dirac_mask: int  # bit i set: parameter component i is a Dirac parameter component
    sources: list[int]  # instructions that are discontinuities

    def is_dirac_component(self, i: int) -> bool:
        return bool(self.dirac_mask >> i & 1)

    def notes(self, program: Program) -> dict[int, str]:
        """Per-instruction annotations for the IR dump."""
        out = {}
        for k, ins in enumerate(program.instrs):
            marks = []
            if k in self._source_set():
                marks.append("discontinuity")
            elif self.disc[k]:
                marks.append("disc")
            if self.xdep[k] and ins.op not in (Op.COORD, Op.NOISE):
                marks.append("x")
            if ins.op is Op.PARAM and isinstance(ins.attr, int) and self.is_dirac_component(ins.attr):
                marks.append("dirac")
            if marks:
                out[k] = "[" + " ".join(marks) + "]"
        return out

    def _source_set(self):
        cache = getattr(self, "_sources_cache", None)
        if cache is None:
            cache = set(self.sources)
            self._sources_cache = cache
        return cache


def analyse(program: Program) -> Continuity:
    n = len(program.instrs)
    disc = [False] * n
    xdep = [False] * n
    pdep = [0] * n
    dirac = 0
    sources = []
    for k, ins in enumerate(program.instrs):
        op = ins.op
        if op is Op.PARAM:
            pdep[k] = 1 << ins.attr
            continue
        if op in (Op.COORD, Op.NOISE):
            xdep[k] = True
            continue
        if not ins.args:
            continue
        d = False
        x = False
        p = 0
        for a in ins.args:
            d = d or disc[a]
            x = x or xdep[a]
            p |= pdep[a]
        if op in DISCONTINUITY_SOURCES:
            if op in COMPARES and all(program.instrs[a].type == "b" for a in ins.args):
                pass  # comparing bools only propagates their discontinuity
            else:
                sources.append(k)
                dirac |= p
            d = True
        disc[k] = d
        xdep[k] = x
        pdep[k] = p
    return Continuity(disc, xdep, pdep, dirac, sources)


def dirac_components(program: Program) -> set[int]:
    mask = analyse(program).dirac_mask
    return {i for i in range(mask.bit_length()) if mask >> i & 1}


KINDS = {op: info.kind for op, info in OPS.items()}
