"""Shadertoy GLSL export: the user's own source with the parameters filled in.

``export_glsl(shader, vec)`` is source to source.  It starts from the text of
the ``.adsl`` file and applies a few edits at AST spans, so that functions,
names, control flow, layout, ``#define`` s and comments come out as the user
wrote them:

- ``param TYPE NAME = INIT [in [LO, HI]];`` becomes ``const TYPE NAME =
  VALUE;``.  Where the initial value is a constructor of number literals
  (``vec2(0.5, 0.5)``, ``float[3](...)``, nested), each literal is replaced
  in place, so comments and line breaks inside it survive; a literal whose
  value did not change keeps its spelling.  Numbers are written repr-exact
  with a decimal point or exponent (``0.21``, ``1.0``, ``1.0e-06``).
  With ``uniforms=True`` the declaration becomes ``uniform TYPE NAME;`` and
  the values go into the header comment, with how to set them.
- The annotations ``@prunable``/``@prunable(label)``/``@animate`` are removed;
  a ``@prunable`` statement whose label is in ``pruned`` is removed (in a
  non-block position it becomes ``{}``), and a ``const`` parameter that the
  pruned program no longer reads (its ``PARAM`` leaves are gone from the IR
  after dead-code elimination) and that no remaining code names is dropped.
- The output is strict GLSL ES 3.00 (what Shadertoy compiles): every
  implicit int-to-float conversion adelta accepted (``elaborated.conversions``)
  is written out: an int literal ``2`` becomes ``2.0``, another expression
  ``e`` becomes ``float(e)`` / ``vec3(e)``.  A converted node that comes from
  a macro expansion (its span is the macro's use) is handled at the macro:
  an object-like macro whose body is an int literal and all of whose uses
  are converted gets a float body (``#define TWO 2`` -> ``#define TWO
  2.0``); a use that is the whole expansion is wrapped (``float(SQ(1))``);
  an int literal inside a function-like macro's body is rewritten there.
- Animation hooks (the paper's ``Animate()``): for each ``@animate``
  declaration ``@animate vec2 c = center, d = ...;`` an empty function
  ``void animate_c_LINE(inout vec2 c, inout vec2 d) { ... }`` is written
  before the function that contains it (above that function's leading
  comment) and called on the line after the declaration, so a user animates
  the value by editing only the hook's body (``iTime``, ``iResolution``,
  ``iMouse`` and the file's constants are visible there).  A ``const``
  animated declaration loses its ``const``.
- A header comment ``// Exported by adelta from FILE`` lists the parameter
  values and ends at the first blank line; a header left by an earlier
  export at the top of the source is replaced, so export -> import ->
  export is a fixed point.  A ``#version`` line is removed (Shadertoy adds
  its own).

``build_export`` returns the text together with a line map (output line ->
.adsl line) that ``adelta.runtime.gl`` uses to point GL compiler errors back
at the user's file.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from adelta.diagnostics import AdeltaError, SourceFile, Span
from adelta.ir.ops import Op
from adelta.parser import ast as A
from adelta.parser.preprocess import IDENT, NEWLINE, normalize_newlines, tokenize
from adelta.sema.types import ArrayType, ScalarType, Type
from adelta.source import SourceText, format_value, glsl_float, int_text_value
from adelta.translate.values import value_edits

__all__ = ["export_glsl", "build_export", "GlslExport", "HEADER_MARK", "strip_header"]

HEADER_MARK = "// Exported by adelta from "


# ------------------------------------------------------------------ literals

def _int_as_float(node: A.IntLit) -> str:
    return f"{int(node.value)}.0"


# ------------------------------------------------------------------ edits

@dataclass
class _Edit:
    start: int
    end: int
    text: str
    order: int = 0      # among insertions at one offset: lower first
    anchor: int | None = None  # .adsl line that inserted lines map to
    kill: bool = False  # a deletion: edits inside it are dropped


# ------------------------------------------------------------------ macros

_DEFINE = re.compile(r"^[ \t]*#[ \t]*define[ \t]+([A-Za-z_]\w*)(\()?", re.M)
_INT_TOKEN = re.compile(r"(?<![\w.])(0[xX][0-9a-fA-F]+|\d+)[uU]?(?![\w.])")
_VERSION = re.compile(r"^[ \t]*#[ \t]*version\b.*$", re.M)


@dataclass
class _Macro:
    name: str
    function_like: bool
    body_start: int
    body_end: int


def _macros(text: str) -> dict[str, _Macro]:
    out = {}
    for m in _DEFINE.finditer(text):
        name = m.group(1)
        start = m.end()
        if m.group(2):  # skip the parameter list
            close = text.find(")", start)
            start = close + 1 if close >= 0 else start
        end = text.find("\n", start)
        end = len(text) if end < 0 else end
        body = text[start:end]
        cut = body.find("//")
        if cut >= 0:
            end = start + cut
        out[name] = _Macro(name, bool(m.group(2)), start, end)
    return out


def _macro_uses(source: SourceFile, name: str, tx: SourceText) -> list[int]:
    """Offsets of the uses of macro ``name`` outside directive lines."""
    uses = []
    at_line_start = True
    in_directive = False
    prev = None
    for tok in tokenize(source):
        if tok.kind == NEWLINE:
            at_line_start, in_directive, prev = True, False, None
            continue
        if at_line_start:
            in_directive = tok.kind != IDENT and tok.text == "#"
            at_line_start = False
        is_definition = prev is not None and prev.text in ("define", "undef")
        prev = tok
        if tok.kind == IDENT and tok.text == name:
            if is_definition:
                continue
            if in_directive:
                uses.append(-1)  # used by another directive or macro: keep as is
            else:
                uses.append(tx.off(tok.span.line, tok.span.col))
    return uses


# ------------------------------------------------------------------ the export

@dataclass
class GlslExport:
    text: str
    line_map: list[int | None]          # output line (0-based index) -> .adsl line or None
    source: SourceFile
    dropped_params: list[str] = field(default_factory=list)
    hooks: list[str] = field(default_factory=list)
    uniforms: bool = False
    param_values: dict[str, tuple] = field(default_factory=dict)

    def source_line(self, out_line: int) -> int | None:
        """The .adsl line of a 1-based output line, or None."""
        if 1 <= out_line <= len(self.line_map):
            return self.line_map[out_line - 1]
        return None


def strip_header(text: str) -> str:
    """``text`` without a leading adelta export header (up to the first blank line)."""
    if not text.startswith(HEADER_MARK):
        return text
    m = re.search(r"\n[ \t]*\n", text)
    return text[m.end():] if m else ""


_RAYMARCH_GLSL = """// Sphere tracing of {sdf}() written out by adelta (its raymarch() primitive):
// converged when {sdf} < 0.0004 t; otherwise the closest approach.
vec3 {name}_normal(vec3 p) {{
    const float h = 1.0e-4;
    return vec3({sdf}(p + vec3(h, 0.0, 0.0)) - {sdf}(p - vec3(h, 0.0, 0.0)),
                {sdf}(p + vec3(0.0, h, 0.0)) - {sdf}(p - vec3(0.0, h, 0.0)),
                {sdf}(p + vec3(0.0, 0.0, h)) - {sdf}(p - vec3(0.0, 0.0, h))) / (2.0 * h);
}}

