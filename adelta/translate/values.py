"""Edits that write parameter values into an initialiser's source text.

One rule for every writer of values into a user's file (the GLSL export's
``const`` declarations, ``fitted.adsl``): where the initialiser is a
constructor of number literals (``0.5``, ``-0.5``, ``vec2(0.5, 0.5)``,
``vec3(1.0)`` with equal components, ``float[3](...)``, ``vec2[2](vec2(..),
..)``), each literal is replaced in place, so comments and line breaks inside
it survive, and a literal whose value did not change keeps its spelling;
anything else (an expression, a macro) is replaced whole by a constructor.
Numbers are written by :func:`adelta.source.glsl_float`.
"""

from __future__ import annotations

import math

from adelta.parser import ast as A
from adelta.source import SourceText, format_value, glsl_float

__all__ = ["value_edits", "literal_value"]

_COMPONENTS = {"float": 1, "vec2": 2, "vec3": 3, "vec4": 4}


def literal_value(e) -> float | None:
    """The value of a number literal, optionally signed; None otherwise."""
    if isinstance(e, (A.FloatLit, A.IntLit)):
        return float(e.value)
    if isinstance(e, A.Unary) and e.op in ("-", "+") and isinstance(e.operand, (A.FloatLit, A.IntLit)):
        v = float(e.operand.value)
        return -v if e.op == "-" else v
    return None


def _same(a: float, b: float) -> bool:
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


def value_edits(tx: SourceText, init, base: str, array_len: int | None, vals) -> list[tuple[int, int, str]]:
    """``(start, end, text)`` edits of ``tx`` that make the initialiser
    ``init`` (an AST expression) spell the values ``vals`` of a parameter of
    type ``base`` (an array of ``array_len`` if not None)."""
    edits = _init_edits(tx, init, base, array_len, vals)
    if edits is None:
        s, e = tx.span(init.span)
        return [(s, e, format_value(base, array_len, vals))]
    return edits


def _init_edits(tx, init, base, array_len, vals):
    n = _COMPONENTS[base]
    if array_len is None:
        return _vector_edits(tx, init, base, n, vals)
    if not (isinstance(init, A.Call) and (init.callee.is_array or init.callee.array_size is not None)
            and init.callee.name == base and len(init.args) == array_len):
        return None
    out = []
    for k, arg in enumerate(init.args):
        if arg.span == init.span:
            return None
        chunk = vals[k * n:(k + 1) * n]
        sub = _vector_edits(tx, arg, base, n, chunk)
        if sub is None:
            s, e = tx.span(arg.span)
            out.append((s, e, format_value(base, None, chunk)))
        else:
            out.extend(sub)
    return out


def _vector_edits(tx, e, base, n, vals):
    if n == 1:
        return _scalar_edit(tx, e, vals[0])
    if not (isinstance(e, A.Call) and e.callee.name == base and not e.callee.is_array
            and e.callee.array_size is None):
        return None
    if any(a.span == e.span for a in e.args):
        return None  # from a macro expansion
    if len(e.args) == 1 and literal_value(e.args[0]) is not None:
        if all(_same(v, vals[0]) for v in vals):
            return _scalar_edit(tx, e.args[0], vals[0])
        return None
    if len(e.args) == n and all(literal_value(a) is not None for a in e.args):
        out = []
        for a, v in zip(e.args, vals):
            out.extend(_scalar_edit(tx, a, v))
        return out
    return None


def _scalar_edit(tx, e, v):
    lv = literal_value(e)
    if lv is None:
        return None
    s, end = tx.span(e.span)
    if isinstance(e, A.FloatLit) or (isinstance(e, A.Unary) and isinstance(e.operand, A.FloatLit)):
        lit = e if isinstance(e, A.FloatLit) else e.operand
        ls, le = tx.span(lit.span)
        if _same(lv, v) and tx.text[ls:le] == lit.text:
            return []
    return [(s, end, glsl_float(v))]
