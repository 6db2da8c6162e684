"""GLSL ES 3.00 operators, constructors and built-in functions, lowered to IR.

Each built-in checks its argument types (the overloads on genType:
``float``, ``vec2``..``vec4``, and where GLSL allows it ``int`` types and a
scalar second argument) and expands componentwise into scalar IR
operations.  Functions that GLSL defines in terms of others are expanded
here so that the IR stays small and every discontinuity is explicit:
``fract(x) = x - floor(x)``, ``mod(x, y) = x - y * floor(x / y)``,
``step(e, x) = float(x >= e)``, ``refract``'s total internal reflection and
``faceforward``'s sign choice become comparisons and selects.

Leniency over GLSL ES (documented in docs/language.md): an ``int`` operand
or argument is converted to ``float`` where a float is expected.
"""

from __future__ import annotations

import math

from adelta.diagnostics import AdeltaError
from adelta.ir.ops import Op
from adelta.sema.types import (
    ArrayType, BOOL, FLOAT, INT, MatrixType, ScalarType, StructType, Type, VectorType,
    element_kind, vec, width,
)
from adelta.sema.values import Val


def err(span, msg):
    return AdeltaError(msg, span)


SWIZZLE_SETS = ("xyzw", "rgba", "stpq")


def swizzle_indices(name: str, n: int, span) -> list[int]:
    for s in SWIZZLE_SETS:
        if all(ch in s for ch in name):
            idx = [s.index(ch) for ch in name]
            if len(idx) > 4:
                raise err(span, f"swizzle '{name}' has more than 4 components")
            if max(idx) >= n:
                raise err(span, f"swizzle '{name}' reads past the end of a {n}-component value")
            return idx
    raise err(span, f"'{name}' is not a valid swizzle (use one of xyzw, rgba or stpq, not mixed)")


# ------------------------------------------------------------------ helpers

def _as_float(el, v: Val, span, what) -> Val:
    k = element_kind(v.type)
    if k == "float":
        return v
    if k == "int" and isinstance(v.type, (ScalarType, VectorType)):
        t = vec(width(v.type))
        el.record_conversion(v, t)
        return Val(t, [el.b.op(Op.ITOF, c) for c in v.comps])
    raise err(span, f"{what} must be a float or vector, got {v.type}")


def _gen_float(el, v: Val, span, name) -> Val:
    if not isinstance(v.type, (ScalarType, VectorType)):
        raise err(span, f"no overload of {name}() takes {v.type}")
    return _as_float(el, v, span, f"the argument of {name}()")


def _broadcast(el, v: Val, n: int) -> list[int]:
    if len(v.comps) == n:
        return list(v.comps)
    if len(v.comps) == 1:
        return [v.comps[0]] * n
    raise AssertionError


def _match_gen(el, name, args, span, allow_scalar=(), kinds=("float",)):
    """Coerce genType arguments to one shape; returns (type, comp lists)."""
    types = [a.type for a in args]
    for a in args:
        if not isinstance(a.type, (ScalarType, VectorType)) or element_kind(a.type) == "bool":
            sig = ", ".join(str(t) for t in types)
            raise err(span, f"no overload of {name}() takes ({sig})")
    kind = "float"
    if "int" in kinds and all(element_kind(t) == "int" for t in types):
        kind = "int"
    if kind == "float":
        args = [_as_float(el, a, span, f"argument of {name}()") for a in args]
    n = max(width(a.type) for a in args)
    out = []
    for k, a in enumerate(args):
        w = width(a.type)
        if w != n and not (w == 1 and (k in allow_scalar or n == 1)):
            sig = ", ".join(str(t) for t in types)
            raise err(span, f"no overload of {name}() takes ({sig})")
        out.append(_broadcast(el, a, n))
    return vec(n, kind), out


def _arity(name, args, n, span):
    if len(args) != n:
        raise err(span, f"{name}() takes {n} argument{'s' if n != 1 else ''}, got {len(args)}")


