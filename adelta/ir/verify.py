"""IR verifier: structural and type invariants of a Program.

``verify`` checks one program.  ``checked`` is what the passes call on each
program they return (``adelta.ir.passes``: dead-code elimination, rebuild,
specialisation, so also lowering, the gradient transform, random variables
and the kernels' class and axis specialisations, which end in them): it
verifies when checking is on, which the test suite turns on for every test
(``tests/conftest.py``) and ``adelta compile --verify`` for one compile;
``ADELTA_VERIFY=1`` in the environment turns it on for any run.  A program
whose meta says ``stage: gradient`` is checked as a gradient program, any
other as a forward one.
Rules: every operand is defined before use (SSA order); arities match the
op table; operand types are allowed for the op; the recorded result type is
what the op's type rule gives; leaves carry the attribute they need;
outputs refer to existing values; ``nb`` appears only where the stage
allows it (gradient programs; of any value there: the jump-class word is
computed after the forward part and read at the neighbours too).
"""

from __future__ import annotations

import os

from adelta.ir.ops import Op, OPS
from adelta.ir.program import Program

_checking = [os.environ.get("ADELTA_VERIFY", "") not in ("", "0")]
_count = [0]


def set_checking(on: bool) -> None:
    """Turn verification of every pass's result on or off (process-wide)."""
    _checking[0] = bool(on)


def checking() -> bool:
    return _checking[0]


def verified_count() -> int:
    """How many programs ``checked`` has verified in this process."""
    return _count[0]


def stage_of(program: Program) -> str:
    """The stage a program is checked as: its meta's ``stage`` (the
    gradient transform records "gradient"; the passes and specialisations
    copy the meta on)."""
    return "gradient" if program.meta.get("stage") == "gradient" else "forward"


def checked(program: Program) -> Program:
    """``program``, verified first when checking is on (see the module
    docstring); the passes return through it."""
    if _checking[0]:
        verify(program, stage_of(program))
        _count[0] += 1
    return program


class VerifyError(AssertionError):
    pass


def _check_operand_types(op, types):
    allowed = OPS[op].operands
    if allowed in ("", "any"):
        if op is Op.SELECT:
            return types[0] == "b" and types[1] == types[2]
        if op in (Op.EQ, Op.NE):
            return types[0] == types[1]
        return True
    if allowed == "fi":
        return all(t == types[0] for t in types) and types[0] in ("f", "i")
    return all(t == allowed for t in types)


def verify(program: Program, stage: str = "forward") -> None:
    """Raise VerifyError naming the first broken rule, instruction and op."""
    n = len(program.instrs)
    if len(program.spans) != n:
        raise VerifyError(f"{len(program.spans)} spans for {n} instructions")
    for k, ins in enumerate(program.instrs):
        info = OPS.get(ins.op)
        if info is None:
            raise VerifyError(f"%{k}: unknown op {ins.op}")
        if len(ins.args) != info.arity:
            raise VerifyError(f"%{k}: {ins.op.value} takes {info.arity} operands, has {len(ins.args)}")
        for a in ins.args:
            if not (0 <= a < k):
                raise VerifyError(f"%{k}: {ins.op.value} reads %{a} before it is defined")
        types = tuple(program.instrs[a].type for a in ins.args)
        if ins.args and not _check_operand_types(ins.op, types):
            raise VerifyError(f"%{k}: {ins.op.value} does not take operands of types {types}")
        expected = info.result(types) if ins.args else None
        if ins.args and expected != ins.type:
            raise VerifyError(f"%{k}: {ins.op.value} gives {expected}, recorded {ins.type}")
        if ins.type not in ("f", "i", "b"):
            raise VerifyError(f"%{k}: bad type {ins.type!r}")
        if ins.op is Op.CONST and ins.attr is None:
            raise VerifyError(f"%{k}: const without a value")
        if ins.op in (Op.PARAM, Op.COORD, Op.UNIFORM, Op.NOISE, Op.SEED) and ins.attr is None:
            raise VerifyError(f"%{k}: {ins.op.value} without its attribute")
        if ins.op is Op.NB:
            if stage != "gradient":
                raise VerifyError(f"%{k}: nb outside a gradient program")
            if ins.attr not in (0, 1, 2, 3):
                raise VerifyError(f"%{k}: nb with bad direction {ins.attr!r}")
            if program.instrs[ins.args[0]].op is Op.SEED:
                raise VerifyError(f"%{k}: nb of a seed")
        if stage == "forward" and ins.op is Op.SEED:
            raise VerifyError(f"%{k}: seed in a forward program")
    names = set()
    for name, v in program.outputs:
        if not (0 <= v < n):
            raise VerifyError(f"output {name} refers to %{v}, which does not exist")
        if name in names:
            raise VerifyError(f"output {name} defined twice")
        names.add(name)
