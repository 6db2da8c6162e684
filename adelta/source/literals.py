"""The one writer of number literals into GLSL / .adsl source."""

from __future__ import annotations

import math

from adelta.diagnostics import AdeltaError

__all__ = ["glsl_float", "format_value", "int_text_value"]


def glsl_float(v: float) -> str:
    """A GLSL float literal for ``v``: repr-exact, always with a decimal
    point or an exponent (``1.0``, ``0.21``, ``1.0e-06``, ``-2.5``)."""
    v = float(v)
    if not math.isfinite(v):
        raise AdeltaError(f"cannot write the non-finite value {v} as a GLSL literal")
    text = repr(v)
    if "e" in text:
        mant, exp = text.split("e")
        if "." not in mant:
            mant += ".0"
        return f"{mant}e{exp}"
    if "." not in text:
        text += ".0"
    return text


def format_value(base: str, array_len: int | None, values) -> str:
    """A GLSL constructor expression for a parameter value of type ``base``
    (``float``, ``vec2`` .. ``vec4``), an array of ``array_len`` of them if
    given: ``vec2(0.5, 0.25)``, ``vec3(1.0)`` where the components agree,
    ``float[2](0.1, 0.2)``."""
    vals = [float(v) for v in values]
    n = {"float": 1, "vec2": 2, "vec3": 3, "vec4": 4}[base]

    def one(chunk):
        if n == 1:
            return glsl_float(chunk[0])
        if all(c == chunk[0] and math.copysign(1, c) == math.copysign(1, chunk[0]) for c in chunk):
            return f"{base}({glsl_float(chunk[0])})"
        return f"{base}({', '.join(glsl_float(c) for c in chunk)})"

    if array_len is None:
        return one(vals)
    elems = [one(vals[i:i + n]) for i in range(0, len(vals), n)]
    return f"{base}[{array_len}]({', '.join(elems)})"


def int_text_value(lit: str) -> int:
    """The value of a GLSL int literal spelling (decimal, 0x hex, 0 octal)."""
    if lit[:2].lower() == "0x":
        return int(lit, 16)
    if len(lit) > 1 and lit.startswith("0"):
        return int(lit, 8)
    return int(lit)