def _map(el, t, lists, fn):
    return Val(t, [fn(*cs) for cs in zip(*lists)])


def unary_builtin(op: Op, kinds=("float",)):
    def handler(el, args, span, name=op.value):
        _arity(handler.glsl_name, args, 1, span)
        t, (xs,) = _match_gen(el, handler.glsl_name, args, span, kinds=kinds)
        return _map(el, t, [xs], lambda x: el.b.op(op, x))
    return handler


def expr_builtin(nargs, fn, allow_scalar=(), kinds=("float",)):
    """A componentwise built-in defined by ``fn(b, *scalars)``."""
    def handler(el, args, span):
        _arity(handler.glsl_name, args, nargs, span)
        t, lists = _match_gen(el, handler.glsl_name, args, span, allow_scalar, kinds)
        kind = element_kind(t)
        return _map(el, t, lists, lambda *cs: fn(el.b, kind, *cs))
    return handler


# ------------------------------------------------------------------ scalar formulas

def _fract(b, k, x):
    return b.sub(x, b.op(Op.FLOOR, x))


def _mod(b, k, x, y):
    if k == "int":
        return b.op(Op.IMOD, x, y)
    return b.sub(x, b.mul(y, b.op(Op.FLOOR, b.div(x, y))))


def _clamp(b, k, x, lo, hi):
    return b.op(Op.MIN, b.op(Op.MAX, x, lo), hi)


def _mix(b, k, x, y, a):
    return b.add(x, b.mul(b.sub(y, x), a))


def _step(b, k, edge, x):
    return b.op(Op.BTOF, b.op(Op.GE, x, edge))


def _smoothstep(b, k, e0, e1, x):
    t = b.div(b.sub(x, e0), b.sub(e1, e0))
    t = b.op(Op.MIN, b.op(Op.MAX, t, b.f(0.0)), b.f(1.0))
    return b.mul(b.mul(t, t), b.sub(b.f(3.0), b.mul(b.f(2.0), t)))


def _radians(b, k, x):
    return b.mul(x, b.f(math.pi / 180.0))


def _degrees(b, k, x):
    return b.mul(x, b.f(180.0 / math.pi))


def _atan(el, args, span):
    if len(args) == 1:
        t, (ys,) = _match_gen(el, "atan", args, span)
        return _map(el, t, [ys], lambda y: el.b.op(Op.ATAN, y))
    _arity("atan", args, 2, span)
    t, (ys, xs) = _match_gen(el, "atan", args, span)
    return _map(el, t, [ys, xs], lambda y, x: el.b.op(Op.ATAN2, y, x))


def _minmax(op):
    def fn(b, k, x, y):
        return b.op(op, x, y)
    return fn


def _abs(el, args, span):
    _arity("abs", args, 1, span)
    t, (xs,) = _match_gen(el, "abs", args, span, kinds=("float", "int"))
    return _map(el, t, [xs], lambda x: el.b.op(Op.ABS, x))


def _sign(el, args, span):
    _arity("sign", args, 1, span)
    t, (xs,) = _match_gen(el, "sign", args, span, kinds=("float", "int"))
    return _map(el, t, [xs], lambda x: el.b.op(Op.SIGN, x))


def _dot_lists(b, xs, ys):
    acc = b.mul(xs[0], ys[0])
    for x, y in zip(xs[1:], ys[1:]):
        acc = b.add(acc, b.mul(x, y))
    return acc


def _vec_args(el, name, args, n, span, same=True):
    _arity(name, args, n, span)
    t, lists = _match_gen(el, name, args, span)
    return t, lists


def _length(el, args, span):
    t, (xs,) = _vec_args(el, "length", args, 1, span)
    if len(xs) == 1:
        return Val(FLOAT, [el.b.op(Op.ABS, xs[0])])
    return Val(FLOAT, [el.b.op(Op.SQRT, _dot_lists(el.b, xs, xs))])


