"""The scalar SSA program and the builder that creates it.

A ``Program`` is a list of instructions in definition order: instruction
``k`` defines value ``k`` and reads only values ``< k``.  ``outputs`` names
the values a kernel writes (``r``, ``g``, ``b`` for a shader; gradients for
a gradient program).  Every instruction records the source span it came
from, so backends can point generated lines back to ``.adsl`` lines.

The ``Builder`` hash-conses instructions (so common subexpressions are
shared as they are built), folds constants with the reference semantics of
``adelta.ir.ops`` and applies algebraic identities that lowering relies on
to keep predicated code small (``select(true, a, b) = a``,
``and(x, false) = false``, ``x * 1 = x``...).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from adelta.diagnostics import Span, NO_SPAN
from adelta.ir.ops import Op, OPS, LEAVES, COMMUTATIVE


ORDER_COMPARISONS = frozenset({Op.EQ, Op.NE, Op.LT, Op.LE, Op.GT, Op.GE})


@dataclass(frozen=True)
class Instr:
    op: Op
    args: tuple[int, ...]
    type: str
    attr: object = None

    def key(self):
        return (self.op, self.args, self.type, self.attr)


# meta key of a lowered program (and the programs made from it): the loops
# and functions, unrolled or called more than once, that built the most of
# it, largest first (``SizeShare``s; what a "program too large" error names)
SIZE_SHARES = "size_shares"


@dataclass
class SizeShare:
    """A loop's or a function's part in building a program: instructions
    created while it ran (all its iterations or calls, nested ones
    included; before dead code was removed), and how many times it ran."""

    kind: str            # 'loop' or 'function'
    name: str            # the function's name ('' for a loop)
    span: Span
    times: int = 0       # iterations unrolled, or calls inlined
    instructions: int = 0

    def describe(self) -> str:
        if self.kind == "loop":
            return f"the loop at line {self.span.line} ({self.times} iterations unrolled)"
        return f"function '{self.name}' ({self.times} calls inlined)"


# meta key of a gradient program: its values [0, n) are the forward
# program's (the passes keep the count true as they renumber)
FORWARD_VALUES = "forward_values"


@dataclass
class Program:
    instrs: list[Instr] = field(default_factory=list)
    spans: list[Span] = field(default_factory=list)
    outputs: list[tuple[str, int]] = field(default_factory=list)
    # Names for values that come from user variables, for readable dumps.
    names: dict[int, str] = field(default_factory=dict)
    # Free-form facts attached by passes (e.g. the parameter layout size).
    meta: dict = field(default_factory=dict)

    def __len__(self):
        return len(self.instrs)

    def __getitem__(self, k: int) -> Instr:
        return self.instrs[k]

    def output(self, name: str) -> int:
        for n, v in self.outputs:
            if n == name:
                return v
        raise KeyError(name)

    def users(self) -> list[list[int]]:
        out: list[list[int]] = [[] for _ in self.instrs]
        for k, ins in enumerate(self.instrs):
            for a in ins.args:
                out[a].append(k)
        return out

    def leaves(self, op: Op) -> list[int]:
        return [k for k, ins in enumerate(self.instrs) if ins.op is op]


def _is_const(ins: Instr) -> bool:
    return ins.op is Op.CONST


def _py(value, type_: str):
    if type_ == "f":
        return float(value)
    if type_ == "i":
        v = int(value)
        return ((v + 2**31) % 2**32) - 2**31
    return bool(value)


class WorkBudgetExceeded(Exception):
    """Raised by ``Builder`` when it has done more than ``max_work`` work;
    ``span`` is the span of the instruction being built then."""

    def __init__(self, max_work: int, span: Span):
        super().__init__(max_work, span)
        self.max_work = max_work
        self.span = span


class Builder:
    """Creates a ``Program`` instruction by instruction, sharing and folding."""

    def __init__(self, program: Program | None = None):
        self.program = program if program is not None else Program()
        self._index: dict[tuple, int] = {}
        for k, ins in enumerate(self.program.instrs):
            self._index.setdefault(ins.key(), k)
        self.span: Span = NO_SPAN  # the span given to new instructions
        # Work done: every instruction requested (operations, constants and
        # leaves), whether new, shared with an existing one, simplified or
        # folded.  Deterministic, unlike seconds: the compile budget of
        # ``adelta.sema.lower`` counts it: past ``max_work`` every request
        # raises ``WorkBudgetExceeded``.
        self.work = 0
        self.max_work: float = math.inf
        self.exceeded_at: Span | None = None

    def _count(self) -> None:
        self.work += 1
        if self.work > self.max_work:
            # the first span is kept: code that runs while the exception
            # unwinds (``finally``) builds more and raises again
            if self.exceeded_at is None:
                self.exceeded_at = self.span
            raise WorkBudgetExceeded(int(self.max_work), self.exceeded_at)

    # ------------------------------------------------------------ leaves

    def const(self, value, type_: str = "f") -> int:
        self._count()
        value = _py(value, type_)
        if type_ == "f" and value == 0.0:
            value = 0.0 if math.copysign(1.0, value) > 0 else -0.0
        # -0.0 and 0.0 must not be merged: key on the bit pattern for floats.
        attr = ("f", repr(value)) if type_ == "f" else value
        return self._add(Instr(Op.CONST, (), type_, attr))

    def f(self, value: float) -> int:
        return self.const(value, "f")

    def i(self, value: int) -> int:
        return self.const(value, "i")

    def b(self, value: bool) -> int:
        return self.const(value, "b")

    def leaf(self, op: Op, attr, type_: str = "f") -> int:
        self._count()
        return self._add(Instr(op, (), type_, attr))

    # ------------------------------------------------------------ queries

    def instr(self, v: int) -> Instr:
        return self.program.instrs[v]

    def type_of(self, v: int) -> str:
        return self.program.instrs[v].type

    def const_value(self, v: int):
        """The Python value of a constant instruction, or None."""
        ins = self.program.instrs[v]
        if ins.op is not Op.CONST:
            return None
        if ins.type == "f":
            return float(ins.attr[1])
        return ins.attr

    def is_const(self, v: int, value=None) -> bool:
        c = self.const_value(v)
        if c is None:
            return False
        return value is None or c == value

    # ------------------------------------------------------------ ops

    def op(self, op: Op, *args: int, attr=None) -> int:
        self._count()
        info = OPS[op]
        types = tuple(self.program.instrs[a].type for a in args)
        type_ = info.result(types) if args else "f"
        if op in COMMUTATIVE and len(args) == 2 and args[0] > args[1]:
            args = (args[1], args[0])
        # An attribute marks an instruction that must survive as written
        # (a stop-gradient or a tag): no algebraic simplification.
        simplified = self._simplify(op, args, type_) if attr is None else None
        if simplified is not None:
            return simplified
        # A tag is a distinct copy whatever its value (``tag``): a pass that
        # re-emits a program (``passes.rebuild``) keeps it even where its
        # operand is a constant (a fixed camera's ray origin), since the
        # gradient transform finds the ray-march's parts by their tags.
        if args and all(_is_const(self.program.instrs[a]) for a in args) and info.numpy is not None \
                and not is_tag(attr):
            return self._fold(op, args, type_)
        return self._add(Instr(op, tuple(args), type_, attr))

    def _fold(self, op: Op, args, type_) -> int:
        # Floats fold in single precision, as the GPU (and Shadertoy) computes
        # them: a hash like fract(sin(k) * 43758.5453) of constant k must give
        # the value the exported GLSL gives.
        # Negation and abs commute with rounding and fold exactly, so that a
        # literal like -0.80243875120 keeps every digit.
        exact = op in (Op.NEG, Op.ABS)
        dtype = {"f": np.float64 if exact else np.float32, "i": np.int32, "b": np.bool_}
        vals = [np.asarray(self.const_value(a), dtype=dtype[self.type_of(a)]) for a in args]
        out = OPS[op].numpy(*vals)
        value = np.asarray(out).item()
        return self.const(value, type_)

    def _simplify(self, op: Op, args, type_):
        cv = self.const_value
        if op is Op.SELECT:
            c, a, b = args
            if cv(c) is True:
                return a
            if cv(c) is False:
                return b
            if a == b:
                return a
            ins = self.program.instrs[c]
            if ins.op is Op.NOT:
                return self.op(Op.SELECT, ins.args[0], b, a)
            if self.type_of(a) == "b":
                if cv(a) is True and cv(b) is False:
                    return c
                if cv(a) is False and cv(b) is True:
                    return self.op(Op.NOT, c)
                if cv(b) is False:
                    return self.op(Op.AND, c, a)
                if cv(a) is True:
                    return self.op(Op.OR, c, b)
            return None
        if op in (Op.AND, Op.OR):
            a, b = args
            absorbing, neutral = (False, True) if op is Op.AND else (True, False)
            dual = Op.OR if op is Op.AND else Op.AND
            for x, y in ((a, b), (b, a)):
                if cv(x) is absorbing:
                    return x
                if cv(x) is neutral:
                    return y
            if a == b:
                return a
            for x, y in ((a, b), (b, a)):
                if self._in_tree(op, x, y, 4):      # x | (z | (x | w)) = z | (x | w)
                    return y
                inner = self.program.instrs[y]
                if inner.op is dual and inner.attr is None and x in inner.args:
                    return x                        # x | (x & z) = x
            return None
        if op is Op.NOT:
            ins = self.program.instrs[args[0]]
            if ins.op is Op.NOT:
                return ins.args[0]
            return None
        if op is Op.ADD and type_ != "b":
            a, b = args
            if cv(a) == 0 and cv(a) is not None and not isinstance(cv(a), bool):
                return b
            if cv(b) == 0 and cv(b) is not None and not isinstance(cv(b), bool):
                return a
            return None
        if op is Op.SUB:
            a, b = args
            if cv(b) is not None and cv(b) == 0:
                return a
            if cv(a) is not None and cv(a) == 0 and not self.is_const(b):
                return self.op(Op.NEG, b)
            return None
        if op is Op.MUL:
            a, b = args
            for x, y in ((a, b), (b, a)):
                c = cv(x)
                if c is not None and c == 1:
                    return y
                if c is not None and c == 0 and not self.is_const(y):
                    return x
                if c is not None and c == -1 and not self.is_const(y):
                    return self.op(Op.NEG, y)
            return None
        if op is Op.DIV and type_ == "f":
            a, b = args
            if cv(b) is not None and cv(b) == 1:
                return a
            return None
        if op is Op.NEG:
            ins = self.program.instrs[args[0]]
            if ins.op is Op.NEG:
                return ins.args[0]
            return None
        if op in (Op.MIN, Op.MAX) and args[0] == args[1]:
            return args[0]
        if op in ORDER_COMPARISONS and args[0] == args[1] and self.type_of(args[0]) in ("b", "i"):
            return self.b(op in (Op.EQ, Op.LE, Op.GE))   # (a float may be NaN: x == x is false then)
        return None

    def _in_tree(self, op: Op, x: int, tree: int, depth: int) -> bool:
        """Whether x is an operand of ``tree``'s chain of ``op`` (an AND
        or OR) within ``depth`` levels."""
        ins = self.program.instrs[tree]
        if ins.op is not op or ins.attr is not None:
            return False
        return x in ins.args or (depth > 1 and any(self._in_tree(op, x, a, depth - 1) for a in ins.args))

    def _add(self, ins: Instr) -> int:
        key = ins.key()
        found = self._index.get(key)
        if found is not None:
            return found
        k = len(self.program.instrs)
        self.program.instrs.append(ins)
        self.program.spans.append(self.span)
        self._index[key] = k
        return k

    # ------------------------------------------------------------ scratch work

    def mark(self) -> int:
        """A point to come back to with ``discard_since``."""
        return len(self.program.instrs)

    def discard_since(self, mark: int) -> None:
        """Forget every instruction created since ``mark`` (the caller no
        longer refers to any): what was computed only for its value (a
        parameter's initial value or range, folded to constants) leaves no
        trace in the program, neither instructions nor numbering."""
        if mark >= len(self.program.instrs):
            return
        del self.program.instrs[mark:]
        del self.program.spans[mark:]
        for k in [k for k in self.program.names if k >= mark]:
            del self.program.names[k]
        for key in [key for key, k in self._index.items() if k >= mark]:
            del self._index[key]

    # ------------------------------------------------------------ sugar

    def add(self, a, b):
        return self.op(Op.ADD, a, b)

    def sub(self, a, b):
        return self.op(Op.SUB, a, b)

    def mul(self, a, b):
        return self.op(Op.MUL, a, b)

    def div(self, a, b):
        return self.op(Op.DIV, a, b)

    def neg(self, a):
        return self.op(Op.NEG, a)

    def select(self, c, a, b):
        return self.op(Op.SELECT, c, a, b)

    def and_(self, a, b):
        return self.op(Op.AND, a, b)

    def or_(self, a, b):
        return self.op(Op.OR, a, b)

    def not_(self, a):
        return self.op(Op.NOT, a)

    def output(self, name: str, v: int):
        self.program.outputs.append((name, v))


STOPGRAD = ("stopgrad",)  # attr of an ``add x, 0`` whose value passes and gradient stops
LAZY = ("lazy",)  # attr of a gradient output select(sampled, Aδ, AD): backends may skip Aδ where not sampled


def stop_gradient(b: "Builder", v: int) -> int:
    """``v`` unchanged in value; the gradient transform does not propagate
    through it (used by the ray-marching primitive's implicit gradients)."""
    if b.instr(v).op is Op.CONST:
        return v
    return b._add(Instr(Op.ADD, (v, b.f(0.0)), "f", STOPGRAD))


def is_tag(attr) -> bool:
    """Whether ``attr`` is that of a ``tag``."""
    return isinstance(attr, tuple) and len(attr) == 2 and attr[0] == "tag"


def tag(b: "Builder", v: int, label) -> int:
    """A distinct copy of ``v`` (``add v, 0`` with a unique attribute), so
    that derivatives with respect to it can be taken."""
    return b._add(Instr(Op.ADD, (v, b.f(0.0)), "f", ("tag", label)))


def const_attr_value(ins: Instr):
    """Python value of a CONST instruction."""
    if ins.type == "f":
        return float(ins.attr[1])
    return ins.attr
