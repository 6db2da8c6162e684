"""Plain automatic differentiation on the IR, and the tags the lowering
leaves for the gradient rules.

``PARTIALS`` gives, for each smooth or C0 operation, its partial
derivatives as IR built from the operands, written to be finite everywhere
(numerical safety by design: ``log`` at 0 gives 1e4 as in the reference
implementation, ``sqrt`` at 0 gives 0, divisions by zero give 0).  These are
the AD rules, and the fallback of the Aδ composition rule
(``adelta.transform.rules``).  ``reverse_ad`` differentiates a
sub-computation built in a ``Builder`` by reverse mode (the ray march's
implicit-function gradient at its hit point, the SDF's normal).

The tags are instruction attributes that ``adelta.sema.raymarch`` puts on
what it lowers and ``adelta.transform`` reads: ``NO_DIRAC`` (a select whose
condition's jump is accounted for elsewhere), ``(CREASE, label)`` (a
comparison or jump of march ``label``'s normal: an interior crease) and
``(RAYMARCH_HIT, label)`` (a ray-marched hit flag's comparison).
"""

from __future__ import annotations

import math

from adelta.ir.ops import Op, OPS
from adelta.ir.program import STOPGRAD, stop_gradient

__all__ = ["PARTIALS", "reverse_ad", "fl", "dot", "safe_div", "finite_or_zero", "LOG_GUARD",
           "NO_DIRAC", "CREASE", "RAYMARCH_HIT"]

LOG_GUARD = 1e4  # d log(x)/dx at x <= 0, as the reference implementation

NO_DIRAC = ("no-dirac",)  # attr of a select whose condition's jump is accounted for elsewhere
CREASE = "crease"  # attr (CREASE, label) of a comparison or jump of march label's normal: an interior crease
RAYMARCH_HIT = "raymarch-hit"  # attr (RAYMARCH_HIT, label) of a ray-marched hit flag's comparison


# ------------------------------------------------------------------ safe building blocks

def fl(b, v):
    """v as a float IR value."""
    t = b.type_of(v)
    if t == "f":
        return v
    return b.op(Op.ITOF, v) if t == "i" else b.op(Op.BTOF, v)


def dot(b, xs, ys):
    """Dot product of two equal-length lists of float IR values."""
    acc = b.mul(xs[0], ys[0])
    for x, y in zip(xs[1:], ys[1:]):
        acc = b.add(acc, b.mul(x, y))
    return acc


def safe_div(b, n, d):
    zero = b.f(0.0)
    is_zero = b.op(Op.EQ, d, zero)
    return b.select(is_zero, zero, b.div(n, b.select(is_zero, b.f(1.0), d)))


def finite_or_zero(b, v):
    return b.select(b.op(Op.LT, b.op(Op.ABS, v), b.f(math.inf)), v, b.f(0.0))


def _rsqrt_pos(b, x):
    """1/sqrt(x) for x > 0, 0 otherwise."""
    return b.select(b.op(Op.GT, x, b.f(0.0)), b.op(Op.RSQRT, b.op(Op.MAX, x, b.f(1e-38))), b.f(0.0))


def _one_minus_sq(b, x):
    return b.sub(b.f(1.0), b.mul(x, x))


# ------------------------------------------------------------------ AD partials

def _p_sin(b, x):
    return [b.op(Op.COS, x)]


def _p_cos(b, x):
    return [b.neg(b.op(Op.SIN, x))]


def _p_tan(b, x):
    t = b.op(Op.TAN, x)
    return [finite_or_zero(b, b.add(b.f(1.0), b.mul(t, t)))]


def _p_asin(b, x):
    return [_rsqrt_pos(b, _one_minus_sq(b, x))]


def _p_acos(b, x):
    return [b.neg(_rsqrt_pos(b, _one_minus_sq(b, x)))]


def _p_atan(b, x):
    return [b.div(b.f(1.0), b.add(b.f(1.0), b.mul(x, x)))]


def _p_sinh(b, x):
    return [finite_or_zero(b, b.op(Op.COSH, x))]


def _p_cosh(b, x):
    return [finite_or_zero(b, b.op(Op.SINH, x))]


def _p_tanh(b, x):
    t = b.op(Op.TANH, x)
    return [_one_minus_sq(b, t)]


def _p_asinh(b, x):
    return [b.op(Op.RSQRT, b.add(b.mul(x, x), b.f(1.0)))]


def _p_acosh(b, x):
    return [_rsqrt_pos(b, b.sub(b.mul(x, x), b.f(1.0)))]


def _p_atanh(b, x):
    return [finite_or_zero(b, safe_div(b, b.f(1.0), _one_minus_sq(b, x)))]


def _p_exp(b, x):
    return [finite_or_zero(b, b.op(Op.EXP, x))]


def _p_log(b, x):
    return [b.select(b.op(Op.GT, x, b.f(0.0)), finite_or_zero(b, b.div(b.f(1.0), x)), b.f(LOG_GUARD))]


def _p_exp2(b, x):
    return [finite_or_zero(b, b.mul(b.f(math.log(2.0)), b.op(Op.EXP2, x)))]


def _p_log2(b, x):
    inv = _p_log(b, x)[0]
    return [b.mul(inv, b.f(1.0 / math.log(2.0)))]


def _p_sqrt(b, x):
    return [b.mul(b.f(0.5), _rsqrt_pos(b, x))]