def _distance(el, args, span):
    t, (xs, ys) = _vec_args(el, "distance", args, 2, span)
    d = [el.b.sub(x, y) for x, y in zip(xs, ys)]
    if len(d) == 1:
        return Val(FLOAT, [el.b.op(Op.ABS, d[0])])
    return Val(FLOAT, [el.b.op(Op.SQRT, _dot_lists(el.b, d, d))])


def _dot(el, args, span):
    t, (xs, ys) = _vec_args(el, "dot", args, 2, span)
    return Val(FLOAT, [_dot_lists(el.b, xs, ys)])


def _cross(el, args, span):
    t, (a, c) = _vec_args(el, "cross", args, 2, span)
    if len(a) != 3:
        raise err(span, "cross() takes two vec3 arguments")
    b = el.b
    return Val(t, [b.sub(b.mul(a[1], c[2]), b.mul(a[2], c[1])),
                   b.sub(b.mul(a[2], c[0]), b.mul(a[0], c[2])),
                   b.sub(b.mul(a[0], c[1]), b.mul(a[1], c[0]))])


def _normalize(el, args, span):
    t, (xs,) = _vec_args(el, "normalize", args, 1, span)
    b = el.b
    if len(xs) == 1:
        return Val(t, [b.div(xs[0], b.op(Op.ABS, xs[0]))])
    inv = b.op(Op.RSQRT, _dot_lists(b, xs, xs))
    return Val(t, [b.mul(x, inv) for x in xs])


def _faceforward(el, args, span):
    t, (n, i, nref) = _vec_args(el, "faceforward", args, 3, span)
    b = el.b
    front = b.op(Op.LT, _dot_lists(b, nref, i), b.f(0.0))
    return Val(t, [b.select(front, x, b.neg(x)) for x in n])


def _reflect(el, args, span):
    t, (i, n) = _vec_args(el, "reflect", args, 2, span)
    b = el.b
    d2 = b.mul(b.f(2.0), _dot_lists(b, n, i))
    return Val(t, [b.sub(x, b.mul(d2, y)) for x, y in zip(i, n)])


def _refract(el, args, span):
    _arity("refract", args, 3, span)
    t, (i, n) = _match_gen(el, "refract", args[:2], span)
    eta = _as_float(el, args[2], span, "the eta argument of refract()")
    if not isinstance(eta.type, ScalarType):
        raise err(span, "refract()'s third argument must be a float")
    b = el.b
    e = eta.comps[0]
    ni = _dot_lists(b, n, i)
    k = b.sub(b.f(1.0), b.mul(b.mul(e, e), b.sub(b.f(1.0), b.mul(ni, ni))))
    tir = b.op(Op.LT, k, b.f(0.0))
    root = b.op(Op.SQRT, b.op(Op.MAX, k, b.f(0.0)))
    coef = b.add(b.mul(e, ni), root)
    out = [b.select(tir, b.f(0.0), b.sub(b.mul(e, x), b.mul(coef, y))) for x, y in zip(i, n)]
    return Val(t, out)


def _modf(el, args, span):
    _arity("modf", args, 2, span)
    t, (xs,) = _match_gen(el, "modf", args[:1], span)
    b = el.b
    ip = [b.op(Op.TRUNC, x) for x in xs]
    return Val(t, [b.sub(x, w) for x, w in zip(xs, ip)]), Val(t, ip)


