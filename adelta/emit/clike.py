"""What every C-like backend (OpenCL C, GLSL) shares when it prints the IR.

The IR is a list of scalar SSA instructions; a C-like backend prints each as
one declaration of a temporary (``const float v12 = (v10 * v11);``), so
expressions never need precedence rules and every value has a stable,
deterministic name (``v`` + its index, plus an optional prefix/suffix for
copies of the same value evaluated at other places).  This module owns:

* ``CLikeEmitter.OP_SPELLING``: how each op is written, as a format template
  (``"({0} + {1})"``), a dict keyed by the first operand's IR type, or a
  callable for the cases a template cannot express.  Subclasses override
  entries; nothing else about an op's spelling lives elsewhere.
* the type map and literal formatting (float literals print the exact value
  of the backend's float type, so parsing them back gives the same bits);
* ``SourceWriter``: indentation, a ``// disk.adsl:8`` comment whenever the
  source line behind the generated code changes, and the map from generated
  line numbers back to IR spans that build-error messages use;
* ``EmitError``: an op without a spelling fails by name, with its operand
  types and span, instead of producing broken code.

Backend specifics (vector types, kernel signatures, helper functions) belong
in the subclasses (``adelta.emit.opencl``), following tinygrad's
``CStyleLanguage`` pattern.
"""

from __future__ import annotations

import functools

import math
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from adelta.diagnostics import AdeltaError, Diagnostic, Span
from adelta.ir.ops import Op
from adelta.ir.program import Instr, Program, const_attr_value


class EmitError(AdeltaError):
    """A program the backend cannot print (an op without a spelling, ...)."""


@dataclass
class SpellContext:
    """What a spelling template or callable may refer to, besides operands.

    ``width`` is the number of lanes of the result (1 = scalar); the type
    names already include the width (``float8``), ``n`` is the width suffix
    (``""`` or ``"8"``)."""

    width: int
    result: str          # IR type of the result
    operands: tuple[str, ...]
    fields: dict[str, str] = field(default_factory=dict)


Spelling = str | dict | Callable[[list[str], SpellContext], str]


class SourceWriter:
    """Lines of generated code with indentation and source-line comments.

    ``line_spans[n]`` is the IR span behind generated line ``n`` (1-based),
    for every line emitted with a span."""

    def __init__(self, indent: str = "    "):
        self.lines: list[str] = []
        self.line_spans: dict[int, Span] = {}
        self._indent = indent
        self._depth = 0
        self._last_source: tuple[str, int] | None = None

    def line(self, text: str = "", span: Span | None = None) -> None:
        if span is not None and span.line > 0:
            where = (span.path, span.line)
            if where != self._last_source:
                self._last_source = where
                self._append(f"// {span.path.rsplit('/', 1)[-1]}:{span.line}")
            self._append(text)
            self.line_spans[len(self.lines)] = span
            return
        self._append(text)

    def lines_from(self, text: str) -> None:
        for ln in text.strip("\n").splitlines():
            self._append(ln.rstrip())

    def forget_source(self) -> None:
        """Repeat the next source comment (at the start of a new block)."""
        self._last_source = None

    @contextmanager
    def block(self, opener: str | None = None, closer: str = "}"):
        if opener is not None:
            self._append(opener)
        self._depth += 1
        self.forget_source()
        try:
            yield
        finally:
            self._depth -= 1
            self.forget_source()
            if closer:
                self._append(closer)

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"

    def _append(self, text: str) -> None:
        self.lines.append(self._indent * self._depth + text if text else "")


def shortest_float32(value: float) -> str:
    """The shortest decimal that parses back to ``float32(value)``: numpy
    rounds a float64 constant to float32, and the kernel compiler must read
    the same bits.  (Not ``str(np.float32(...))``, which numpy's print
    options change.)"""
    return _shortest_float32(float(value).hex())   # (a key that tells -0.0 from 0.0)


@functools.lru_cache(maxsize=4096)
def _shortest_float32(hexed: str) -> str:
    f32 = np.float32(float.fromhex(hexed))
    if f32 == 0 or 1e-4 <= abs(f32) < 1e16:
        return np.format_float_positional(f32, unique=True, trim="0")
    return np.format_float_scientific(f32, unique=True, trim="0")


def _c_operator(symbol: str) -> str:
    return "({0} " + symbol + " {1})"


