"""How each IR op is spelled in OpenCL C, and the PoCL 3.0 workarounds.

``OpenCLSpelling`` is the ``CLikeEmitter`` of the OpenCL backend: its
``OP_SPELLING`` table, type names (bools are ``int`` masks, -1 true),
literals and builtins.  Where OpenCL's builtins differ from the reference
semantics of ``adelta.ir.ops`` a spelling calls a helper of the prelude
(``adelta_idiv``, ``adelta_fmin``, ...; ``prelude``), and where PoCL 3.0's
vector builtins return wrong values a guarded spelling calls the
prelude's workaround (``_guarded_trig``, ``_guarded_pow``;
``prelude.pocl_workarounds``).  The cheap builtins PoCL leaves as
out-of-line calls are spelled inline (``vselect``, ``vconvert``,
``LANEWISE_MATH``), and ``splice`` writes a vector from other vectors'
lanes.
"""

from __future__ import annotations

from adelta.emit.clike import CLikeEmitter, SpellContext
from adelta.ir.ops import LEAVES, Op

SWIZZLE = "0123456789abcdef"   # OpenCL's lane names (``v.s0`` .. ``v.sf``)


# PoCL 3.0 (pocl-binary-distribution, LLVM 14) links its kernel library
# without inlining it: each vector ``select``, ``fabs``, ``sqrt``, ``floor``,
# ``convert_*``, ``vloadN``/``vstoreN`` and ``any`` is an out-of-line call
# that passes its vectors through the stack (olympic_rings10's render kernel
# made 117 ``select``, 30 ``sqrt`` and 30 ``fabs`` calls per row vector).
# The kernels spell these with what clang compiles inline instead: the
# vector ``?:`` (each mask lane's most significant bit picks, as in
# ``select``), ``__builtin_convertvector``, lane-wise ``__builtin_*`` math
# (``LANEWISE_MATH``, vectorised back by LLVM's SLP pass) and packed-struct
# loads and stores (``prelude.memory_helpers``).  The heavy functions (sin, exp,
# atan2, pow, ...) stay library calls: their call costs little beside them.

def vselect(mask: str, if_true: str, if_false: str) -> str:
    """``select(if_false, if_true, mask)`` for vectors, inline."""
    return f"(({mask}) ? ({if_true}) : ({if_false}))"


def vconvert(value: str, type_name: str) -> str:
    """``convert_<type_name>(value)`` (non-saturating), inline; a cast for
    scalar types."""
    if not type_name[-1].isdigit():
        return f"(({type_name})({value}))"
    return f"__builtin_convertvector({value}, {type_name})"


# Lane-wise math helpers (name: arity): exact (IEEE) operations that LLVM
# turns into one vector instruction.
LANEWISE_MATH = {"sqrt": 1, "fabs": 1, "floor": 1, "ceil": 1, "trunc": 1, "copysign": 2}


def _lanewise(name: str):
    def spell(em: "OpenCLSpelling", args, ctx: SpellContext) -> str:
        if ctx.width == 1:
            return f"{em.builtin(name)}({', '.join(args)})"
        return f"adelta_{name}{ctx.width}({', '.join(args)})"
    return spell


def _compare(symbol: str):
    def spell(em: "OpenCLSpelling", args, ctx: SpellContext) -> str:
        expr = f"{args[0]} {symbol} {args[1]}"
        if ctx.width == 1:
            return f"(-({expr}))"                       # 1/0 -> -1/0 mask
        if ctx.operands[0] == "f" and em.fp64:
            return vconvert(f"({expr})", f"int{ctx.width}")   # double compares give long masks
        return f"({expr})"
    return spell


def _select(em: "OpenCLSpelling", args, ctx: SpellContext) -> str:
    if ctx.width == 1:
        return f"({args[0]} ? {args[1]} : {args[2]})"
    mask = args[0]
    if ctx.result == "f" and em.fp64:
        mask = vconvert(mask, f"long{ctx.width}")
    return vselect(mask, args[1], args[2])


def _to_float(masked: bool):
    def spell(em: "OpenCLSpelling", args, ctx: SpellContext) -> str:
        x = f"{args[0]} & 1" if masked else args[0]
        if ctx.width == 1:
            return f"(({ctx.fields['float']})({x}))"
        return vconvert(f"({x})", ctx.fields['float'])
    return spell


def _round(em: "OpenCLSpelling", args, ctx: SpellContext) -> str:
    """Half away from zero, as the reference (not OpenCL's rint)."""
    def call(name, *operands):
        return _lanewise(name)(em, list(operands), ctx)
    return call("copysign", call("floor", f"({call('fabs', args[0])} + {ctx.fields['half']})"), args[0])


def _wrapping(symbol: str) -> str:
    return "as_int{n}(as_uint{n}({0}) " + symbol + " as_uint{n}({1}))"


def _guarded_trig(name: str):
    """PoCL 3.0's float vector sin/cos/tan: see ``prelude.pocl_workarounds``."""
    def spell(em: "OpenCLSpelling", args, ctx: SpellContext) -> str:
        if ctx.width > 1 and not em.fp64:
            return f"adelta_{name}{ctx.width}({args[0]})"
        return f"{name}({args[0]})"
    return spell


