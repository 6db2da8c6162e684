"""Shadertoy GLSL to ``.adsl`` (the library side of ``adelta import``).

    adelta import shader.glsl --param radius=0.05:0.5 --param COLOR -o shader.adsl

Each ``--param NAME[=LO:HI]`` names a constant of the shader that becomes a
``param`` declaration:

- a global ``const`` of type float, vec2, vec3, vec4 (or an array of these):
  ``const vec3 COLOR = vec3(0.9, 0.2, 0.1);`` becomes ``param vec3 COLOR =
  vec3(0.9, 0.2, 0.1) in [0.0, 1.0];`` (only the keyword changes and the
  range is added, so the line keeps its layout and comment; a declaration of
  several names is split, one declaration per line);
- an object-like ``#define NAME <number>`` at top level (``#define R 0.5``,
  ``#define R (-0.5)``) becomes ``param float R = 0.5 in [...];`` in place of
  the directive.

The range is the one given, or inferred and reported on stderr: [0, 1] for a
vec3/vec4 whose components all lie in [0, 1] (a colour), [0, 2v] for a
positive value v (the largest component for vectors), [v - 1, v + 1]
otherwise; an inferred end at which the shader renders a NaN or infinite
pixel (a divisor at 0, say; probed on the numpy backend at 32x32 with the
other parameters at their values) is moved towards the value until it
renders finite values.  Every other byte of the file is kept.

Errors (exit status 2): a name with no global ``const`` or ``#define``, a
name that is not a constant (a function, a mutable global, a function-like
macro, a ``#define`` that is not a number), an integer constant (parameters
are floats), and every error of the shader itself: the input and the result
are both run through the compiler (``Shader.from_source``), so a feature
outside the subset is reported at its location in the input.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from adelta.diagnostics import AdeltaError, FileError, OptionError, SourceFile, Span
from adelta.source import SourceText, glsl_float

__all__ = ["import_glsl", "ImportResult", "parse_param_spec", "infer_range"]

_NUMBER = r"(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?[fF]?"
_DEFINE_NUMBER = re.compile(r"^\(?\s*(?P<num>[-+]?\s*" + _NUMBER + r")\s*\)?$")
_INT = re.compile(r"^[-+]?\s*(?:0[xX][0-9a-fA-F]+|\d+)[uU]?$")


@dataclass
class ParamSpec:
    name: str
    lo: float | None = None
    hi: float | None = None
    text: str = ""


@dataclass
class ImportResult:
    text: str
    params: list[str]
    notes: list[str] = field(default_factory=list)  # inferred ranges, for stderr


def parse_param_spec(spec: str) -> ParamSpec:
    """``NAME`` or ``NAME=LO:HI``."""
    text = spec.strip()
    name, sep, rng = text.partition("=")
    name = name.strip()
    if not re.fullmatch(r"[A-Za-z_]\w*", name):
        raise OptionError("params", f" '{spec}': expected NAME or NAME=LO:HI")
    if not sep:
        return ParamSpec(name, text=spec)
    lo_text, colon, hi_text = rng.partition(":")
    try:
        if not colon:
            raise ValueError
        lo, hi = float(lo_text), float(hi_text)
    except ValueError:
        raise OptionError("params", f" '{spec}': the range must be LO:HI with two numbers, "
                          f"for example {name}=0:1") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise OptionError("params", f" '{spec}': the range must be finite")
    if lo >= hi:
        raise OptionError("params", f" '{spec}': the lower bound must be below the upper bound")
    return ParamSpec(name, lo, hi, spec)


def infer_range(base: str, values) -> tuple[float, float, str]:
    """(lo, hi, reason) for a parameter without a given range."""
    vals = [float(v) for v in values]
    if base in ("vec3", "vec4") and all(0.0 <= v <= 1.0 for v in vals):
        return 0.0, 1.0, "a colour"
    if all(v >= 0.0 for v in vals) and max(vals) > 0.0:
        return 0.0, 2.0 * max(vals), "twice the value"
    return min(vals) - 1.0, max(vals) + 1.0, "the value +- 1"


PROBE_SIZE = (32, 32)
_INWARD = (0.05, 0.1, 0.25, 0.5, 1.0)  # fractions of the way from an end to the initial value


def _renders_finite(shader, vec) -> bool:
    import numpy as np
    return bool(np.isfinite(shader.render(PROBE_SIZE, vec, backend="numpy")).all())


def _finite_ends(shader, base, p, lo: float, hi: float, why: str) -> tuple[float, float, str]:
    """An inferred range moved inwards where the shader, with every
    component of ``p`` at an end (the others at their initial values),
    renders a NaN or infinite pixel (numpy, ``PROBE_SIZE``): each such end
    is moved towards the initial value until it renders finite."""
    off = shader.layout.offsets[p.name]

    def finite_at(value):
        vec = base.copy()
        vec[off:off + p.size] = value
        return _renders_finite(shader, vec)

    bounds, moved = [lo, hi], []
    for k, towards in ((0, min(p.init)), (1, max(p.init))):
        end = bounds[k]
        if finite_at(end):
            continue
        for f in _INWARD:
            candidate = end + (towards - end) * f
            if candidate != end and finite_at(candidate):
                bounds[k] = candidate
                break
        moved.append(f"{p.name} = {glsl_float(end)} does not render finite values")
    if bounds[0] >= bounds[1]:
        return lo, hi, why
    return bounds[0], bounds[1], why + "".join(f"; {m}" for m in moved)


@dataclass
class _Define:
    name: str
    line: int
    start: int       # offset of the directive's first character ('#' or indentation)
    end: int         # offset of the end of the directive (before a // comment)
    function_like: bool
    body: str


_DEFINE_LINE = re.compile(r"^(?P<indent>[ \t]*)#[ \t]*define[ \t]+(?P<name>[A-Za-z_]\w*)(?P<paren>\()?"
                          r"(?P<rest>.*)$", re.M)


def _defines(text: str) -> list[_Define]:
    out = []
    lines = SourceText(text)
    for m in _DEFINE_LINE.finditer(text):
        rest = m.group("rest")
        body = rest
        cut = body.find("//")
        end = m.end()
        if cut >= 0:
            body = body[:cut]
            end = m.start("rest") + cut
        while end > m.start() and text[end - 1] in " \t":
            end -= 1
        out.append(_Define(m.group("name"), lines.line_of(m.start()), m.start("indent") + len(m.group("indent")),
                           end, bool(m.group("paren")), body.strip()))
    return out


def _read(path) -> str:
    file = Path(path)
    if not file.exists():
        raise FileError(str(path), "no such file")
    if file.is_dir():
        raise FileError(str(path), "is a directory, not a shader file")
    try:
        data = file.read_bytes()
    except OSError as e:
        raise FileError(str(path), f"cannot read the file: {e.strerror or e}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise FileError(str(path), f"not valid UTF-8 (byte 0x{data[e.start]:02x} on line {line})") from None


def import_glsl(path, params, out_path=None) -> ImportResult:
    """Turn the constants named in ``params`` (``NAME`` or ``NAME=LO:HI``
    strings, or ``ParamSpec``) of the Shadertoy shader at ``path`` into
    parameters; write the ``.adsl`` text to ``out_path`` (when given) and
    return it with the notes on inferred ranges."""
    from adelta.api import Shader
    from adelta.parser import ast as A, parse_file
    from adelta.parser.preprocess import normalize_newlines

    path = str(path)
    specs = [s if isinstance(s, ParamSpec) else parse_param_spec(s) for s in params]
    seen = set()
    for s in specs:
        if s.name in seen:
            raise OptionError("params", f": {s.name} is given twice")
        seen.add(s.name)
    if out_path is not None:
        from adelta.io.atomic import check_output_path
        check_output_path(out_path, [path])

    unit = parse_file(path)                   # file checks and syntax errors
    text = normalize_newlines(_read(path))
    source = SourceFile(path, text)
    Shader.from_source(text, path)            # every error of the shader, located in the input
    lines = SourceText(text)

    globals_ = {}
    for d in unit.decls:
        if isinstance(d, A.VarDecl):
            for dec in d.declarators:
                globals_[dec.name] = (d, dec)
    functions = {d.name: d for d in unit.decls if isinstance(d, A.FunctionDef)}
    structs = {d.name for d in unit.decls if isinstance(d, A.StructDecl)}
    existing = {d.name: d for d in unit.decls if isinstance(d, A.ParamDecl)}
    func_ranges = [lines.span(d.span) for d in functions.values() if d.body is not None]
    defines: dict[str, _Define] = {}
    for df in _defines(text):
        if not any(s <= df.start < e for s, e in func_ranges):
            defines[df.name] = df  # the last top-level definition wins
        else:
            defines.setdefault(df.name, df)

    def at(line, col=1):
        return Span(source, line, col, line, col)

    edits: list[tuple[int, int, str]] = []  # filled in by `plan`
    var_specs: dict[int, list] = {}        # id(VarDecl) -> [(declarator, spec)]
    for s in specs:
        name = s.name
        if name in existing:
            raise AdeltaError(f"'{name}' is already a parameter", existing[name].span)
        if name in globals_:
            d, dec = globals_[name]
            if not d.const:
                raise AdeltaError(f"'{name}' is a global variable, not a constant: only `const` globals "
                                  f"and `#define NAME <number>` can become parameters", dec.span)
            tname = d.type.name
            if tname not in ("float", "vec2", "vec3", "vec4"):
                hint = " (parameters are floats: write it as a float constant if it is a real value)" \
                    if tname in ("int", "uint", "ivec2", "ivec3", "ivec4") else ""
                raise AdeltaError(f"'{name}' has type {tname}; parameters must be float, vec2, vec3, "
                                  f"vec4 or arrays of these{hint}", d.type.span)
            if dec.init is None:
                raise AdeltaError(f"constant '{name}' has no initial value", dec.span)
            var_specs.setdefault(id(d), [d, []])[1].append((dec, s))
            continue
        if name in defines:
            df = defines[name]
            where = at(df.line, 1)
            if df.function_like:
                raise AdeltaError(f"'{name}' is a function-like macro, not a constant", where)
            if any(s_ <= df.start < e_ for s_, e_ in func_ranges):
                raise AdeltaError(f"'#define {name}' is inside a function; only a top-level #define "
                                  f"can become a parameter", where)
            m = _DEFINE_NUMBER.match(df.body)
            if not m:
                if _INT.match(df.body.strip("() \t")):
                    raise AdeltaError(f"'{name}' is an integer #define ({df.body}); parameters are "
                                      f"floats (write it as a float, e.g. {df.body.strip('() ')}.0, if it "
                                      f"is a real value)", where)
                raise AdeltaError(f"'#define {name}' does not expand to a number ({df.body or 'empty'}); "
                                  f"only `#define NAME <number>` can become a parameter", where)
            for other in re.finditer(r"^[ \t]*#[ \t]*(?!define\b)(\w+)(.*)$", text, re.M):
                if re.search(rf"\b{re.escape(name)}\b", other.group(2)):
                    raise AdeltaError(f"'{name}' is used in a preprocessor directive (#{other.group(1)}); "
                                      f"a parameter cannot be", at(lines.line_of(other.start())))
            num = m.group("num").replace(" ", "").replace("\t", "")
            if _INT.match(num):
                raise AdeltaError(f"'{name}' is an integer #define ({num}); parameters are floats "
                                  f"(write it as {num}.0 if it is a real value)", where)
            edits.append((df.start, df.end, f"param float {name} = {num}\x00{name}\x00;"))
            continue
        if name in functions:
            raise AdeltaError(f"'{name}' is a function, not a constant", functions[name].span)
        if name in structs:
            raise AdeltaError(f"'{name}' is a struct, not a constant")
        candidates = [n for n, (d, _) in globals_.items() if d.const] + \
            [n for n, df in defines.items() if not df.function_like]
        close = difflib.get_close_matches(name, candidates, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        listing = ", ".join(candidates[:12]) or "none"
        raise AdeltaError(f"no global const or #define named '{name}' in {path}{hint}; "
                          f"constants: {listing}")

    for d, chosen in var_specs.values():
        ds, de = lines.span(d.span)
        decl = text[ds:de]
        if len(d.declarators) == 1:
            dec, s = chosen[0]
            m = re.match(r"const\b", decl)
            if not m:
                raise AdeltaError(f"cannot rewrite the declaration of '{dec.name}'", d.span)
            _, ie = lines.span(dec.init.span)
            edits.append((ds, ds + 5, "param"))
            edits.append((ie, ie, f"\x00{dec.name}\x00"))
        else:
            names = {dec.name: s for dec, s in chosen}
            indent = re.match(r"[ \t]*", text[text.rfind("\n", 0, ds) + 1:]).group()
            type_text = text[slice(*lines.span(d.type.span))]
            parts = []
            for dec in d.declarators:
                dtext = text[slice(*lines.span(dec.span))]
                if dec.name in names:
                    parts.append(f"param {type_text} {dtext}\x00{dec.name}\x00;")
                else:
                    parts.append(f"const {type_text} {dtext};")
            edits.append((ds, de, ("\n" + indent).join(parts)))

    def render(ranges: dict[str, tuple[float, float] | None]) -> str:
        joined = lines.splice(edits)

        def fill(m):
            r = ranges.get(m.group(1))
            return "" if r is None else f" in [{glsl_float(r[0])}, {glsl_float(r[1])}]"
        return re.sub(r"\x00(\w+)\x00", fill, joined)

    out_name = str(out_path) if out_path is not None else path
    given = {s.name: (s.lo, s.hi) for s in specs if s.lo is not None}
    notes = []
    ranges: dict[str, tuple[float, float] | None] = dict(given)
    missing = [s.name for s in specs if s.lo is None]
    if missing:
        first = Shader.from_source(render({}), out_name)  # initial values of the new params
        base = first.layout.init_vector()
        probe = _renders_finite(first, base)
        for name in missing:
            p = first.layout.by_name[name]
            lo, hi, why = infer_range(p.base, p.init)
            if probe:  # an end where the shader is not finite would stop every fit that reaches it
                lo, hi, why = _finite_ends(first, base, p, lo, hi, why)
            ranges[name] = (lo, hi)
            notes.append(f"{path}: note: parameter '{name}' gets the inferred range "
                         f"[{glsl_float(lo)}, {glsl_float(hi)}] ({why}); choose another with "
                         f"--param {name}=LO:HI")
    result = render(ranges)
    Shader.from_source(result, out_name)  # the result must compile
    if out_path is not None:
        from adelta.io.atomic import atomic_write_text
        atomic_write_text(out_path, result)
    return ImportResult(result, [s.name for s in specs], notes)
