"""Parameter files: JSON objects mapping parameter names to values.

``{"center": [0.5, 0.5], "radius": 0.25, "r": [0.1, 0.2, ...]}`` is what
``--params``, ``--init`` and a fit's ``params.json`` hold.  A ``float`` is a
number, a ``vecN`` a list of N numbers, an array of floats a flat list, and
an array of vectors either nested (``[[x, y, z], ...]``) or flat.  A
parameter left out keeps its current value.

Loading is strict about anything that would silently give the wrong
picture (an unknown name, the wrong type or length, NaN or infinity: all
errors naming the key) and lenient about values outside a parameter's
range, which bounds restarts and scales the optimisation but does not
constrain the value: those only warn.

Dumping is deterministic: the same vector always gives the same bytes, with
every float written in its shortest round-trip form (``repr``), so loading a
dump gives back exactly the vector that was saved.
"""

from __future__ import annotations

import difflib
import json
import math
import os
from pathlib import Path

import numpy as np

from adelta.diagnostics import FileError
from adelta.io.atomic import atomic_write_text
from adelta.params import ParamInfo, ParamLayout

PathLike = str | os.PathLike

# A list of numbers is written on one line when the line stays this short.
LINE_WIDTH = 78


class _DuplicateKey(Exception):
    def __init__(self, key: str):
        self.key = key


def _reject_duplicates(pairs):
    out = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def _json_kind(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, list):
        return "a list"
    return "a number"


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _to_float(value) -> float:
    try:
        return float(value)
    except OverflowError:  # an integer literal beyond the double range
        return math.inf if value > 0 else -math.inf


def _expected_shape(p: ParamInfo) -> str:
    if p.array_len is None:
        return "a number" if p.ncomp == 1 else f"a list of {p.ncomp} numbers"
    if p.ncomp == 1:
        return f"a list of {p.array_len} numbers"
    return (f"a list of {p.array_len} lists of {p.ncomp} numbers "
            f"(or a flat list of {p.size} numbers)")


def _flatten_value(path: Path, p: ParamInfo, value) -> list[float]:
    """The components of one parameter's JSON value, checked for shape and
    type (not yet for finiteness)."""
    def fail(message: str):
        raise FileError(str(path), f"parameter '{p.name}' ({p.type_name}): {message}")

    if p.array_len is None and p.ncomp == 1:
        if not _is_number(value):
            fail(f"expected a number, got {_json_kind(value)}")
        return [_to_float(value)]
    if not isinstance(value, list):
        fail(f"expected {_expected_shape(p)}, got {_json_kind(value)}")

    nested = p.array_len is not None and p.ncomp > 1 and any(isinstance(v, list) for v in value)
    if nested:
        if len(value) != p.array_len:
            fail(f"expected {p.array_len} elements of {p.ncomp} numbers, got {len(value)} elements")
        flat: list = []
        for i, element in enumerate(value):
            if not isinstance(element, list):
                fail(f"element {i} is {_json_kind(element)}; expected a list of {p.ncomp} numbers "
                     "(do not mix nested and flat values)")
            if len(element) != p.ncomp:
                fail(f"element {i} has {len(element)} numbers, expected {p.ncomp}")
            flat.extend(element)
    else:
        if len(value) != p.size:
            fail(f"expected {_expected_shape(p)}, got a list of {len(value)}")
        flat = value
    for i, v in enumerate(flat):
        if not _is_number(v):
            fail(f"{p.component_names()[i]} is {_json_kind(v)}, expected a number")
    return [_to_float(v) for v in flat]


def _unknown_name_message(name: str, layout: ParamLayout) -> str:
    known = [p.name for p in layout.params]
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    if close:
        return f"unknown parameter '{name}'; did you mean '{close[0]}'?"
    listing = ", ".join(known) if known else "the shader has none"
    return f"unknown parameter '{name}' (parameters: {listing})"


def _format_bound(x: float) -> str:
    return repr(float(x))