def _guarded_pow(em: "OpenCLSpelling", args, ctx: SpellContext) -> str:
    """PoCL 3.0's double8/double16 pow: see ``prelude.pocl_workarounds``."""
    if ctx.width >= 8 and em.fp64:
        return f"adelta_pow{ctx.width}({args[0]}, {args[1]})"
    return f"pow({args[0]}, {args[1]})"


class OpenCLSpelling(CLikeEmitter):
    """The OpenCL C spelling of IR ops, types and literals, scalar and
    vector (``width`` lanes)."""

    BACKEND = "opencl"
    TYPE_MAP = {"f": "float", "i": "int", "b": "int"}   # bools are int masks
    FLOAT_SUFFIX = "f"
    TRUE, FALSE = "(-1)", "0"

    OP_SPELLING = {
        **CLikeEmitter.OP_SPELLING,
        Op.ADD: {"f": "({0} + {1})", "i": _wrapping("+")},
        Op.SUB: {"f": "({0} - {1})", "i": _wrapping("-")},
        Op.MUL: {"f": "({0} * {1})", "i": _wrapping("*")},
        Op.DIV: {"f": "({0} / {1})", "i": "adelta_idiv{n}({0}, {1})"},
        Op.NEG: {"f": "(-{0})", "i": "as_int{n}(-as_uint{n}({0}))"},
        Op.ABS: {"f": _lanewise("fabs"), "i": "as_int{n}(abs({0}))"},
        Op.MIN: {"f": "adelta_fmin{n}({0}, {1})", "i": "(({0} < {1}) ? {0} : {1})"},
        Op.MAX: {"f": "adelta_fmax{n}({0}, {1})", "i": "(({0} > {1}) ? {0} : {1})"},
        Op.SQRT: _lanewise("sqrt"),
        Op.RSQRT: lambda em, args, ctx: f"({ctx.fields['one']} / {_lanewise('sqrt')(em, args, ctx)})",
        Op.FLOOR: _lanewise("floor"),
        Op.CEIL: _lanewise("ceil"),
        Op.TRUNC: _lanewise("trunc"),
        Op.SIN: _guarded_trig("sin"),
        Op.COS: _guarded_trig("cos"),
        Op.TAN: _guarded_trig("tan"),
        Op.POW: _guarded_pow,
        Op.ROUND: _round,
        Op.SIGN: {"f": "adelta_fsign{n}({0})", "i": "adelta_isign{n}({0})"},
        Op.FTOI: "adelta_ftoi{n}({0})",
        Op.LT: _compare("<"),
        Op.LE: _compare("<="),
        Op.GT: _compare(">"),
        Op.GE: _compare(">="),
        Op.EQ: _compare("=="),
        Op.NE: _compare("!="),
        Op.AND: "({0} & {1})",
        Op.OR: "({0} | {1})",
        Op.XOR: "({0} ^ {1})",
        Op.NOT: "(~{0})",
        Op.SELECT: _select,
        Op.ITOF: _to_float(masked=False),
        Op.BTOF: _to_float(masked=True),
        Op.BTOI: "({0} & 1)",
        Op.IMOD: "adelta_imod{n}({0}, {1})",
        Op.SHL: "as_int{n}(as_uint{n}({0}) << as_uint{n}({1} & 31))",
        Op.SHR: "({0} >> ({1} & 31))",
    }
    # Ops the kernel writer handles itself rather than through a spelling.
    LEAF_OPS = frozenset(LEAVES)
    STRUCTURAL_OPS = frozenset({Op.NB})

    @classmethod
    def handled_ops(cls) -> frozenset[Op]:
        return cls.spelled_ops() | cls.LEAF_OPS | cls.STRUCTURAL_OPS

    # ------------------------------------------------------------ literals

    def nan_literal(self) -> str:
        return "NAN" if not self.fp64 else "(double)NAN"

    def inf_literal(self, negative: bool) -> str:
        inf = "INFINITY" if not self.fp64 else "(double)INFINITY"
        return f"(-{inf})" if negative else inf

    def builtin(self, name: str) -> str:
        """The clang builtin of a scalar math function of this kernel's reals."""
        return f"__builtin_{name}" + ("" if self.fp64 else "f")

    def mask_type(self, width: int) -> str:
        """The mask type ``select`` needs for float vectors of this width."""
        return ("long" if self.fp64 else "int") + ("" if width == 1 else str(width))


def splice(type_name: str, parts: list[tuple[str, list[int]]]) -> str:
    """A vector literal from lanes of named vectors, e.g.
    ``(float8)(v.s1234, v.s567, v.s7)``."""
    pieces = []
    for name, lanes in parts:
        for start in range(0, len(lanes), 4):
            chunk = lanes[start:start + 4]
            pieces.append(f"{name}.s{''.join(SWIZZLE[l] for l in chunk)}")
    return f"({type_name})({', '.join(pieces)})"