def _compare_vec(op):
    def handler(el, args, span):
        _arity(handler.glsl_name, args, 2, span)
        a, c = args
        if a.type != c.type and not (element_kind(a.type) != "bool" and width(a.type) == width(c.type)):
            raise err(span, f"{handler.glsl_name}() needs two vectors of the same type, got {a.type} and {c.type}")
        if not isinstance(a.type, VectorType):
            raise err(span, f"{handler.glsl_name}() takes vectors, got {a.type}")
        if op in (Op.LT, Op.LE, Op.GT, Op.GE) and element_kind(a.type) == "bool":
            raise err(span, f"{handler.glsl_name}() does not take bool vectors")
        if element_kind(a.type) != element_kind(c.type):
            a = _as_float(el, a, span, "argument")
            c = _as_float(el, c, span, "argument")
        return Val(VectorType("bool", width(a.type)), [el.b.op(op, x, y) for x, y in zip(a.comps, c.comps)])
    return handler


def _any_all(op):
    def handler(el, args, span):
        _arity(handler.glsl_name, args, 1, span)
        (a,) = args
        if not isinstance(a.type, VectorType) or a.type.kind != "bool":
            raise err(span, f"{handler.glsl_name}() takes a bvec, got {a.type}")
        acc = a.comps[0]
        for c in a.comps[1:]:
            acc = el.b.op(op, acc, c)
        return Val(BOOL, [acc])
    return handler


def _not(el, args, span):
    _arity("not", args, 1, span)
    (a,) = args
    if not isinstance(a.type, VectorType) or a.type.kind != "bool":
        raise err(span, f"not() takes a bvec, got {a.type} (use '!' on a bool)")
    return Val(a.type, [el.b.not_(c) for c in a.comps])


def _isnan(el, args, span):
    _arity("isnan", args, 1, span)
    t, (xs,) = _match_gen(el, "isnan", args, span)
    return Val(vec(len(xs), "bool"), [el.b.op(Op.NE, x, x) for x in xs])


def _isinf(el, args, span):
    _arity("isinf", args, 1, span)
    t, (xs,) = _match_gen(el, "isinf", args, span)
    inf = el.b.f(float("inf"))
    return Val(vec(len(xs), "bool"), [el.b.op(Op.EQ, el.b.op(Op.ABS, x), inf) for x in xs])


def _mix_any(el, args, span):
    _arity("mix", args, 3, span)
    a, c, t = args
    if element_kind(t.type) == "bool":
        if a.type != c.type or width(t.type) != width(a.type):
            raise err(span, f"no overload of mix() takes ({a.type}, {c.type}, {t.type})")
        return Val(a.type, [el.b.select(s, y, x) for x, y, s in zip(a.comps, c.comps, _broadcast(el, t, len(a.comps)))])
    ty, lists = _match_gen(el, "mix", args, span, allow_scalar=(2,))
    return _map(el, ty, lists, lambda x, y, s: _mix(el.b, "float", x, y, s))


def _clamp_any(el, args, span):
    _arity("clamp", args, 3, span)
    t, lists = _match_gen(el, "clamp", args, span, allow_scalar=(1, 2), kinds=("float", "int"))
    return _map(el, t, lists, lambda x, lo, hi: _clamp(el.b, "", x, lo, hi))


def _matrix_arg(name, a, span):
    if not isinstance(a.type, MatrixType):
        raise err(span, f"{name}() takes a matrix, got {a.type}")
    return a.type


def _transpose(el, args, span):
    _arity("transpose", args, 1, span)
    m = _matrix_arg("transpose", args[0], span)
    c = args[0].comps
    out = [c[j * m.rows + i] for i in range(m.rows) for j in range(m.cols)]
    return Val(MatrixType(m.rows, m.cols), out)


def _matrix_comp_mult(el, args, span):
    _arity("matrixCompMult", args, 2, span)
    m = _matrix_arg("matrixCompMult", args[0], span)
    if args[1].type != m:
        raise err(span, "matrixCompMult() takes two matrices of the same type")
    return Val(m, [el.b.mul(x, y) for x, y in zip(args[0].comps, args[1].comps)])


