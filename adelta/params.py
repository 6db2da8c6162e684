"""Shader parameters as the rest of adelta sees them.

A ``param`` declaration becomes a ``ParamInfo``: a name, a GLSL type
(``float``, ``vec2``, ``vec3``, ``vec4``, or a fixed-size array of these),
its initial value flattened to floats, an optional per-component range, an
optional restart interval (``init in [LO, HI]``: where restarts draw the
parameter's components from, inside the range) and, after continuity
analysis, whether it is a Dirac parameter.  Parameter
values travel through adelta as flat float64 vectors in declaration order;
``ParamLayout`` maps names and components (``center.y``, ``r[3]``,
``col[2].z``) to offsets in that vector.

The option-value rules (``finite_number``, ``positive_number``, ``count``,
``seed_value``, ``positive_numbers``, ``parse_rv_scale``) live here too: the
command line's argparse types and the Python API check values with the same
functions (the API through ``checked``: an ``OptionError`` naming the Python
parameter).
"""

from __future__ import annotations

import math

from dataclasses import dataclass, field

import numpy as np

from adelta.diagnostics import NO_SPAN, OptionError, Span

BASE_SIZES = {"float": 1, "vec2": 2, "vec3": 3, "vec4": 4}
SWIZZLE = "xyzw"


@dataclass
class ParamInfo:
    name: str
    base: str  # float vec2 vec3 vec4
    array_len: int | None
    init: tuple[float, ...]
    lo: float | None = None
    hi: float | None = None
    dirac: bool = False
    span: Span = field(default=NO_SPAN, repr=False)
    init_span: Span = field(default=NO_SPAN, repr=False)
    annotations: tuple[str, ...] = ()
    init_lo: float | None = None  # the restart interval, ``init in [init_lo, init_hi]``
    init_hi: float | None = None

    @property
    def ncomp(self) -> int:
        return BASE_SIZES[self.base]

    @property
    def size(self) -> int:
        return self.ncomp * (self.array_len or 1)

    @property
    def type_name(self) -> str:
        return f"{self.base}[{self.array_len}]" if self.array_len is not None else self.base

    @property
    def bounded(self) -> bool:
        return self.lo is not None and self.hi is not None

    @property
    def init_range(self) -> tuple[float, float] | None:
        """``(LO, HI)`` of the ``init in [LO, HI]`` clause, None without one."""
        return (self.init_lo, self.init_hi) if self.init_lo is not None and self.init_hi is not None else None

    def component_names(self) -> list[str]:
        names = []
        count = self.array_len if self.array_len is not None else 1
        for i in range(count):
            stem = f"{self.name}[{i}]" if self.array_len is not None else self.name
            if self.ncomp == 1:
                names.append(stem)
            else:
                names.extend(f"{stem}.{SWIZZLE[c]}" for c in range(self.ncomp))
        return names

    def outside_range(self, flat=None) -> list[tuple[str, float]]:
        """(component name, value) of each component of ``flat`` (default:
        the initial value) outside the declared range."""
        if not self.bounded:
            return []
        vals = self.init if flat is None else flat
        return [(n, float(v)) for n, v in zip(self.component_names(), vals) if not self.lo <= v <= self.hi]

    def nested(self, flat) -> object:
        """The JSON shape of a value: a number, a list, or a list of lists."""
        vals = [float(v) for v in flat]
        if self.array_len is None:
            return vals[0] if self.ncomp == 1 else vals
        if self.ncomp == 1:
            return vals
        return [vals[i:i + self.ncomp] for i in range(0, len(vals), self.ncomp)]