RaymarchHit {name}(vec3 ro, vec3 rd, float far) {{
    float t = 0.0, tClose = 0.0, dClose = 10.0;
    bool hit = false;
    for (int i = 0; i < {n}; i++) {{
        if (!(t < far)) break;
        float d = {sdf}(ro + t * rd);
        if (d < dClose) {{ dClose = d; tClose = t; }}
        if (d < 0.0004 * t) {{ hit = true; break; }}
        t += d;
    }}
    float T = hit ? t : tClose;
    vec3 g = {name}_normal(ro + T * rd);
    float den = dot(g, rd);
    if (hit && abs(den) > 1.0e-6) T -= {sdf}(ro + T * rd) / den;
    vec3 pos = ro + T * rd;
    vec3 n = {name}_normal(pos + 1.0e-3 * T * rd);  // a hair inside the surface, as adelta
    float len = length(n);
    return RaymarchHit(hit, T, pos, len > 1.0e-30 ? n / len : n);
}}

"""


def export_glsl(shader, vec=None, uniforms: bool = False, pruned=()) -> str:
    """Shadertoy GLSL for ``shader`` with parameter values ``vec`` (a flat
    vector, a dict, or None for the initial values); see the module doc."""
    return build_export(shader, vec, uniforms=uniforms, pruned=pruned).text


def _annotation_label(a: A.Annotation, stmt_span: Span) -> str:
    if not a.args:
        return f"line {stmt_span.line}"
    arg = a.args[0]
    if isinstance(getattr(arg, "value", None), str):
        return arg.value
    if isinstance(arg, A.Name):
        return arg.id
    if isinstance(arg, (A.IntLit, A.FloatLit)):
        return arg.text or str(arg.value)
    return ""


class _Exporter:
    def __init__(self, shader, vec, uniforms, pruned):
        self.shader = shader
        raw = shader.source.text
        if raw.startswith("\ufeff"):
            raw = raw[1:]
        self.tx = SourceText(normalize_newlines(raw))
        self.source = SourceFile(shader.source.path, self.tx.text)
        self.vec = np.asarray(shader.values(vec), dtype=np.float64)
        if not np.all(np.isfinite(self.vec)):
            bad = [n for n, v in zip(shader.layout.component_names, self.vec) if not math.isfinite(v)]
            raise AdeltaError(f"parameter value of {', '.join(bad[:4])} is not finite; cannot export it")
        self.uniforms = uniforms
        self.pruned = frozenset(pruned)
        self.edits: list[_Edit] = []
        self.macros = _macros(self.tx.text)
        self.parents: dict[int, A.Node] = {}
        self.hooks: list[str] = []

    # -------------------------------------------------------------- helpers

    def add(self, start, end, text, order=0, anchor=None, kill=False):
        self.edits.append(_Edit(start, end, text, order, anchor, kill))

    def src(self, sp: Span) -> str:
        s, e = self.tx.span(sp)
        return self.tx.text[s:e]

    # -------------------------------------------------------------- driver

    def run(self) -> GlslExport:
        shader = self.shader
        known = [label for label, _ in shader.prunable]
        unknown = sorted(self.pruned - set(known))
        if unknown:
            raise AdeltaError(f"unknown @prunable label{'s' if len(unknown) > 1 else ''} "
                              f"{', '.join(repr(u) for u in unknown)} (labels: "
                              f"{', '.join(repr(k) for k in known) or 'none'})")
        if self.pruned:
            from adelta.sema.lower import elaborate
            elab = elaborate(shader.unit, self.pruned)
        else:
            elab = shader._elab
        self.elab = elab
        used = {ins.attr for ins in elab.program.instrs if ins.op is Op.PARAM}

        text = self.tx.text
        if text.startswith(HEADER_MARK):  # an earlier export's header
            m = re.search(r"\n[ \t]*\n", text)
            self.add(0, m.end() if m else len(text), "", kill=True)
        for m in _VERSION.finditer(text):
            s, e = self.tx.whole_lines(m.start(), m.end())
            self.add(s, e, "", kill=True)

        # Walk the statements: parents, annotations, pruning, names in kept code.
        self.names: set[str] = set()
        self.killed_nodes: set[int] = set()
        self.all_nodes: list[A.Node] = []
        for d in shader.unit.decls:
            self.walk(d, None, None, killed=False)

        # Parameters.
        self.dropped: list[str] = []
        param_decls = {d.name: d for d in shader.unit.decls if isinstance(d, A.ParamDecl)}
        self.param_ranges = []
        for p in shader.params:
            d = param_decls.get(p.name)
            if d is None:
                continue
            off = shader.layout.offsets[p.name]
            vals = tuple(self.vec[off:off + p.size])
            s, e = self.tx.span(d.span)
            self.param_ranges.append((s, e))
            in_ir = any(off + j in used for j in range(p.size))
            if not in_ir and p.name not in self.names:
                ws, we = self.tx.whole_lines(s, e)
                self.add(ws, we, "", kill=True)
                self.dropped.append(p.name)
                continue
            if self.uniforms:
                arr = f"[{p.array_len}]" if p.array_len is not None else ""
                self.add(s, e, f"uniform {p.base} {p.name}{arr};", anchor=d.span.line)
            else:
                self.param_const(d, p, vals, s, e)

        self.raymarch_calls()

        # Strictness: the implicit int -> float conversions.
        for node, t in elab.conversions.values():
            if id(node) in self.killed_nodes:
                continue
            s, e = self.tx.span(node.span)
            if any(ps <= s and e <= pe for ps, pe in self.param_ranges):
                continue  # parameter initial values are rewritten anyway
            self.convert(node, t, s, e)
        self.finish_macro_rewrites()

        body, line_map = self.apply()
        header = self.header()
        out = header + body
        if not out.endswith("\n"):
            out += "\n"
        full_map = [None] * header.count("\n") + line_map
        values = {p.name: tuple(self.vec[shader.layout.offsets[p.name]:
                                         shader.layout.offsets[p.name] + p.size]) for p in shader.params}
        return GlslExport(out, full_map, self.source, self.dropped, self.hooks, self.uniforms, values)

    # -------------------------------------------------------------- AST walk

    def walk(self, node, parent, func, killed):
        self.all_nodes.append(node)
        if parent is not None:
            self.parents[id(node)] = parent
        if killed:
            self.killed_nodes.add(id(node))
        if isinstance(node, A.FunctionDef):
            func = node
        if isinstance(node, A.ParamDecl):
            for a in node.annotations:  # annotations on a param: remove them
                s, _ = self.tx.span(a.span)
                ps, _ = self.tx.span(node.type.span)
                kw = self.tx.text.rfind("param", s, ps)
                self.add(s, kw if kw > s else ps, "")
            return  # parameter references are not collected from their own init
        if isinstance(node, A.Name) and not killed:
            self.names.add(node.id)
        if isinstance(node, A.Annotated):
            killed = self.annotated(node, parent, func, killed)
        for child in node.children():
            self.walk(child, node, func, killed)

    def annotated(self, node: A.Annotated, parent, func, killed) -> bool:
        s, e = self.tx.span(node.span)
        stmt_s, stmt_e = self.tx.span(node.stmt.span)
        labels = [_annotation_label(a, node.span) for a in node.annotations if a.name == "prunable"]
        guards = self.iteration_guards(node)
        if not killed and any(label in self.pruned for label in labels):
            if isinstance(parent, A.Block):
                ws, we = self.tx.whole_lines(s, e)
                self.add(ws, we, "", kill=True)
            else:
                self.add(s, e, "{}", kill=True)
            return True
        if killed:
            return True
        # strip the annotations (whole lines when they stand alone)
        a0, _ = self.tx.span(node.annotations[0].span)
        ls = self.tx.line_start(a0)
        if guards:
            self.add(a0, stmt_s, guards)
        elif self.tx.text[ls:a0].strip() == "" and "\n" in self.tx.text[a0:stmt_s]:
            self.add(ls, self.tx.line_start(stmt_s), "")
        else:
            self.add(a0, stmt_s, "")
        if any(a.name == "animate" for a in node.annotations) and isinstance(node.stmt, A.VarDecl) \
                and isinstance(parent, A.Block) and func is not None:
            self.hook(node.stmt, func, stmt_s, stmt_e)
        return False

    def iteration_guards(self, node: A.Annotated) -> str:
        """For ``@prunable(i)`` with pruned iterations ``i=3``, ``i=7``: the
        guard ``if (i != 3 && i != 7) `` that replaces the annotation."""
        conds = []
        for a in node.annotations:
            if a.name != "prunable" or len(a.args) != 1 or not isinstance(a.args[0], A.Name):
                continue
            name = a.args[0].id
            values = sorted(int(label.split("=", 1)[1]) for label in self.pruned
                            if label.startswith(name + "=") and label.split("=", 1)[1].lstrip("-").isdigit())
            conds.extend(f"{name} != {v}" for v in values)
        return f"if ({' && '.join(conds)}) " if conds else ""

    def raymarch_calls(self):
        """``raymarch(sdf, ro, rd, N[, far])`` becomes a call of a generated
        sphere-tracing function ``raymarch_<sdf>_<N>(ro, rd, far)`` (an
        ordinary loop, the same convergence test as adelta's), defined above
        the first function that marches; normals by central differences."""
        user_functions = {d.name for d in self.shader.unit.decls if isinstance(d, A.FunctionDef)}
        if "raymarch" in user_functions:
            return
        calls = []
        funcs = {}
        for d in self.shader.unit.decls:
            if not isinstance(d, A.FunctionDef) or d.body is None:
                continue
            for node in A.walk(d):
                if isinstance(node, A.Call) and node.callee.name == "raymarch" \
                        and not node.callee.is_array and len(node.args) in (4, 5) \
                        and id(node) not in self.killed_nodes:
                    calls.append(node)
                    funcs.setdefault(id(d), d)
        if not calls:
            return
        generated = {}
        for call in calls:
            sdf = call.args[0].id if isinstance(call.args[0], A.Name) else "sdf"
            n_text = self.src(call.args[3].span).strip()
            try:
                n = int(n_text, 0)
            except ValueError:
                n = int(self.elab_const_iterations(call))
            name = f"raymarch_{sdf}_{n}"
            generated.setdefault(name, (sdf, n))
            cs, ce = self.tx.span(call.span)
            ro_s, _ = self.tx.span(call.args[1].span)
            _, rd_e = self.tx.span(call.args[2].span)
            self.add(cs, ro_s, f"{name}(")
            if len(call.args) == 5:
                far_s, _ = self.tx.span(call.args[4].span)
                self.add(rd_e, far_s, ", ")
            else:
                self.add(rd_e, ce, ", 1.0e4)")
        first = min(funcs.values(), key=lambda d: d.span.line)
        at = self.tx.line_start(self.tx.span(first.span)[0])
        parts = []
        defines_struct = any(isinstance(d, A.StructDecl) and d.name == "RaymarchHit"
                             for d in self.shader.unit.decls)
        if not defines_struct:
            parts.append("struct RaymarchHit { bool hit; float t; vec3 pos; vec3 normal; };\n\n")
        for name, (sdf, n) in generated.items():
            parts.append(_RAYMARCH_GLSL.format(name=name, sdf=sdf, n=n))
        self.add(at, at, "".join(parts), order=-2, anchor=first.span.line)

    def elab_const_iterations(self, call) -> int:
        raise AdeltaError("raymarch(): the iteration count must be an integer literal to be exported",
                          call.args[3].span)

    def hook(self, d: A.VarDecl, func: A.FunctionDef, s: int, e: int):
        text = self.tx.text
        line = d.span.line
        names = [dec.name for dec in d.declarators]
        hook_name = f"animate_{names[0]}_{line}"
        type_text = self.src(d.type.span)
        params = []
        for dec in d.declarators:
            dtext = self.src(dec.span)
            m = re.match(r"\s*\w+\s*(\[[^\]]*\])?", dtext)
            suffix = m.group(1) or "" if m else ""
            params.append(f"inout {type_text} {dec.name}{suffix}")
        if d.const:
            m = re.match(r"const\s+", text[s:e])
            if m:
                self.add(s, s + m.end(), "")
        # the hook, above the function and its leading comment
        fs, _ = self.tx.span(func.span)
        at = self.tx.line_start(fs)
        lines = text[:at].split("\n")[:-1]
        k = len(lines)
        in_block_comment = False
        while k > 0:
            stripped = lines[k - 1].strip()
            if in_block_comment:
                k -= 1
                if stripped.startswith("/*"):
                    in_block_comment = False
                continue
            if stripped.startswith("//"):
                k -= 1
            elif stripped.endswith("*/") and "/*" not in stripped:
                in_block_comment = True
                k -= 1
            elif stripped.startswith("/*") and stripped.endswith("*/"):
                k -= 1
            else:
                break
        at = sum(len(x) + 1 for x in lines[:k])
        what = ", ".join(f"`{n}`" for n in names)
        hook = (f"// Animation hook for {what} (line {line} of {self._file_name()}): edit the body to\n"
                f"// animate with iTime, e.g. {names[0]} += 0.1 * sin(iTime);\n"
                f"void {hook_name}({', '.join(params)}) {{\n"
                f"    /* edit to animate with iTime */\n"
                f"}}\n\n")
        self.add(at, at, hook, order=-1, anchor=None)
        indent = re.match(r"[ \t]*", text[self.tx.line_start(s):]).group()
        self.add(e, e, f"\n{indent}{hook_name}({', '.join(names)});", order=1, anchor=line)
        self.hooks.append(hook_name)

    def _file_name(self) -> str:
        import os
        return os.path.basename(self.source.path)

    # -------------------------------------------------------------- parameters

    def param_const(self, d: A.ParamDecl, p, vals, s, e):
        text = self.tx.text
        ts, _ = self.tx.span(d.type.span)
        kw = text.rfind("param", s, ts)
        if kw < 0:
            raise AdeltaError(f"cannot find the 'param' keyword of '{p.name}'", d.span)
        self.add(kw, kw + 5, "const", anchor=d.span.line)
        # drop precision qualifiers? they are valid on const too: keep them
        for es, ee, t in value_edits(self.tx, d.init, p.base, p.array_len, vals):
            self.add(es, ee, t)
        _, ie = self.tx.span(d.init.span)
        last = d.init_hi if d.init_hi is not None else d.hi  # `in [..]`, `init in [..]`: dropped
        if last is not None:
            _, he = self.tx.span(last.span)
            close = text.find("]", he, e)
            self.add(ie, close + 1 if close >= 0 else he, "")

    # -------------------------------------------------------------- conversions

    def is_macro_use(self, s: int, e: int) -> _Macro | None:
        m = re.match(r"[A-Za-z_]\w*", self.tx.text[s:e])
        if m and m.group() in self.macros:
            return self.macros[m.group()]
        return None

    def convert(self, node, t: Type, s: int, e: int):
        text = self.tx.text
        written = text[s:e]
        macro = self.is_macro_use(s, e)
        if isinstance(node, A.IntLit) and written == node.text and isinstance(t, ScalarType):
            self.add(s, e, _int_as_float(node))
            return
        if isinstance(node, A.Unary) and node.op in ("-", "+") and isinstance(node.operand, A.IntLit) \
                and isinstance(t, ScalarType) and self.src(node.operand.span) == node.operand.text:
            os_, oe = self.tx.span(node.operand.span)  # -2 -> -2.0
            self.add(os_, oe, _int_as_float(node.operand))
            return
        target = t.glsl()
        if macro is None or isinstance(t, ArrayType):
            self.wrap(s, e, target, node)
            return
        parent = self.parents.get(id(node))
        inner = parent is not None and parent.span == node.span
        if not inner:
            if (not macro.function_like and isinstance(node, A.IntLit) and isinstance(t, ScalarType)
                    and _INT_TOKEN.fullmatch(text[macro.body_start:macro.body_end].strip())):
                self.macro_candidates.setdefault(macro.name, []).append((s, e, node, target))
            else:
                self.wrap(s, e, target, node)
            return
        if isinstance(node, A.IntLit):
            self.macro_inner_ints.setdefault((s, e, node.text), []).append(node)
        # other inner nodes of a macro expansion: nothing we can do in place

    macro_candidates: dict
    macro_inner_ints: dict

    def wrap(self, s, e, target, node):
        self.add(s, s, f"{target}(", order=1)
        self.add(e, e, ")", order=-1)

    def finish_macro_rewrites(self):
        text = self.tx.text
        for name, uses in self.macro_candidates.items():
            m = self.macros[name]
            all_uses = _macro_uses(self.source, name, self.tx)
            converted = {s for s, _, _, _ in uses}
            if all_uses and all(u in converted for u in all_uses):
                body = text[m.body_start:m.body_end]
                tok = _INT_TOKEN.search(body)
                self.add(m.body_start + tok.start(), m.body_start + tok.end(),
                         f"{int_text_value(tok.group(1))}.0")
            else:
                for s, e, node, target in uses:
                    self.wrap(s, e, target, node)
        # Int literals inside a macro expansion: they come from the use's
        # arguments or from the macro's body.  All IntLit nodes of one use
        # with this spelling converted and the spelling only in the
        # arguments: rewrite it there; otherwise rewrite it in the body.
        same_use: dict[tuple, int] = {}
        for node in self.all_nodes:
            if isinstance(node, A.IntLit):
                key = (*self.tx.span(node.span), node.text)
                if key in self.macro_inner_ints:
                    same_use[key] = same_use.get(key, 0) + 1
        body_ints: dict[str, set[str]] = {}
        for (s, e, lit), nodes in self.macro_inner_ints.items():
            macro = self.is_macro_use(s, e)
            use = text[s:e]
            open_paren = use.find("(")
            in_args = [t for t in _INT_TOKEN.finditer(use, open_paren + 1, len(use) - 1)
                       if t.group() == lit] if macro.function_like and open_paren > 0 else []
            body = text[macro.body_start:macro.body_end]
            in_body = [t for t in _INT_TOKEN.finditer(body) if t.group() == lit]
            if in_args and not in_body and len(nodes) == same_use.get((s, e, lit), 0):
                for t in in_args:
                    self.add(s + t.start(), s + t.end(), f"{int_text_value(t.group(1))}.0")
            elif in_body:
                body_ints.setdefault(macro.name, set()).add(lit)
        for name, lits in body_ints.items():
            m = self.macros[name]
            body = text[m.body_start:m.body_end]
            for tok in _INT_TOKEN.finditer(body):
                if tok.group() in lits:
                    self.add(m.body_start + tok.start(), m.body_start + tok.end(),
                             f"{int_text_value(tok.group(1))}.0")

    # -------------------------------------------------------------- output

    def apply(self) -> tuple[str, list[int | None]]:
        kills = [ed for ed in self.edits if ed.kill]
        kills.sort(key=lambda ed: (ed.start, -ed.end))
        merged: list[_Edit] = []
        for k in kills:  # drop kills nested in others
            if merged and k.start >= merged[-1].start and k.end <= merged[-1].end:
                continue
            merged.append(k)
        rest = []
        for ed in self.edits:
            if ed.kill:
                continue
            boundary = ed.start == ed.end and any(ed.start in (k.start, k.end) for k in merged)
            if not boundary and any(k.start <= ed.start and ed.end <= k.end for k in merged):
                continue
            rest.append(ed)
        edits = merged + rest
        edits.sort(key=lambda ed: (ed.start, 0 if ed.start == ed.end else 1, ed.order))
        text = self.tx.text
        pieces: list[tuple[str, int | None, int | None]] = []  # (text, source offset or None, anchor)
        pos = 0
        for ed in edits:
            if ed.start < pos:
                continue  # overlapping edit: skip (never expected)
            if ed.start > pos:
                pieces.append((text[pos:ed.start], pos, None))
            if ed.text:
                anchor = ed.anchor if ed.anchor is not None else self.tx.line_of(ed.start)
                pieces.append((ed.text, None, anchor))
            pos = max(pos, ed.end)
        if pos < len(text):
            pieces.append((text[pos:], pos, None))
        out = []
        line_map: list[int | None] = []
        at_line_start = True
        for piece, src_off, anchor in pieces:
            for i, ch in enumerate(piece):
                if at_line_start:
                    line_map.append(self.tx.line_of(src_off + i) if src_off is not None else anchor)
                    at_line_start = False
                if ch == "\n":
                    at_line_start = True
            out.append(piece)
        body = "".join(out)
        return body, line_map

    def header(self) -> str:
        shader = self.shader
        lines = [f"{HEADER_MARK}{self.source.path}"]
        if self.uniforms:
            lines += [
                "// The parameters are `uniform`s. Shadertoy has no custom uniforms: use this form",
                "// in a host that sets them (three.js ShaderMaterial uniforms, glslViewer -u, or",
                "// OpenGL: glUniform1f / glUniform2f / glUniform3f / glUniform4f on",
                "// glGetUniformLocation(program, NAME); arrays: glUniform1fv / glUniform2fv ...",
                "// with the element count), or paste `const` values instead (adelta compile",
                "// --emit glsl without --uniforms). Values:",
            ]
        elif shader.params:
            lines.append("// Parameter values:")
        for p in shader.params:
            off = shader.layout.offsets[p.name]
            vals = self.vec[off:off + p.size]
            rng = f"   range [{glsl_float(p.lo)}, {glsl_float(p.hi)}]" if p.bounded else ""
            dropped = "  (unused, not declared)" if p.name in self.dropped else ""
            if p.array_len is None:
                lines.append(f"//   {p.base} {p.name} = {format_value(p.base, None, vals)};{rng}{dropped}")
            elif len(one_line := f"//   {p.base} {p.name}[{p.array_len}] = "
                                 f"{format_value(p.base, p.array_len, vals)};{rng}{dropped}") <= 100:
                lines.append(one_line)
            else:
                n = p.ncomp
                lines.append(f"//   {p.base} {p.name}[{p.array_len}] = {p.base}[{p.array_len}](")
                for i in range(p.array_len):
                    sep = "," if i < p.array_len - 1 else ""
                    lines.append(f"//       {format_value(p.base, None, vals[i * n:(i + 1) * n])}{sep}")
                lines.append(f"//   );{rng}{dropped}")
        if self.pruned:
            lines.append(f"// Pruned blocks: {', '.join(sorted(self.pruned))}")
        if self.hooks:
            lines.append(f"// Animation hooks: {', '.join(self.hooks)} (edit their bodies to animate)")
        return "\n".join(lines) + "\n\n"


def build_export(shader, vec=None, uniforms: bool = False, pruned=()) -> GlslExport:
    ex = _Exporter(shader, vec, uniforms, pruned)
    ex.macro_candidates = {}
    ex.macro_inner_ints = {}
    return ex.run()