def load_params(path: PathLike, layout: ParamLayout,
                base: np.ndarray | None = None) -> tuple[np.ndarray, list[str]]:
    """Read a parameter file into a flat float64 vector laid out by
    ``layout``, starting from ``base`` (default: the layout's initial
    values).  Returns the vector and a list of warnings (values outside a
    parameter's range).  Raises ``FileError`` naming the key for: a file
    that is missing or not valid JSON (with line:col), a top level that is
    not an object, a repeated key, an unknown name (suggesting the closest
    one), a value of the wrong type or length, or a NaN or infinite
    component (JSON's ``NaN``/``Infinity`` literals, or numbers too large
    for a double).  Warnings name the key, the first component outside the
    range, its value and the range; one warning per parameter."""
    path = Path(path)
    if base is None:
        vec = layout.init_vector()
    else:
        vec = np.array(base, dtype=np.float64).reshape(-1)
        if vec.size != layout.size:
            raise ValueError(f"base vector has {vec.size} components, the layout {layout.size}")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileError(str(path), "no such file") from None
    except IsADirectoryError:
        raise FileError(str(path), "is a directory, not a parameter file") from None
    except UnicodeDecodeError as exc:
        raise FileError(str(path), f"not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise FileError(str(path), f"cannot read: {exc.strerror or exc}") from None

    try:
        data = json.loads(text, object_pairs_hook=_reject_duplicates)
    except json.JSONDecodeError as exc:
        raise FileError(str(path), f"not valid JSON at line {exc.lineno}:{exc.colno}: {exc.msg}") from None
    except ValueError as exc:  # e.g. an integer with more digits than Python converts
        raise FileError(str(path), f"not a valid parameter file: {exc}") from None
    except _DuplicateKey as exc:
        raise FileError(str(path), f"key '{exc.key}' appears more than once") from None
    except RecursionError:
        raise FileError(str(path), "not a parameter file: nested too deeply") from None
    if not isinstance(data, dict):
        raise FileError(str(path), "expected a JSON object mapping parameter names to values, "
                                   f"got {_json_kind(data)}")

    warnings: list[str] = []
    for name, value in data.items():
        p = layout.by_name.get(name)
        if p is None:
            raise FileError(str(path), _unknown_name_message(name, layout))
        components = _flatten_value(path, p, value)
        names = p.component_names()
        for i, v in enumerate(components):
            if not math.isfinite(v):
                what = "NaN" if math.isnan(v) else "infinite"
                raise FileError(str(path), f"parameter '{p.name}': {names[i]} is {what}")
        if p.bounded:
            outside = [i for i, v in enumerate(components) if not p.lo <= v <= p.hi]
            if outside:
                first = outside[0]
                more = f" (and {len(outside) - 1} more components)" if len(outside) > 1 else ""
                warnings.append(f"parameter '{p.name}': {names[first]} = {components[first]!r} is outside "
                                f"its range [{_format_bound(p.lo)}, {_format_bound(p.hi)}]{more}")
        offset = layout.offsets[name]
        vec[offset:offset + p.size] = components
    return vec, warnings


def _number(x: float) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"cannot write a non-finite value ({x!r}) to a parameter file")
    return repr(x)


def _number_list(values: list[float], indent: str, prefix_len: int) -> str:
    """A JSON list of numbers: on one line when it is one vector (at most 4
    numbers) or fits in LINE_WIDTH after ``prefix_len`` characters,
    otherwise wrapped, several per line."""
    items = [_number(v) for v in values]
    one_line = "[" + ", ".join(items) + "]"
    if len(items) <= 4 or prefix_len + len(one_line) + 1 <= LINE_WIDTH:
        return one_line
    inner = indent + "  "
    lines: list[str] = []
    line = ""
    for item in items:
        piece = item + ","
        if line and len(inner) + len(line) + 1 + len(piece) > LINE_WIDTH:
            lines.append(inner + line)
            line = piece
        else:
            line = f"{line} {piece}" if line else piece
    lines.append(inner + line)
    lines[-1] = lines[-1][:-1]  # no comma after the last item
    return "[\n" + "\n".join(lines) + "\n" + indent + "]"


def dump_params(layout: ParamLayout, vec) -> str:
    """The parameter file for ``vec``: a JSON object with the parameters in
    declaration order, two-space indents, short lists of numbers on one
    line, arrays of vectors as lists of lists, floats in ``repr`` form, and
    a trailing newline.  Deterministic: equal vectors give equal text."""
    values = np.asarray(vec, dtype=np.float64).reshape(-1)
    if values.size != layout.size:
        raise ValueError(f"vector has {values.size} components, the layout {layout.size}")
    if not layout.params:
        return "{}\n"
    entries = []
    for p in layout.params:
        offset = layout.offsets[p.name]
        flat = values[offset:offset + p.size]
        key = "  " + json.dumps(p.name) + ": "
        if p.array_len is None and p.ncomp == 1:
            text = _number(flat[0])
        elif p.array_len is None or p.ncomp == 1:
            text = _number_list(list(flat), "  ", len(key))
        else:
            rows = [_number_list(list(flat[i:i + p.ncomp]), "    ", 4)
                    for i in range(0, p.size, p.ncomp)]
            text = "[\n" + ",\n".join("    " + r for r in rows) + "\n  ]"
        entries.append(key + text)
    return "{\n" + ",\n".join(entries) + "\n}\n"


def save_params(path: PathLike, layout: ParamLayout, vec) -> None:
    """Write ``dump_params(layout, vec)`` to ``path`` atomically."""
    atomic_write_text(path, dump_params(layout, vec))