class ParamLayout:
    """Offsets of every parameter component in the flat parameter vector."""

    def __init__(self, params: list[ParamInfo]):
        self.params = list(params)
        self.offsets: dict[str, int] = {}
        self.by_name: dict[str, ParamInfo] = {}
        off = 0
        self.component_names: list[str] = []
        for p in self.params:
            self.offsets[p.name] = off
            self.by_name[p.name] = p
            self.component_names.extend(p.component_names())
            off += p.size
        self.size = off
        self.index_of = {n: i for i, n in enumerate(self.component_names)}

    def __len__(self):
        return self.size

    def init_vector(self) -> np.ndarray:
        out = np.zeros(self.size, dtype=np.float64)
        for p in self.params:
            out[self.offsets[p.name]:self.offsets[p.name] + p.size] = p.init
        return out

    def lo_hi(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-component ranges; unbounded components get NaN."""
        lo = np.full(self.size, np.nan)
        hi = np.full(self.size, np.nan)
        for p in self.params:
            if p.bounded:
                o = self.offsets[p.name]
                lo[o:o + p.size] = p.lo
                hi[o:o + p.size] = p.hi
        return lo, hi

    def init_lo_hi(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-component restart intervals (``init in``); NaN where the
        declaration has none."""
        lo = np.full(self.size, np.nan)
        hi = np.full(self.size, np.nan)
        for p in self.params:
            if p.init_range is not None:
                o = self.offsets[p.name]
                lo[o:o + p.size], hi[o:o + p.size] = p.init_range
        return lo, hi

    def component(self, spec: str) -> int:
        """Index of a component named like ``radius``, ``center.y``,
        ``r[3]`` or ``col[1].z``; raises KeyError with a message."""
        s = spec.strip()
        if s in self.index_of:
            return self.index_of[s]
        if s in self.by_name and self.by_name[s].size == 1:
            return self.offsets[s]
        # Accept rgba/stpq swizzle letters too.
        alt = s
        for a, b in zip("rgba", "xyzw"):
            if alt.endswith("." + a):
                alt = alt[:-1] + b
        for a, b in zip("stpq", "xyzw"):
            if alt.endswith("." + a):
                alt = alt[:-1] + b
        if alt in self.index_of:
            return self.index_of[alt]
        base = s.split(".")[0].split("[")[0]
        if base not in self.by_name:
            known = ", ".join(p.name for p in self.params) or "none"
            raise KeyError(f"unknown parameter '{base}' (parameters: {known})")
        p = self.by_name[base]
        listing = ", ".join(p.component_names()[:8]) + (", ..." if p.size > 8 else "")
        if s == base:
            raise KeyError(f"'{s}' is a {p.type_name} of {p.size} components; name one of them: {listing}")
        raise KeyError(f"'{s}' is not a component of parameter '{base}' ({p.type_name}); "
                       f"components: {listing}")

    def values_dict(self, vec) -> dict[str, object]:
        return {p.name: p.nested(vec[self.offsets[p.name]:self.offsets[p.name] + p.size])
                for p in self.params}


def parse_rv_scale(spec, what: str = "") -> tuple[float | None, tuple[tuple[str, float], ...]]:
    """A random-variable scale (``--rv-scale``, ``rv_scale=``): a default
    fraction and per-parameter fractions, from ``0.05``,
    ``"0.05,ring_tilt=2,center.x=0.1"``, ``"ring_tilt=2"`` or a dict
    ``{"ring_tilt": 2.0}`` (key ``""`` or None: the default).  Raises
    ValueError naming a bad entry (after ``what``, as every rule here)."""
    if spec is None:
        return None, ()
    if isinstance(spec, (int, float)):
        return positive_number(what, spec), ()
    items = list(spec.items()) if isinstance(spec, dict) else \
        [tuple(part.split("=", 1)) if "=" in part else (None, part)
         for part in str(spec).split(",") if part.strip()]
    default, named = None, []
    for name, value in items:
        if name is None or str(name).strip() == "":
            default = positive_number(what, value)
        else:
            label = f"{what} {str(name).strip()}".strip()
            named.append((str(name).strip(), positive_number(label, value)))
    return default, tuple(named)


# ---------------------------------------------------------------- option values
#
# One rule per kind of numeric option, shared by every command's argparse
# ``type=`` (adelta.cli) and the Python API (adelta.api, adelta.fit,
# adelta.evaluate, through ``checked``).  Each raises ValueError with a
# message that starts with ``what`` (an option name such as ``--repeat``), or
# with "must be ..." when ``what`` is empty (argparse prefixes the option
# itself; ``checked`` the Python parameter's name).


def checked(rule, name: str, value):
    """``rule`` applied to the value of the Python parameter ``name``; its
    ValueError as an ``OptionError`` naming ``name`` (``iters must be an
    integer >= 1, got 0``), which the command line shows with the flag."""
    try:
        return rule("", value)
    except ValueError as exc:
        raise OptionError(name, f" {exc}") from None


def _message(what: str, text: str) -> str:
    return f"{what} {text}" if what else text


def _float(what: str, value) -> float:
    if isinstance(value, bool):
        raise ValueError(_message(what, f"must be a number, got {value!r}"))
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(_message(what, f"must be a number, got {value!r}")) from None


def finite_number(what: str, value) -> float:
    """``value`` as a finite float (NaN and infinities refused)."""
    v = _float(what, value)
    if not math.isfinite(v):
        raise ValueError(_message(what, f"must be a finite number, got {value!r}"))
    return v


def positive_number(what: str, value) -> float:
    """``value`` as a finite positive float; ValueError naming ``what``."""
    v = _float(what, value)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(_message(what, f"must be a positive number, got {value!r}"))
    return v


def integer(what: str, value, minimum: int | None = None) -> int:
    """``value`` as an int (an int, a numpy integer, or a string of digits;
    never a bool or a float), at least ``minimum`` when given."""
    bound = "" if minimum is None else f" >= {minimum}"
    if isinstance(value, bool):
        raise ValueError(_message(what, f"must be an integer{bound}, got {value!r}"))
    if isinstance(value, (int, np.integer)):
        v = int(value)
    else:
        try:
            v = int(str(value).strip(), 10)
        except ValueError:
            raise ValueError(_message(what, f"must be an integer{bound}, got {value!r}")) from None
    if minimum is not None and v < minimum:
        raise ValueError(_message(what, f"must be an integer{bound}, got {value!r}"))
    return v


def count(what: str, value) -> int:
    """An integer >= 1 (iterations, restarts, samples, repeats, jobs)."""
    return integer(what, value, 1)


def seed_value(what: str, value) -> int:
    """An integer >= 0 (a random seed)."""
    return integer(what, value, 0)


def positive_numbers(what: str, value) -> list[float]:
    """A comma list of positive numbers (``1e-1,1e-2``), or a sequence."""
    parts = [p for p in str(value).split(",") if p.strip()] if isinstance(value, str) else list(value)
    if not parts:
        raise ValueError(_message(what, f"must be one or more positive numbers, got {value!r}"))
    return [positive_number(what, p) for p in parts]
