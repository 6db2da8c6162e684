"""The operations of adelta's scalar SSA IR, in one table.

After lowering, a shader is a straight-line program of scalar instructions
(vectors, matrices, structs and arrays are split into components; functions
are inlined; loops unrolled; control flow turned into ``select``).  Each
operation is described once here: its operand count, how its result type is
derived, its continuity class (what the gradient transform needs to know) and
its reference semantics on numpy arrays (what the numpy backend, the constant
folder and the tests use).

Types are ``'f'`` (float: fp32 or fp64 by backend option), ``'i'`` (32-bit
signed int) and ``'b'`` (bool).

Continuity classes:

``leaf``      inputs and constants;
``smooth``    differentiable where defined (the AD rule applies; with
              discontinuous operands the composition rule of Table 2);
``c0``        continuous with a kink (min, max, abs): always the AD rule
              (paper appendix C.1);
``jump``      piecewise constant in its float operand (floor, sign, ...): a
              discontinuity whose gradient is the Dirac term;
``compare``   comparisons producing bools: discontinuities;
``boolean``   Boolean connectives: the first flipping clause takes the
              gradient (appendix C.2);
``select``    the ternary select (appendix C.1);
``int``       integer-only arithmetic: no gradient flows through it;
``neighbour`` the value of a forward instruction at a neighbouring pixel,
              used only by gradient programs.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Callable

import numpy as np


class Op(enum.Enum):
    # leaves
    CONST = "const"
    PARAM = "param"
    COORD = "coord"
    UNIFORM = "uniform"
    NOISE = "noise"
    SCALE = "scale"
    SEED = "seed"
    # arithmetic on f or i
    ADD = "add"
    SUB = "sub"
    MUL = "mul"
    DIV = "div"
    NEG = "neg"
    # smooth float functions
    SIN = "sin"
    COS = "cos"
    TAN = "tan"
    ASIN = "asin"
    ACOS = "acos"
    ATAN = "atan"
    SINH = "sinh"
    COSH = "cosh"
    TANH = "tanh"
    ASINH = "asinh"
    ACOSH = "acosh"
    ATANH = "atanh"
    EXP = "exp"
    LOG = "log"
    EXP2 = "exp2"
    LOG2 = "log2"
    SQRT = "sqrt"
    RSQRT = "rsqrt"
    POW = "pow"
    ATAN2 = "atan2"
    # continuous with kinks
    ABS = "abs"
    MIN = "min"
    MAX = "max"
    # piecewise constant
    FLOOR = "floor"
    CEIL = "ceil"
    ROUND = "round"
    TRUNC = "trunc"
    SIGN = "sign"
    FTOI = "ftoi"
    # comparisons
    LT = "lt"
    LE = "le"
    GT = "gt"
    GE = "ge"
    EQ = "eq"
    NE = "ne"
    # booleans
    AND = "and"
    OR = "or"
    XOR = "xor"
    NOT = "not"
    SELECT = "select"
    # conversions
    ITOF = "itof"
    BTOF = "btof"
    BTOI = "btoi"
    # integer only
    IMOD = "imod"
    BITAND = "bitand"
    BITOR = "bitor"
    BITXOR = "bitxor"
    BITNOT = "bitnot"
    SHL = "shl"
    SHR = "shr"
    # gradient programs only
    NB = "nb"


@dataclass(frozen=True)
class OpInfo:
    op: Op
    arity: int
    kind: str  # continuity class, see module docstring
    result: Callable[[tuple[str, ...]], str]  # operand types -> result type
    operands: str  # allowed operand types: 'f', 'i', 'b', 'fi' (same, numeric), 'any'
    numpy: Callable | None  # reference semantics, None for leaves


def _same(types):
    return types[0]


def _float(types):
    return "f"


def _bool(types):
    return "b"


def _int(types):
    return "i"


def _second(types):
    return types[1]


def _int_div(a, b):
    """Truncating division (C and GLSL), 0 for a zero divisor, computed in
    int64 so that INT_MIN has an absolute value; the result wraps to int32."""
    a = np.asarray(a).astype(np.int64)
    b = np.asarray(b).astype(np.int64)
    safe = np.where(b == 0, 1, b)
    q = np.abs(a) // np.abs(safe)
    q = np.where((a < 0) != (safe < 0), -q, q)
    return _wrap32(np.where(b == 0, 0, q))


def _wrap32(v):
    return ((np.asarray(v, dtype=np.int64) + 2**31) % 2**32 - 2**31).astype(np.int32)


def _div(a, b):
    if np.asarray(a).dtype.kind in "iu":
        return _int_div(a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.divide(a, b)


def _int_mod(a, b):
    a = np.asarray(a).astype(np.int64)
    b = np.asarray(b).astype(np.int64)
    q = _int_div(a, b).astype(np.int64)
    return _wrap32(a - q * np.where(b == 0, 0, b))


def _round(x):
    # GLSL leaves halfway cases open; adelta rounds half away from zero
    # (OpenCL's round), in every backend.
    return np.copysign(np.floor(np.abs(x) + 0.5), x).astype(np.asarray(x).dtype)


def _ftoi(x):
    """Truncation to int32, saturating, NaN to 0 (computed in float64: the
    bound 2**31 - 1 is not a float32)."""
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        t = np.trunc(np.nan_to_num(x, nan=0.0, posinf=2147483647.0, neginf=-2147483648.0))
        t = np.clip(t, -2147483648.0, 2147483647.0)
    return t.astype(np.int64).astype(np.int32)


def _quiet(fn):
    def wrapped(*args):
        with np.errstate(all="ignore"):
            return fn(*args)
    wrapped.__name__ = getattr(fn, "__name__", "op")
    return wrapped


def _rsqrt(x):
    return 1.0 / np.sqrt(x)


def _shl(a, b):
    return np.left_shift(np.asarray(a, np.int32), np.asarray(b, np.int32) & 31).astype(np.int32)


def _shr(a, b):
    return np.right_shift(np.asarray(a, np.int32), np.asarray(b, np.int32) & 31).astype(np.int32)


def _sign(x):
    return np.sign(x).astype(np.asarray(x).dtype)


def _select(c, a, b):
    return np.where(c, a, b)


def _info(op, arity, kind, result, operands, fn):
    return OpInfo(op, arity, kind, result, operands, _quiet(fn) if fn is not None else None)


OPS: dict[Op, OpInfo] = {i.op: i for i in [
    _info(Op.CONST, 0, "leaf", _same, "", None),
    _info(Op.PARAM, 0, "leaf", _float, "", None),
    _info(Op.COORD, 0, "leaf", _float, "", None),
    _info(Op.UNIFORM, 0, "leaf", _float, "", None),
    _info(Op.NOISE, 0, "leaf", _float, "", None),
    _info(Op.SCALE, 0, "leaf", _float, "", None),
    _info(Op.SEED, 0, "leaf", _float, "", None),

    _info(Op.ADD, 2, "smooth", _same, "fi", np.add),
    _info(Op.SUB, 2, "smooth", _same, "fi", np.subtract),
    _info(Op.MUL, 2, "smooth", _same, "fi", np.multiply),
    _info(Op.DIV, 2, "smooth", _same, "fi", _div),
    _info(Op.NEG, 1, "smooth", _same, "fi", np.negative),

    _info(Op.SIN, 1, "smooth", _float, "f", np.sin),
    _info(Op.COS, 1, "smooth", _float, "f", np.cos),
    _info(Op.TAN, 1, "smooth", _float, "f", np.tan),
    _info(Op.ASIN, 1, "smooth", _float, "f", np.arcsin),
    _info(Op.ACOS, 1, "smooth", _float, "f", np.arccos),
    _info(Op.ATAN, 1, "smooth", _float, "f", np.arctan),
    _info(Op.SINH, 1, "smooth", _float, "f", np.sinh),
    _info(Op.COSH, 1, "smooth", _float, "f", np.cosh),
    _info(Op.TANH, 1, "smooth", _float, "f", np.tanh),
    _info(Op.ASINH, 1, "smooth", _float, "f", np.arcsinh),
    _info(Op.ACOSH, 1, "smooth", _float, "f", np.arccosh),
    _info(Op.ATANH, 1, "smooth", _float, "f", np.arctanh),
    _info(Op.EXP, 1, "smooth", _float, "f", np.exp),
    _info(Op.LOG, 1, "smooth", _float, "f", np.log),
    _info(Op.EXP2, 1, "smooth", _float, "f", np.exp2),
    _info(Op.LOG2, 1, "smooth", _float, "f", np.log2),
    _info(Op.SQRT, 1, "smooth", _float, "f", np.sqrt),
    _info(Op.RSQRT, 1, "smooth", _float, "f", _rsqrt),
    _info(Op.POW, 2, "smooth", _float, "f", np.power),
    # atan2 is smooth away from its branch cut; the cut (x < 0, y = 0) is a
    # discontinuity that lowering exposes as a comparison (see lowering).
    _info(Op.ATAN2, 2, "smooth", _float, "f", np.arctan2),

    _info(Op.ABS, 1, "c0", _same, "fi", np.abs),
    _info(Op.MIN, 2, "c0", _same, "fi", np.minimum),
    _info(Op.MAX, 2, "c0", _same, "fi", np.maximum),

    _info(Op.FLOOR, 1, "jump", _float, "f", np.floor),
    _info(Op.CEIL, 1, "jump", _float, "f", np.ceil),
    _info(Op.ROUND, 1, "jump", _float, "f", _round),
    _info(Op.TRUNC, 1, "jump", _float, "f", np.trunc),
    _info(Op.SIGN, 1, "jump", _same, "fi", _sign),
    _info(Op.FTOI, 1, "jump", _int, "f", _ftoi),

    _info(Op.LT, 2, "compare", _bool, "fi", np.less),
    _info(Op.LE, 2, "compare", _bool, "fi", np.less_equal),
    _info(Op.GT, 2, "compare", _bool, "fi", np.greater),
    _info(Op.GE, 2, "compare", _bool, "fi", np.greater_equal),
    _info(Op.EQ, 2, "compare", _bool, "any", np.equal),
    _info(Op.NE, 2, "compare", _bool, "any", np.not_equal),

    _info(Op.AND, 2, "boolean", _bool, "b", np.logical_and),
    _info(Op.OR, 2, "boolean", _bool, "b", np.logical_or),
    _info(Op.XOR, 2, "boolean", _bool, "b", np.logical_xor),
    _info(Op.NOT, 1, "boolean", _bool, "b", np.logical_not),
    _info(Op.SELECT, 3, "select", _second, "any", _select),

    _info(Op.ITOF, 1, "smooth", _float, "i", lambda x: np.asarray(x, np.float64)),
    _info(Op.BTOF, 1, "smooth", _float, "b", lambda x: np.asarray(x, np.float64)),
    _info(Op.BTOI, 1, "int", _int, "b", lambda x: np.asarray(x, np.int32)),

    _info(Op.IMOD, 2, "int", _int, "i", _int_mod),
    _info(Op.BITAND, 2, "int", _int, "i", lambda a, b: np.bitwise_and(a, b).astype(np.int32)),
    _info(Op.BITOR, 2, "int", _int, "i", lambda a, b: np.bitwise_or(a, b).astype(np.int32)),
    _info(Op.BITXOR, 2, "int", _int, "i", lambda a, b: np.bitwise_xor(a, b).astype(np.int32)),
    _info(Op.BITNOT, 1, "int", _int, "i", lambda a: np.invert(np.asarray(a, np.int32))),
    _info(Op.SHL, 2, "int", _int, "i", _shl),
    _info(Op.SHR, 2, "int", _int, "i", _shr),

    _info(Op.NB, 1, "neighbour", _same, "any", None),
]}

LEAVES = frozenset(op for op, i in OPS.items() if i.kind == "leaf")
COMPARES = frozenset(op for op, i in OPS.items() if i.kind == "compare")
JUMPS = frozenset(op for op, i in OPS.items() if i.kind == "jump")
DISCONTINUOUS = COMPARES | JUMPS
COMMUTATIVE = frozenset({Op.ADD, Op.MUL, Op.MIN, Op.MAX, Op.EQ, Op.NE, Op.AND, Op.OR,
                         Op.XOR, Op.BITAND, Op.BITOR, Op.BITXOR})

# Neighbour directions used by NB's attribute: (axis, step in pixels).
NEIGHBOURS = {0: (0, +1), 1: (0, -1), 2: (1, +1), 3: (1, -1)}
NEIGHBOUR_NAMES = {0: "x+", 1: "x-", 2: "y+", 3: "y-"}