def _outer(el, args, span):
    _arity("outerProduct", args, 2, span)
    c, r = (_as_float(el, a, span, "argument of outerProduct()") for a in args)
    if not isinstance(c.type, VectorType) or not isinstance(r.type, VectorType):
        raise err(span, "outerProduct() takes two vectors")
    out = [el.b.mul(c.comps[i], r.comps[j]) for j in range(r.type.n) for i in range(c.type.n)]
    return Val(MatrixType(r.type.n, c.type.n), out)


def _det_of(b, m, n):
    """Determinant of an n x n matrix given as rows m[i][j] (IR values)."""
    if n == 1:
        return m[0][0]
    if n == 2:
        return b.sub(b.mul(m[0][0], m[1][1]), b.mul(m[0][1], m[1][0]))
    acc = None
    for j in range(n):
        minor = [[m[i][k] for k in range(n) if k != j] for i in range(1, n)]
        term = b.mul(m[0][j], _det_of(b, minor, n - 1))
        if acc is None:
            acc = term
        elif j % 2:
            acc = b.sub(acc, term)
        else:
            acc = b.add(acc, term)
    return acc


def _rows(m: MatrixType, comps):
    return [[comps[j * m.rows + i] for j in range(m.cols)] for i in range(m.rows)]


def _determinant(el, args, span):
    _arity("determinant", args, 1, span)
    m = _matrix_arg("determinant", args[0], span)
    if m.cols != m.rows:
        raise err(span, "determinant() takes a square matrix")
    return Val(FLOAT, [_det_of(el.b, _rows(m, args[0].comps), m.cols)])


def _inverse(el, args, span):
    _arity("inverse", args, 1, span)
    m = _matrix_arg("inverse", args[0], span)
    if m.cols != m.rows:
        raise err(span, "inverse() takes a square matrix")
    n = m.cols
    b = el.b
    rows = _rows(m, args[0].comps)
    det = _det_of(b, rows, n)
    inv_det = b.div(b.f(1.0), det)
    out = [None] * (n * n)
    for i in range(n):
        for j in range(n):
            minor = [[rows[r][c] for c in range(n) if c != j] for r in range(n) if r != i]
            cof = _det_of(b, minor, n - 1) if n > 1 else b.f(1.0)
            if (i + j) % 2:
                cof = b.neg(cof)
            # inverse[j][i] (row j, col i) = cof(i, j) / det; column-major index col*n + row
            out[i * n + j] = b.mul(cof, inv_det)
    return Val(m, out)


UNSUPPORTED_FUNCTIONS = {
    name: "texture sampling is outside adelta's GLSL subset"
    for name in ("texture", "texture2D", "textureLod", "textureGrad", "texelFetch", "textureSize",
                 "textureProj", "textureOffset", "texelFetchOffset", "textureCube", "textureProjLod")
}
UNSUPPORTED_FUNCTIONS.update({
    name: "screen-space derivatives are not available in adelta's per-pixel programs"
    for name in ("dFdx", "dFdy", "fwidth")
})
UNSUPPORTED_FUNCTIONS.update({
    name: "bit-level float reinterpretation is not supported"
    for name in ("floatBitsToInt", "floatBitsToUint", "intBitsToFloat", "uintBitsToFloat",
                 "packSnorm2x16", "unpackSnorm2x16", "packUnorm2x16", "unpackUnorm2x16",
                 "packHalf2x16", "unpackHalf2x16")
})