class CLikeEmitter:
    """Scalar C-style printing of IR instructions; backends subclass it."""

    BACKEND = "c"
    TYPE_MAP = {"f": "float", "i": "int", "b": "bool"}
    FLOAT_SUFFIX = ""          # literal suffix of the float type ("f" for C float)
    TRUE, FALSE = "true", "false"

    OP_SPELLING: dict[Op, Spelling] = {
        Op.ADD: _c_operator("+"),
        Op.SUB: _c_operator("-"),
        Op.MUL: _c_operator("*"),
        Op.DIV: _c_operator("/"),
        Op.NEG: "(-{0})",
        Op.SIN: "sin({0})",
        Op.COS: "cos({0})",
        Op.TAN: "tan({0})",
        Op.ASIN: "asin({0})",
        Op.ACOS: "acos({0})",
        Op.ATAN: "atan({0})",
        Op.SINH: "sinh({0})",
        Op.COSH: "cosh({0})",
        Op.TANH: "tanh({0})",
        Op.ASINH: "asinh({0})",
        Op.ACOSH: "acosh({0})",
        Op.ATANH: "atanh({0})",
        Op.EXP: "exp({0})",
        Op.LOG: "log({0})",
        Op.EXP2: "exp2({0})",
        Op.LOG2: "log2({0})",
        Op.SQRT: "sqrt({0})",
        Op.RSQRT: "({one} / sqrt({0}))",
        Op.POW: "pow({0}, {1})",
        Op.ATAN2: "atan2({0}, {1})",
        Op.ABS: {"f": "fabs({0})", "i": "abs({0})"},
        Op.MIN: "min({0}, {1})",
        Op.MAX: "max({0}, {1})",
        Op.FLOOR: "floor({0})",
        Op.CEIL: "ceil({0})",
        Op.ROUND: "round({0})",
        Op.TRUNC: "trunc({0})",
        Op.SIGN: "sign({0})",
        Op.FTOI: "(({int})({0}))",
        Op.LT: _c_operator("<"),
        Op.LE: _c_operator("<="),
        Op.GT: _c_operator(">"),
        Op.GE: _c_operator(">="),
        Op.EQ: _c_operator("=="),
        Op.NE: _c_operator("!="),
        Op.AND: _c_operator("&&"),
        Op.OR: _c_operator("||"),
        Op.XOR: _c_operator("!="),
        Op.NOT: "(!{0})",
        Op.SELECT: "({0} ? {1} : {2})",
        Op.ITOF: "(({float})({0}))",
        Op.BTOF: "(({float})({0}))",
        Op.BTOI: "(({int})({0}))",
        Op.IMOD: _c_operator("%"),
        Op.BITAND: _c_operator("&"),
        Op.BITOR: _c_operator("|"),
        Op.BITXOR: _c_operator("^"),
        Op.BITNOT: "(~{0})",
        Op.SHL: _c_operator("<<"),
        Op.SHR: _c_operator(">>"),
    }

    def __init__(self, fp64: bool = False):
        self.fp64 = fp64

    # ------------------------------------------------------------ types

    def type_name(self, ir_type: str, width: int = 1) -> str:
        base = self.TYPE_MAP[ir_type]
        if ir_type == "f" and self.fp64:
            base = "double"
        return base if width == 1 else f"{base}{width}"

    # ------------------------------------------------------------ literals

    def float_literal(self, value: float) -> str:
        """The exact value of ``value`` in the backend's float type."""
        value = float(value)
        if math.isnan(value):
            return self.nan_literal()
        if math.isinf(value):
            return self.inf_literal(value < 0)
        if self.fp64:
            text = repr(value)
            suffix = ""
        else:
            text = shortest_float32(value)
            suffix = self.FLOAT_SUFFIX
        if not any(c in text for c in ".en"):
            text += ".0"
        return text + suffix

    def nan_literal(self) -> str:
        return "(0.0 / 0.0)"

    def inf_literal(self, negative: bool) -> str:
        return "(-1.0 / 0.0)" if negative else "(1.0 / 0.0)"

    def int_literal(self, value: int) -> str:
        value = int(value)
        if value == -2**31:
            return "(-2147483647 - 1)"
        return str(value) if value >= 0 else f"({value})"

    def bool_literal(self, value: bool) -> str:
        return self.TRUE if value else self.FALSE

    def literal(self, ins: Instr) -> str:
        value = const_attr_value(ins)
        if ins.type == "f":
            return self.float_literal(value)
        if ins.type == "i":
            return self.int_literal(value)
        return self.bool_literal(bool(value))

    # ------------------------------------------------------------ names

    @staticmethod
    def value_name(k: int, prefix: str = "", suffix: str = "") -> str:
        return f"{prefix}v{k}{suffix}"

    def declaration(self, type_name: str, name: str, expr: str, const: bool = True) -> str:
        return f"{'const ' if const else ''}{type_name} {name} = {expr};"

    # ------------------------------------------------------------ ops

    def spell_fields(self, ctx: SpellContext) -> dict[str, str]:
        """Named fields templates may use besides the operands."""
        w = ctx.width
        return {
            "float": self.type_name("f", w),
            "int": self.type_name("i", w),
            "bool": self.type_name("b", w),
            "T": self.type_name(ctx.result, w),
            "n": "" if w == 1 else str(w),
            "one": self.float_literal(1.0),
            "half": self.float_literal(0.5),
        }

    def spelling_for(self, op: Op, operand_types: tuple[str, ...]) -> Spelling | None:
        spelling = self.OP_SPELLING.get(op)
        if isinstance(spelling, dict):
            spelling = spelling.get(operand_types[0] if operand_types else "", spelling.get("*"))
        return spelling

    def spell(self, program: Program, k: int, args: list[str], width: int = 1) -> str:
        """The expression computing instruction ``k`` from operand expressions."""
        ins = program.instrs[k]
        operand_types = tuple(program.instrs[a].type for a in ins.args)
        spelling = self.spelling_for(ins.op, operand_types)
        if spelling is None:
            raise self.unsupported(program, k, "has no spelling")
        ctx = SpellContext(width, ins.type, operand_types)
        ctx.fields = self.spell_fields(ctx)
        if callable(spelling):
            return spelling(self, args, ctx)
        return spelling.format(*args, **ctx.fields)

    def unsupported(self, program: Program, k: int, why: str) -> EmitError:
        ins = program.instrs[k]
        span = program.spans[k] if k < len(program.spans) else None
        types = ", ".join(program.instrs[a].type for a in ins.args)
        message = (f"{self.BACKEND} backend: op '{ins.op.value}' ({types}) -> {ins.type} "
                   f"at %{k} {why}")
        return EmitError(Diagnostic(span, message))

    @classmethod
    def spelled_ops(cls) -> frozenset[Op]:
        return frozenset(cls.OP_SPELLING)