def _p_rsqrt(b, x):
    r = _rsqrt_pos(b, x)
    return [finite_or_zero(b, b.mul(b.f(-0.5), b.mul(r, b.mul(r, r))))]


def _p_pow(b, x, y):
    dx = finite_or_zero(b, b.mul(y, b.op(Op.POW, x, b.sub(y, b.f(1.0)))))
    dx = b.select(b.op(Op.EQ, y, b.f(0.0)), b.f(0.0), dx)
    pos = b.op(Op.GT, x, b.f(0.0))
    dy = b.select(pos, finite_or_zero(b, b.mul(b.op(Op.LOG, b.op(Op.MAX, x, b.f(1e-38))),
                                               b.op(Op.POW, x, y))), b.f(0.0))
    return [dx, dy]


def _p_atan2(b, y, x):
    r2 = b.add(b.mul(x, x), b.mul(y, y))
    return [safe_div(b, x, r2), safe_div(b, b.neg(y), r2)]


def _p_add(b, x, y):
    one = b.f(1.0)
    return [one, one]


def _p_sub(b, x, y):
    return [b.f(1.0), b.f(-1.0)]


def _p_mul(b, x, y):
    return [fl(b, y), fl(b, x)]


def _p_div(b, x, y):
    x, y = fl(b, x), fl(b, y)
    inv = safe_div(b, b.f(1.0), y)
    return [inv, b.neg(finite_or_zero(b, b.mul(x, b.mul(inv, inv))))]


def _p_neg(b, x):
    return [b.f(-1.0)]


def _p_abs(b, x):
    return [fl(b, b.op(Op.SIGN, x))]


def _p_min(b, x, y):
    take_x = b.op(Op.LE, x, y)
    return [b.op(Op.BTOF, take_x), b.op(Op.BTOF, b.not_(take_x))]


def _p_max(b, x, y):
    take_x = b.op(Op.GE, x, y)
    return [b.op(Op.BTOF, take_x), b.op(Op.BTOF, b.not_(take_x))]


def _p_identity(b, x):
    return [b.f(1.0)]


PARTIALS = {
    Op.SIN: _p_sin, Op.COS: _p_cos, Op.TAN: _p_tan, Op.ASIN: _p_asin, Op.ACOS: _p_acos,
    Op.ATAN: _p_atan, Op.SINH: _p_sinh, Op.COSH: _p_cosh, Op.TANH: _p_tanh,
    Op.ASINH: _p_asinh, Op.ACOSH: _p_acosh, Op.ATANH: _p_atanh, Op.EXP: _p_exp,
    Op.LOG: _p_log, Op.EXP2: _p_exp2, Op.LOG2: _p_log2, Op.SQRT: _p_sqrt, Op.RSQRT: _p_rsqrt,
    Op.POW: _p_pow, Op.ATAN2: _p_atan2, Op.ADD: _p_add, Op.SUB: _p_sub, Op.MUL: _p_mul,
    Op.DIV: _p_div, Op.NEG: _p_neg, Op.ABS: _p_abs, Op.MIN: _p_min, Op.MAX: _p_max,
    Op.ITOF: _p_identity, Op.BTOF: _p_identity, Op.BTOI: _p_identity,
}


# ------------------------------------------------------------------ local AD

def reverse_ad(b, root: int, inner, accept, *, dirac_free: bool = False,
               through_nb: bool = False) -> dict[int, int]:
    """∂root/∂v for the inputs v of a sub-computation built in ``b``, by
    reverse-mode AD from ``root`` down through the values ``inner(k)``
    says belong to it: the taken branch of each select, the AD partials of
    the other float operations, nothing through gradient stops.  A
    contribution reaches only values ``accept`` lets through; the result
    maps the accepted values outside the computation to their adjoints.
    With ``dirac_free`` the piecewise-constant parts (select masks,
    min/max/abs partials) carry no Dirac terms of their own; with
    ``through_nb`` a neighbour read passes its adjoint to its operand (the
    neighbour's value taken to move as this pixel's does)."""
    zero = b.f(0.0)
    adj = {root: b.f(1.0)}
    out: dict[int, int] = {}
    for k in range(root, -1, -1):
        if not adj:
            break
        a = adj.pop(k, None)
        if a is None:
            continue
        if not inner(k):
            out[k] = a
            continue
        ins = b.program.instrs[k]
        if ins.type != "f" or ins.attr == STOPGRAD or not ins.args:
            continue
        if ins.op is Op.NB and through_nb:
            contribs = [(ins.args[0], a)]
        elif ins.op is Op.SELECT:
            c, l, r = ins.args
            attr = NO_DIRAC if dirac_free else None
            contribs = [(l, b.op(Op.SELECT, c, a, zero, attr=attr)),
                        (r, b.op(Op.SELECT, c, zero, a, attr=attr))]
        elif ins.op in PARTIALS and OPS[ins.op].kind in ("smooth", "c0"):
            parts = PARTIALS[ins.op](b, *ins.args)
            if dirac_free and OPS[ins.op].kind == "c0":  # masks and signs
                parts = [stop_gradient(b, p) for p in parts]
            contribs = [(x, b.mul(a, p)) for x, p in zip(ins.args, parts)]
        else:
            continue
        for x, c in contribs:
            if accept(x) and b.type_of(x) == "f":
                adj[x] = c if x not in adj else b.add(adj[x], c)
    return out