BUILTINS = {
    "sin": unary_builtin(Op.SIN), "cos": unary_builtin(Op.COS), "tan": unary_builtin(Op.TAN),
    "asin": unary_builtin(Op.ASIN), "acos": unary_builtin(Op.ACOS),
    "sinh": unary_builtin(Op.SINH), "cosh": unary_builtin(Op.COSH), "tanh": unary_builtin(Op.TANH),
    "asinh": unary_builtin(Op.ASINH), "acosh": unary_builtin(Op.ACOSH), "atanh": unary_builtin(Op.ATANH),
    "exp": unary_builtin(Op.EXP), "log": unary_builtin(Op.LOG), "exp2": unary_builtin(Op.EXP2),
    "log2": unary_builtin(Op.LOG2), "sqrt": unary_builtin(Op.SQRT),
    "inversesqrt": unary_builtin(Op.RSQRT),
    "floor": unary_builtin(Op.FLOOR), "ceil": unary_builtin(Op.CEIL),
    "round": unary_builtin(Op.ROUND), "roundEven": unary_builtin(Op.ROUND),
    "trunc": unary_builtin(Op.TRUNC),
    "fract": expr_builtin(1, _fract),
    "radians": expr_builtin(1, _radians), "degrees": expr_builtin(1, _degrees),
    "atan": _atan, "abs": _abs, "sign": _sign,
    "pow": expr_builtin(2, lambda b, k, x, y: b.op(Op.POW, x, y)),
    "mod": expr_builtin(2, _mod, allow_scalar=(1,), kinds=("float", "int")),
    "min": expr_builtin(2, _minmax(Op.MIN), allow_scalar=(1,), kinds=("float", "int")),
    "max": expr_builtin(2, _minmax(Op.MAX), allow_scalar=(1,), kinds=("float", "int")),
    "clamp": _clamp_any, "mix": _mix_any,
    "step": expr_builtin(2, _step, allow_scalar=(0,)),
    "smoothstep": expr_builtin(3, _smoothstep, allow_scalar=(0, 1)),
    "length": _length, "distance": _distance, "dot": _dot, "cross": _cross,
    "normalize": _normalize, "faceforward": _faceforward, "reflect": _reflect, "refract": _refract,
    "modf": _modf,
    "lessThan": _compare_vec(Op.LT), "lessThanEqual": _compare_vec(Op.LE),
    "greaterThan": _compare_vec(Op.GT), "greaterThanEqual": _compare_vec(Op.GE),
    "equal": _compare_vec(Op.EQ), "notEqual": _compare_vec(Op.NE),
    "any": _any_all(Op.OR), "all": _any_all(Op.AND), "not": _not,
    "isnan": _isnan, "isinf": _isinf,
    "transpose": _transpose, "matrixCompMult": _matrix_comp_mult, "outerProduct": _outer,
    "determinant": _determinant, "inverse": _inverse,
}
for _name, _h in BUILTINS.items():
    _h.glsl_name = _name if not hasattr(_h, "glsl_name") else _h.glsl_name
for _name, _h in BUILTINS.items():
    _h.glsl_name = _name

# Built-ins with an out parameter: name -> index of that argument.
OUT_BUILTINS = {"modf": 1}


# ------------------------------------------------------------------ operators

ARITH = {"+": Op.ADD, "-": Op.SUB, "*": Op.MUL, "/": Op.DIV}
COMPARE = {"<": Op.LT, ">": Op.GT, "<=": Op.LE, ">=": Op.GE}
INT_OPS = {"%": Op.IMOD, "&": Op.BITAND, "|": Op.BITOR, "^": Op.BITXOR, "<<": Op.SHL, ">>": Op.SHR}


def unary(el, op: str, v: Val, span) -> Val:
    b = el.b
    k = element_kind(v.type)
    if isinstance(v.type, (ArrayType, StructType)):
        raise err(span, f"operator '{op}' cannot be applied to {v.type}")
    if op == "-":
        if k not in ("float", "int"):
            raise err(span, f"operator '-' needs a number, got {v.type}")
        return Val(v.type, [b.neg(c) for c in v.comps])
    if op == "+":
        if k not in ("float", "int"):
            raise err(span, f"operator '+' needs a number, got {v.type}")
        return v
    if op == "!":
        if v.type != BOOL:
            raise err(span, f"operator '!' needs a bool, got {v.type}")
        return Val(BOOL, [b.not_(v.comps[0])])
    if op == "~":
        if k != "int" or isinstance(v.type, MatrixType):
            raise err(span, f"operator '~' needs an integer, got {v.type}")
        return Val(v.type, [b.op(Op.BITNOT, c) for c in v.comps])
    raise err(span, f"unknown operator '{op}'")


def _shape_error(op, l, r, span):
    return err(span, f"operator '{op}' cannot combine {l.type} and {r.type}")


def _unify_kinds(el, op, l, r, span):
    kl, kr = element_kind(l.type), element_kind(r.type)
    if kl is None or kr is None or "bool" in (kl, kr):
        raise _shape_error(op, l, r, span)
    if kl != kr:
        l = _as_float(el, l, span, "operand") if kl == "int" else l
        r = _as_float(el, r, span, "operand") if kr == "int" else r
    return l, r


def binary(el, op: str, l: Val, r: Val, span) -> Val:
    b = el.b
    if op in ("==", "!="):
        if l.type != r.type:
            if el.convertible(l.type, r.type):
                l = el.coerce(l, r.type, span, "operand")
            elif el.convertible(r.type, l.type):
                r = el.coerce(r, l.type, span, "operand")
            else:
                raise _shape_error(op, l, r, span)
        if isinstance(l.type, ArrayType):
            pass
        cmp = Op.EQ if op == "==" else Op.NE
        acc = None
        for x, y in zip(l.comps, r.comps):
            c = b.op(cmp, x, y)
            acc = c if acc is None else (b.and_(acc, c) if op == "==" else b.or_(acc, c))
        return Val(BOOL, [acc])
    if op == "^^":
        if l.type != BOOL or r.type != BOOL:
            raise err(span, f"operands of '^^' must be bool, got {l.type} and {r.type}")
        return Val(BOOL, [b.op(Op.XOR, l.comps[0], r.comps[0])])
    if op in COMPARE:
        if not isinstance(l.type, ScalarType) or not isinstance(r.type, ScalarType):
            raise err(span, f"operator '{op}' compares scalars; got {l.type} and {r.type} "
                      f"(use lessThan() and friends on vectors)")
        l, r = _unify_kinds(el, op, l, r, span)
        return Val(BOOL, [b.op(COMPARE[op], l.comps[0], r.comps[0])])
    if op in INT_OPS:
        kl, kr = element_kind(l.type), element_kind(r.type)
        if kl != "int" or kr != "int":
            hint = " (use mod() for floats)" if op == "%" else ""
            raise err(span, f"operator '{op}' needs integer operands, got {l.type} and {r.type}{hint}")
        return _componentwise(el, INT_OPS[op], op, l, r, span)
    if op in ARITH:
        l, r = _unify_kinds(el, op, l, r, span)
        lt, rt = l.type, r.type
        if op == "*" and (isinstance(lt, MatrixType) or isinstance(rt, MatrixType)) \
                and not (isinstance(lt, ScalarType) or isinstance(rt, ScalarType)):
            return _linear_algebra(el, l, r, span)
        return _componentwise(el, ARITH[op], op, l, r, span)
    raise err(span, f"unknown operator '{op}'")


def _componentwise(el, irop, op, l, r, span) -> Val:
    lt, rt = l.type, r.type
    if lt == rt:
        t = lt
    elif isinstance(lt, ScalarType):
        t = rt
    elif isinstance(rt, ScalarType):
        t = lt
    else:
        raise _shape_error(op, l, r, span)
    if isinstance(t, (ArrayType, StructType)):
        raise _shape_error(op, l, r, span)
    n = t.size
    ls = l.comps if len(l.comps) == n else l.comps * n
    rs = r.comps if len(r.comps) == n else r.comps * n
    return Val(t, [el.b.op(irop, x, y) for x, y in zip(ls, rs)])


def _linear_algebra(el, l, r, span) -> Val:
    b = el.b
    lt, rt = l.type, r.type
    if isinstance(lt, MatrixType) and isinstance(rt, VectorType):
        if lt.cols != rt.n:
            raise _shape_error("*", l, r, span)
        out = [_dot_lists(b, [l.comps[j * lt.rows + i] for j in range(lt.cols)], r.comps)
               for i in range(lt.rows)]
        return Val(VectorType("float", lt.rows), out)
    if isinstance(lt, VectorType) and isinstance(rt, MatrixType):
        if rt.rows != lt.n:
            raise _shape_error("*", l, r, span)
        out = [_dot_lists(b, l.comps, r.comps[j * rt.rows:(j + 1) * rt.rows]) for j in range(rt.cols)]
        return Val(VectorType("float", rt.cols), out)
    if isinstance(lt, MatrixType) and isinstance(rt, MatrixType):
        if lt.cols != rt.rows:
            raise _shape_error("*", l, r, span)
        out = []
        for j in range(rt.cols):
            col = r.comps[j * rt.rows:(j + 1) * rt.rows]
            for i in range(lt.rows):
                out.append(_dot_lists(b, [l.comps[k * lt.rows + i] for k in range(lt.cols)], col))
        return Val(MatrixType(rt.cols, lt.rows), out)
    raise _shape_error("*", l, r, span)


# ------------------------------------------------------------------ constructors

def construct(el, t: Type, args: list[Val], span) -> Val:
    b = el.b
    if isinstance(t, StructType):
        if len(args) != len(t.fields):
            raise err(span, f"constructor of struct {t.name} takes {len(t.fields)} arguments, got {len(args)}")
        comps = []
        for (fname, ft), a in zip(t.fields, args):
            comps.extend(el.coerce(a, ft, span, f"member '{fname}' of {t.name}").comps)
        return Val(t, comps)
    if not args:
        raise err(span, f"constructor {t}() needs arguments")
    for a in args:
        if isinstance(a.type, (ArrayType, StructType)):
            raise err(span, f"{t}() cannot be constructed from {a.type}")
    kinds = t.comps()
    if isinstance(t, ScalarType):
        if len(args) != 1:
            raise err(span, f"{t}() takes one argument, got {len(args)}")
        return Val(t, [el.convert(args[0].comps[0], kinds[0])])
    if isinstance(t, VectorType):
        if len(args) == 1 and isinstance(args[0].type, ScalarType):
            c = el.convert(args[0].comps[0], kinds[0])
            return Val(t, [c] * t.n)
        return Val(t, _gather(el, t, args, span, exact=False))
    if isinstance(t, MatrixType):
        if len(args) == 1 and isinstance(args[0].type, ScalarType):
            d = el.convert(args[0].comps[0], "f")
            z = b.f(0.0)
            return Val(t, [d if i == j else z for j in range(t.cols) for i in range(t.rows)])
        if len(args) == 1 and isinstance(args[0].type, MatrixType):
            src = args[0].type
            out = []
            for j in range(t.cols):
                for i in range(t.rows):
                    if j < src.cols and i < src.rows:
                        out.append(args[0].comps[j * src.rows + i])
                    else:
                        out.append(b.f(1.0 if i == j else 0.0))
            return Val(t, out)
        return Val(t, _gather(el, t, args, span, exact=True))
    raise err(span, f"cannot construct {t}")


def _gather(el, t, args, span, exact):
    need = t.size
    comps = []
    for k, a in enumerate(args):
        if len(comps) >= need:
            raise err(span, f"too many arguments to constructor {t}()")
        comps.extend(a.comps)
    if len(comps) < need:
        raise err(span, f"not enough components for {t}(): need {need}, got {len(comps)}")
    if exact and len(comps) != need and not isinstance(t, VectorType):
        raise err(span, f"{t}() needs exactly {need} components, got {len(comps)}")
    kinds = t.comps()
    return [el.convert(c, k) for c, k in zip(comps[:need], kinds)]
