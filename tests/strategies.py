"""Hypothesis strategies for fuzzing adelta's front end and back ends.

Two families:

``programs()``
    Well-typed ``.adsl`` programs: random ``param`` declarations (float,
    vec2, vec3, with and without ranges), ``const`` globals, helper
    functions (with ``in`` and ``inout`` parameters), local variables,
    arithmetic on floats and vectors, built-in calls, comparisons and
    Boolean connectives, ternaries, ``if``/``else``, bounded ``for`` loops
    (int and float counters) with ``break``/``continue``, swizzles (read
    and write), ``fragCoord``/``iResolution`` uses.

    Every expression is generated together with an upper bound on the
    absolute value of each of its components, for any parameter value in
    the parameter's range and any pixel of an image of at most
    ``MAX_SIZE`` pixels a side.  Generation refuses (or wraps in
    ``clamp``) anything whose bound would pass ``MAX_BOUND``, so every
    value the program computes is finite in fp32 and fp64: there are no
    divisions by values that can be 0 (denominators are ``1.0 + x*x`` or
    ``abs(x) + c``), no logarithms, ``pow`` has a positive base and a
    bounded exponent, ``sqrt`` takes squares (or absolute values),
    ``smoothstep`` and ``clamp`` have constant, ordered edges, and
    ``atan(y, x)`` has one argument bounded away from 0 (``x`` negative
    when ``y`` is free, so that the branch cut is crossed).  Variables
    assigned inside loops keep their bound as an invariant (``x = x * 0.5 +
    e``, ``x = max(x, e)``, ``x = clamp(x + e, -B, B)``), so no loop can
    make them grow.

    The result is a ``GeneratedProgram``: the source text and its
    parameter list (name, type, range or None, initial value).

``corpus_mutations()``
    Hostile inputs made from the corpus files (``corpus/**/*.adsl``, the
    ray-marching folder included, and the plain Shadertoy ``.glsl``): one to three stacked mutations among deleting a
    token, swapping a type name, truncating at a random byte, inserting
    random bytes, duplicating a line and replacing an identifier.  Returns
    a ``Mutation`` (the corpus file's name, the mutated bytes, and what was
    done).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parent.parent
CORPUS_DIR = ROOT / "corpus"
CORPUS_FILES = sorted(list(CORPUS_DIR.rglob("*.adsl")) + list(CORPUS_DIR.rglob("*.glsl")))

MAX_SIZE = 8          # images rendered from generated programs are at most this many pixels a side
MAX_BOUND = 100.0     # no value of a generated program exceeds this in absolute value
UV_BOUND = float(MAX_SIZE)  # fragCoord / iResolution.y for any size up to MAX_SIZE
TYPES = ("float", "vec2", "vec3")
NCOMP = {"float": 1, "vec2": 2, "vec3": 3}
SWIZZLE_SETS = ("xyzw", "rgba", "stpq")


# ---------------------------------------------------------------- programs

@dataclass
class Var:
    name: str
    type: str
    bound: float
    writable: bool = True


@dataclass
class Func:
    name: str
    args: list[tuple[str, str, float]]  # (qualifier, type, bound the caller must respect)
    ret: str                             # 'void' for inout helpers
    bound: float                         # bound of the returned value (or of the inout result)


@dataclass
class GeneratedProgram:
    source: str
    params: list[dict] = field(default_factory=list)  # {"name", "type", "range", "init"}

    def __repr__(self):  # hypothesis prints this on failure: show the program
        return f"GeneratedProgram(<<<\n{self.source}>>>)"

    def components(self) -> list[str]:
        """Component names as ``Shader.grad`` takes them (``p0``, ``p1.y``)."""
        out = []
        for p in self.params:
            n = NCOMP[p["type"]]
            out.extend([p["name"]] if n == 1 else [f"{p['name']}.{'xyz'[i]}" for i in range(n)])
        return out


class _Scope:
    def __init__(self, parent=None):
        self.parent = parent
        self.vars: dict[str, Var] = {}

    def all(self) -> list[Var]:
        seen = dict(self.parent.all_dict()) if self.parent else {}
        seen.update(self.vars)
        return list(seen.values())

    def all_dict(self) -> dict[str, Var]:
        d = dict(self.parent.all_dict()) if self.parent else {}
        d.update(self.vars)
        return d

    def lookup(self, name: str) -> Var | None:
        return self.all_dict().get(name)


def _lit(x: float) -> str:
    """A float literal in one of GLSL's spellings."""
    s = f"{x:.6f}".rstrip("0")
    if s.endswith("."):
        s += "0"
    if s in ("-0.0", "0.0") and x == 0:
        return "0.0"
    return s


class _Gen:
    """Draws the pieces of one program; ``draw`` is hypothesis' draw."""

    def __init__(self, draw):
        self.draw = draw
        self.counter = 0
        self.funcs: list[Func] = []
        self.loop_depth = 0
        self.in_main = False
        self.in_loop_vars: set[str] = set()   # declared outside the innermost loop being generated

    # -------- helpers
    def fresh(self, prefix: str) -> str:
        self.counter += 1
        return f"{prefix}{self.counter}"

    def choice(self, items):
        return self.draw(st.sampled_from(list(items)))

    def flip(self, p_true_in_16: int = 8) -> bool:
        return self.draw(st.integers(0, 15)) < p_true_in_16

    def const(self, lo=-2.0, hi=2.0) -> float:
        q = self.draw(st.integers(int(lo * 8), int(hi * 8)))
        return q / 8.0

    # -------- expressions: each returns (text, bound)
    def leaf(self, t: str, scope: _Scope) -> tuple[str, float]:
        options = ["lit", "ctor"]
        same = [v for v in scope.all() if v.type == t]
        wider = [v for v in scope.all() if NCOMP[v.type] >= 2]
        if same:
            options += ["var"] * 4
        if wider:
            options += ["swz"] * 2
        params = [v for v in scope.all() if v.name.startswith("p") and v.name[1:].isdigit()]
        if params:
            options += ["param"] * 3
        if self.in_main:
            options += ["coord"]
        kind = self.choice(options)
        if kind == "param":
            v = self.choice(params)
            if v.type == t:
                return v.name, v.bound
            if NCOMP[v.type] == 1:
                return (v.name, v.bound) if t == "float" else (f"{t}({v.name})", v.bound)
            letters = "xyz"[:NCOMP[v.type]]
            sw = "".join(self.draw(st.sampled_from(letters)) for _ in range(NCOMP[t]))
            return f"{v.name}.{sw}", v.bound
        if kind == "var":
            v = self.choice(sorted(same, key=lambda v: v.name))
            return v.name, v.bound
        if kind == "swz":
            v = self.choice(sorted(wider, key=lambda v: v.name))
            letters = self.choice(SWIZZLE_SETS)[:NCOMP[v.type]]
            n = NCOMP[t]
            sw = "".join(self.draw(st.sampled_from(letters)) for _ in range(n))
            return f"{v.name}.{sw}", v.bound
        if kind == "coord":
            return self.coord(t)
        if kind == "lit" or t == "float":
            c = self.const()
            if t == "float":
                return _lit(c), abs(c)
            return f"{t}({_lit(c)})", abs(c)
        # constructor from float expressions
        n = NCOMP[t]
        if n == 3 and self.flip():
            a, ba = self.expr("vec2", scope, 0)
            b, bb = self.expr("float", scope, 0)
            return (f"vec3({a}, {b})", max(ba, bb)) if self.flip() else (f"vec3({b}, {a})", max(ba, bb))
        parts = [self.expr("float", scope, 0) for _ in range(n)]
        return f"{t}({', '.join(p for p, _ in parts)})", max(b for _, b in parts)

    def coord(self, t: str) -> tuple[str, float]:
        if t == "float":
            return self.choice([("uv.x", UV_BOUND), ("uv.y", 1.0), ("fragCoord.x / iResolution.x", 1.0),
                                ("fragCoord.y / iResolution.y", 1.0),
                                ("iResolution.x / iResolution.y", UV_BOUND)])
        if t == "vec2":
            return self.choice([("uv", UV_BOUND), ("fragCoord / iResolution.xy", 1.0),
                                ("(fragCoord - 0.5 * iResolution.xy) / iResolution.y", UV_BOUND),
                                ("uv.yx", UV_BOUND)])
        return self.choice([("vec3(uv, 0.5)", UV_BOUND), ("iResolution / vec3(iResolution.y)", UV_BOUND),
                            ("vec3(fragCoord / iResolution.xy, 1.0)", 1.0)])

    def fit(self, text: str, bound: float, limit: float) -> tuple[str, float]:
        """``text`` as is when its bound is within ``limit``, else clamped."""
        if bound <= limit:
            return text, bound
        lim = _lit(limit)
        return f"clamp({text}, -{lim}, {lim})", limit

    def expr(self, t: str, scope: _Scope, depth: int) -> tuple[str, float]:
        if depth <= 0 or self.draw(st.integers(0, 9)) < 2:
            return self.leaf(t, scope)
        d = depth - 1
        kinds = ["add", "sub", "mul", "neg", "div", "call1", "call1", "call2", "mix", "smooth",
                 "clamp", "ternary", "minmax", "paren", "pow", "sqrt", "mod", "step", "exp"]
        if t == "float":
            kinds += ["length", "dot", "atan2", "atan2", "swz_expr"]
        if t != "float":
            kinds += ["scale", "scale"]
        if any(f.ret == t for f in self.funcs):
            kinds += ["fcall"] * 4
        kind = self.choice(kinds)
        g = self.expr
        if kind in ("add", "sub"):
            a, ba = g(t, scope, d)
            b, bb = g(t, scope, d)
            op = "+" if kind == "add" else "-"
            return self.fit(f"{a} {op} {b}", ba + bb, MAX_BOUND)
        if kind == "mul":
            a, ba = g(t, scope, d)
            b, bb = g(t, scope, d)
            a, ba = self.fit(a, ba, 10.0)
            b, bb = self.fit(b, bb, 10.0)
            return f"({a}) * ({b})", ba * bb
        if kind == "scale":
            a, ba = g(t, scope, d)
            s, bs = g("float", scope, d)
            a, ba = self.fit(a, ba, 10.0)
            s, bs = self.fit(s, bs, 10.0)
            return (f"({s}) * {a}" if self.flip() else f"({a}) * ({s})"), ba * bs
        if kind == "neg":
            a, ba = g(t, scope, d)
            return f"-({a})", ba
        if kind == "paren":
            a, ba = g(t, scope, d)
            return f"({a})", ba
        if kind == "div":
            a, ba = g(t, scope, d)
            b, bb = g("float" if self.flip() else t, scope, d)
            if self.flip():
                b, bb = self.fit(b, bb, 1000.0)
                return f"({a}) / (1.0 + ({b}) * ({b}))", ba
            c = self.choice([0.25, 0.5, 1.0])
            return f"({a}) / (abs({b}) + {_lit(c)})", ba / c
        if kind == "call1":
            fn = self.choice(["sin", "cos", "abs", "floor", "fract", "tanh"])
            a, ba = g(t, scope, d)
            if fn in ("sin", "cos", "tanh"):
                return f"{fn}({a})", 1.0
            if fn == "abs":
                return f"abs({a})", ba
            if fn == "floor":
                return f"floor({a})", ba + 1.0
            return f"fract({a})", 1.0
        if kind == "call2" or kind == "minmax":
            fn = self.choice(["min", "max"])
            a, ba = g(t, scope, d)
            if t != "float" and self.flip():
                b, bb = g("float", scope, d)
            else:
                b, bb = g(t, scope, d)
            return f"{fn}({a}, {b})", max(ba, bb)
        if kind == "mix":
            a, ba = g(t, scope, d)
            b, bb = g(t, scope, d)
            form = self.choice(["const", "clamped", "free"])
            if form == "const":
                w, bw = _lit(self.const(0.0, 1.0)), 1.0
            elif form == "clamped":
                w, _ = g("float", scope, d)
                w, bw = f"clamp({w}, 0.0, 1.0)", 1.0
            else:
                w, bw = g("float", scope, d)
                w, bw = self.fit(w, bw, 2.0)
            return f"mix({a}, {b}, {w})", ba + (ba + bb) * bw
        if kind == "smooth":
            e0 = self.const(-1.0, 1.0)
            e1 = e0 + self.choice([0.125, 0.25, 0.5, 1.0])
            x, _ = g(t, scope, d)
            return f"smoothstep({_lit(e0)}, {_lit(e1)}, {x})", 1.0
        if kind == "clamp":
            lo = self.const(-2.0, 1.0)
            hi = lo + self.choice([0.25, 0.5, 1.0, 2.0])
            x, bx = g(t, scope, d)
            return f"clamp({x}, {_lit(lo)}, {_lit(hi)})", min(bx, max(abs(lo), abs(hi)))
        if kind == "ternary":
            c = self.cond(scope, d)
            a, ba = g(t, scope, d)
            b, bb = g(t, scope, d)
            return f"({c} ? {a} : {b})", max(ba, bb)
        if kind == "pow":
            a, ba = g(t, scope, d)
            a, ba = self.fit(a, ba, 8.0)
            base = f"abs({a}) + 0.125"
            if self.flip():
                e = self.choice([0.5, 1.5, 2.0, 3.0])
                return f"pow({base}, {t + '(' + _lit(e) + ')' if t != 'float' else _lit(e)})", (ba + 0.125) ** e
            x, _ = g(t, scope, d)
            # base in [0.125, 8.125], exponent in [-2, 2]
            return f"pow({base}, clamp({x}, -2.0, 2.0))", max((ba + 0.125) ** 2, 64.0)
        if kind == "sqrt":
            a, ba = g(t, scope, d)
            a, ba = self.fit(a, ba, 1000.0)
            if self.flip():
                return f"sqrt(({a}) * ({a}))", ba
            return f"sqrt(abs({a}))", math.sqrt(ba)
        if kind == "mod":
            a, ba = g(t, scope, d)
            if self.flip():
                m = self.choice([0.25, 0.5, 1.0, 2.5])
                return f"mod({a}, {_lit(m)})", m
            b, bb = g("float", scope, d)
            b, bb = self.fit(b, bb, 10.0)
            return f"mod({a}, abs({b}) + 0.25)", bb + 0.25
        if kind == "step":
            e, _ = g(t if self.flip() else "float", scope, d)
            x, _ = g(t, scope, d)
            return f"step({e}, {x})", 1.0
        if kind == "exp":
            a, ba = g(t, scope, d)
            a, _ = self.fit(a, ba, 10.0)
            return f"exp(-({a}) * ({a}))", 1.0
        if kind == "length":
            vt = self.choice(["vec2", "vec3"])
            v, bv = g(vt, scope, d)
            if self.flip():
                w, bw = g(vt, scope, d)
                return f"distance({v}, {w})", (bv + bw) * math.sqrt(NCOMP[vt])
            return f"length({v})", bv * math.sqrt(NCOMP[vt])
        if kind == "dot":
            vt = self.choice(["vec2", "vec3"])
            v, bv = g(vt, scope, d)
            w, bw = g(vt, scope, d)
            v, bv = self.fit(v, bv, 5.0)
            w, bw = self.fit(w, bw, 5.0)
            return f"dot({v}, {w})", bv * bw * NCOMP[vt]
        if kind == "atan2":
            y, _ = g("float", scope, d)
            x, _ = g("float", scope, d)
            form = self.choice(["cut", "xpos", "ypos", "one"])
            if form == "cut":     # x < 0 always, y free: crosses the branch cut
                return f"atan({y}, -(abs({x}) + 0.25))", math.pi
            if form == "xpos":
                return f"atan({y}, abs({x}) + 0.25)", math.pi
            if form == "ypos":
                return f"atan(abs({y}) + 0.25, {x})", math.pi
            return f"atan({y})", math.pi / 2
        if kind == "swz_expr":
            vt = self.choice(["vec2", "vec3"])
            v, bv = g(vt, scope, d)
            return f"({v}).{self.choice('xy' if vt == 'vec2' else 'xyz')}", bv
        if kind == "fcall":
            f = self.choice([f for f in self.funcs if f.ret == t])
            return self.call(f, scope, d), f.bound
        raise AssertionError(kind)

    def call(self, f: Func, scope: _Scope, depth: int) -> str:
        args = []
        for _, at, ab in f.args:
            a, ba = self.expr(at, scope, depth)
            a, _ = self.fit(a, ba, ab)
            args.append(a)
        return f"{f.name}({', '.join(args)})"

    def cond(self, scope: _Scope, depth: int) -> str:
        kinds = ["cmp", "cmp", "cmp", "len", "and", "or", "not"]
        if self.in_main:
            kinds += ["shape", "shape", "half"]
        kind = self.choice(kinds)
        if kind == "shape":   # a disk around a (usually parameter-dependent) centre
            c, _ = self.expr("vec2", scope, depth)
            r, _ = self.expr("float", scope, depth)
            return f"(length(uv - {c}) < {r})"
        if kind == "half":    # a half plane
            a, _ = self.expr("vec2", scope, depth)
            n, _ = self.expr("vec2", scope, depth)
            return f"(dot(uv - {a}, {n}) > 0.0)"
        if kind == "cmp" or depth <= 0:
            a, _ = self.expr("float", scope, depth)
            b, _ = self.expr("float", scope, depth)
            op = self.choice(["<", ">", "<=", ">="])
            return f"({a} {op} {b})"
        if kind == "len":
            v, _ = self.expr("vec2", scope, depth)
            r, _ = self.expr("float", scope, depth)
            return f"(length({v}) < {r})"
        if kind == "not":
            return f"(!{self.cond(scope, depth - 1)})"
        op = "&&" if kind == "and" else "||"
        return f"({self.cond(scope, depth - 1)} {op} {self.cond(scope, depth - 1)})"

    # -------- statements: each returns a list of lines (without indentation)
    def assign_targets(self, scope: _Scope) -> list[Var]:
        return sorted([v for v in scope.all() if v.writable], key=lambda v: v.name)

    def statement(self, scope: _Scope, depth: int, budget: list[int]) -> list[str]:
        budget[0] -= 1
        kinds = ["decl", "decl", "assign", "assign"]
        if depth > 0 and budget[0] > 0:
            kinds += ["if", "for"]
        if self.loop_depth > 0:
            kinds += ["break"]
        if any(f.ret == "void" for f in self.funcs):
            kinds += ["inout", "inout"]
        kind = self.choice(kinds)
        edepth = self.draw(st.integers(1, 3))
        if kind == "decl":
            t = self.choice(TYPES)
            e, b = self.expr(t, scope, edepth)
            name = self.fresh("v")
            scope.vars[name] = Var(name, t, b)
            return [f"{t} {name} = {e};"]
        if kind == "assign":
            targets = self.assign_targets(scope)
            if not targets:
                return []
            v = self.choice(targets)
            return self.assign(v, scope, edepth)
        if kind == "inout":
            f = self.choice([f for f in self.funcs if f.ret == "void"])
            targets = [v for v in self.assign_targets(scope) if v.type == f.args[0][1]
                       and (v.bound >= f.bound or v.name not in self.in_loop_vars)
                       and v.bound <= f.args[0][2]]
            if not targets:
                return []
            v = self.choice(targets)
            rest = []
            for _, at, ab in f.args[1:]:
                a, ba = self.expr(at, scope, edepth)
                a, _ = self.fit(a, ba, ab)
                rest.append(a)
            v.bound = max(v.bound, f.bound)
            return [f"{f.name}({', '.join([v.name] + rest)});"]
        if kind == "break":
            c = self.cond(scope, 1)
            return [f"if {c} {self.choice(['break', 'continue'])};"]
        if kind == "if":
            c = self.cond(scope, 2)
            then = self.block(_Scope(scope), depth - 1, budget)
            lines = [f"if {c} {{"] + ["    " + l for l in then] + ["}"]
            if self.flip():
                other = self.block(_Scope(scope), depth - 1, budget)
                lines[-1] = "} else {"
                lines += ["    " + l for l in other] + ["}"]
            return lines
        # bounded for loop
        inner = _Scope(scope)
        saved = self.in_loop_vars
        self.in_loop_vars = saved | {v.name for v in scope.all()}
        self.loop_depth += 1
        try:
            if self.flip(10):
                n = self.draw(st.integers(1, 4))
                i = self.fresh("i")
                header = f"for (int {i} = 0; {i} < {n}; {i}++)"
                inner.vars["f" + i] = Var("f" + i, "float", float(n), writable=False)
                pre = [f"float f{i} = float({i});"]
            else:
                step = self.choice([0.25, 0.5])
                i = self.fresh("t")
                header = f"for (float {i} = 0.0; {i} < 1.0; {i} += {_lit(step)})"
                inner.vars[i] = Var(i, "float", 1.0, writable=False)
                pre = []
            body = pre + self.block(inner, depth - 1, budget)
        finally:
            self.loop_depth -= 1
            self.in_loop_vars = saved
        return [header + " {"] + ["    " + l for l in body] + ["}"]

    def assign(self, v: Var, scope: _Scope, edepth: int) -> list[str]:
        in_loop = v.name in self.in_loop_vars
        target = v.name
        t = v.type
        # occasionally write through a swizzle
        if t != "float" and self.flip(4):
            letters = "xyz"[:NCOMP[t]]
            k = self.draw(st.integers(1, min(2, NCOMP[t])))
            sw = "".join(self.draw(st.permutations(list(letters)))[:k])
            target = f"{v.name}.{sw}"
            t = "float" if k == 1 else f"vec{k}"
        e, b = self.expr(t, scope, edepth)
        if not in_loop:
            form = self.choice(["=", "+=", "*="])
            if form == "*=":
                e, b = self.fit(e, b, 2.0)
                nb = v.bound * b
            elif form == "+=":
                nb = v.bound + b
            else:
                nb = b if target == v.name else max(v.bound, b)
            if nb > MAX_BOUND:
                form = "="
                e, b = self.fit(e, b, max(v.bound, 1.0))
                nb = max(v.bound, b) if target != v.name else b
            v.bound = max(v.bound, nb)
            return [f"{target} {form} {e};"]
        # inside a loop: keep |v| <= v.bound as an invariant
        lim = max(v.bound, 0.125)
        v.bound = lim
        form = self.choice(["decay", "max", "clamp", "mix"])
        if form == "decay":
            e, _ = self.fit(e, b, lim * 0.5)
            return [f"{target} = {target} * 0.5 + {e};"]
        if form == "max":
            e, _ = self.fit(e, b, lim)
            return [f"{target} = {self.choice(['max', 'min'])}({target}, {e});"]
        if form == "mix":
            e, _ = self.fit(e, b, lim)
            return [f"{target} = mix({target}, {e}, 0.5);"]
        return [f"{target} = clamp({target} + {e}, -{_lit(lim)}, {_lit(lim)});"]

    def block(self, scope: _Scope, depth: int, budget: list[int]) -> list[str]:
        n = self.draw(st.integers(1, 3))
        lines: list[str] = []
        for _ in range(n):
            if budget[0] <= 0:
                break
            lines += self.statement(scope, depth, budget)
        return lines

    # -------- top level
    def function(self, globals_: _Scope) -> tuple[list[str], Func]:
        name = self.fresh("h")
        nargs = self.draw(st.integers(1, 3))
        scope = _Scope(globals_)
        args = []
        sig = []
        inout = self.flip(4)
        for k in range(nargs):
            t = self.choice(TYPES)
            b = self.choice([1.0, 2.0, 4.0])
            a = f"a{k}"
            qual = "inout" if inout and k == 0 else self.choice(["", "", "in"])
            scope.vars[a] = Var(a, t, b, writable=(qual == "inout"))
            args.append((qual, t, b))
            sig.append(f"{qual + ' ' if qual else ''}{t} {a}")
        budget = [3]
        body = self.block(scope, 1, budget)
        if inout:
            first = scope.vars["a0"]
            e, b = self.expr(first.type, scope, 2)
            e, b = self.fit(e, b, args[0][2])
            body.append(f"a0 = {e};")
            f = Func(name, args, "void", args[0][2])
            lines = [f"void {name}({', '.join(sig)}) {{"] + ["    " + l for l in body] + ["}"]
        else:
            ret = self.choice(TYPES)
            e, b = self.expr(ret, scope, 2)
            body.append(f"return {e};")
            f = Func(name, args, ret, b)
            lines = [f"{ret} {name}({', '.join(sig)}) {{"] + ["    " + l for l in body] + ["}"]
        return lines, f

    def program(self) -> GeneratedProgram:
        top = _Scope()
        lines = ["// generated by tests/strategies.py"]
        params = []
        for k in range(self.draw(st.integers(1, 4))):
            t = self.choice(TYPES)
            name = f"p{k}"
            n = NCOMP[t]
            if self.flip(12):
                lo = self.const(-2.0, 1.0)
                hi = lo + self.choice([0.25, 0.5, 1.0, 2.0])
                init = [lo + (hi - lo) * self.draw(st.integers(0, 8)) / 8.0 for _ in range(n)]
                rng = (lo, hi)
                bound = max(abs(lo), abs(hi))
            else:
                init = [self.const() for _ in range(n)]
                rng = None
                bound = max(abs(x) for x in init)
            if n == 1:
                init_text = _lit(init[0])
            elif len(set(init)) == 1 and self.flip():
                init_text = f"{t}({_lit(init[0])})"
            else:
                init_text = f"{t}({', '.join(_lit(x) for x in init)})"
            range_text = f" in [{_lit(rng[0])}, {_lit(rng[1])}]" if rng else ""
            lines.append(f"param {t} {name} = {init_text}{range_text};")
            top.vars[name] = Var(name, t, bound, writable=False)
            params.append({"name": name, "type": t, "range": list(rng) if rng else None,
                           "init": init[0] if n == 1 else init})
        if self.flip(6):
            c = self.const()
            top.vars["K0"] = Var("K0", "float", abs(c), writable=False)
            lines.append(f"const float K0 = {_lit(c)};")
        for _ in range(self.draw(st.integers(0, 2))):
            fl, f = self.function(top)
            lines += [""] + fl
            self.funcs.append(f)
        main = _Scope(top)
        self.in_main = True
        main.vars["uv"] = Var("uv", "vec2", UV_BOUND, writable=False)
        budget = [self.draw(st.integers(2, 7))]
        body = ["vec2 uv = fragCoord / iResolution.y;"]
        while budget[0] > 0:
            body += self.statement(main, 2, budget)
        col, _ = self.expr("vec3", main, 3)
        # every local of mainImage flows into the colour, so that no
        # statement is dead code
        body.append(f"vec3 col = {col};")
        if self.flip(10):   # a shape drawn over the background, as the corpus shaders do
            fill, _ = self.expr("vec3", main, 1)
            body.append(f"col = {self.cond(main, 2)} ? {fill} : col;")
        for v in sorted(main.vars.values(), key=lambda v: v.name):
            if v.name == "uv" and not self.flip(4):
                continue
            as3 = {"float": f"vec3({v.name})", "vec2": f"vec3({v.name}, 0.5)", "vec3": v.name}[v.type]
            body.append(self.choice([f"col += 0.125 * {as3};", f"col = mix(col, {as3}, 0.25);",
                                     f"col = col * 0.5 + sin({as3});"]))
        alpha = self.choice(["1.0", "0.5"])
        body.append(f"fragColor = vec4(col, {alpha});")
        lines += ["", "void mainImage(out vec4 fragColor, in vec2 fragCoord) {"]
        lines += ["    " + l for l in body] + ["}", ""]
        return GeneratedProgram("\n".join(lines), params)


@st.composite
def programs(draw) -> GeneratedProgram:
    """A well-typed .adsl program whose values stay finite (see the module
    docstring) for any parameter values in range and any image up to
    MAX_SIZE x MAX_SIZE pixels."""
    return _Gen(draw).program()


@st.composite
def param_values(draw, program: GeneratedProgram) -> dict:
    """Parameter values for ``program``: bounded parameters anywhere in
    their range (ends included), unbounded ones at their initial value."""
    out = {}
    for p in program.params:
        n = NCOMP[p["type"]]
        if p["range"] is None:
            out[p["name"]] = p["init"]
            continue
        lo, hi = p["range"]
        vals = [lo + (hi - lo) * draw(st.integers(0, 16)) / 16.0 for _ in range(n)]
        out[p["name"]] = vals[0] if n == 1 else vals
    return out


sizes = st.tuples(st.integers(1, MAX_SIZE), st.integers(1, MAX_SIZE))


# ---------------------------------------------------------------- corpus mutations

LINE_BREAK = re.compile(r"\r\n|\r|\n")
# str.splitlines() also breaks lines at these; the lexer does not
PY_ONLY_LINE_BREAKS = "\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"


def source_lines(data: bytes) -> list[str]:
    """The lines of a source file as the lexer counts them (\\n, \\r\\n and
    a lone \\r end a line), for checking the LINE:COL of diagnostics."""
    return LINE_BREAK.split(data.decode("utf-8", errors="replace"))


TYPE_NAMES = ["float", "int", "bool", "vec2", "vec3", "vec4", "ivec2", "mat2", "mat3", "void",
              "bvec2", "uint", "sampler2D", "double", "struct"]
TYPE_RE = re.compile(rb"\b(?:float|int|bool|vec[234]|ivec[234]|bvec[234]|mat[234]|void)\b")
IDENT_RE = re.compile(rb"[A-Za-z_][A-Za-z0-9_]*")
TOKEN_RE = re.compile(rb"[A-Za-z_][A-Za-z0-9_]*|\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+|\+\+|--|&&|\|\||[<>=!+\-*/]=|\S")
INTERESTING_BYTES = [b"(", b")", b"{", b"}", b"[", b"]", b";", b",", b".", b"#", b"@", b"\"", b"'",
                     b"\\", b"/*", b"*/", b"//", b"\n", b"\r", b"\t", b"\x00", b"\xff", b"\xc3\xa9",
                     b"\xe2\x80\x8b", b"1e99999", b"0x", b"#define", b"#if", b"#endif", b"param",
                     b"in [", b"?", b":", b"&&", b"++", b"return", b"break", b"for(;;)",
                     b"texture(iChannel0, uv)", b"1.0/0.0", b"-", b"=", b"<", b"9999999999"]
REPLACEMENT_IDENTS = [b"x", b"uv", b"fragColor", b"fragCoord", b"mainImage", b"param", b"float",
                      b"return", b"if", b"for", b"in", b"out", b"inout", b"const", b"iResolution",
                      b"iChannel0", b"texture", b"discard", b"main", b"sin", b"gl_FragColor",
                      b"_", b"a123456789", b"center", b"radius", b"vec4", b"struct", b"while"]


@dataclass
class Mutation:
    corpus: str          # the corpus file's name
    data: bytes          # the mutated contents
    steps: list[str]     # what was done, in order

    def __repr__(self):
        return f"Mutation({self.corpus!r}, steps={self.steps}, data={self.data!r})"


def _pos(draw, data: bytes, allow_end=True) -> int:
    return draw(st.integers(0, len(data) if allow_end else max(0, len(data) - 1)))


def _nth_match(draw, regex, data: bytes):
    matches = list(regex.finditer(data))
    if not matches:
        return None
    return matches[draw(st.integers(0, len(matches) - 1))]


@st.composite
def _mutate_once(draw, data: bytes) -> tuple[bytes, str]:
    kind = draw(st.sampled_from(["delete_token", "swap_type", "truncate", "insert_bytes",
                                 "duplicate_line", "replace_ident"]))
    if kind == "delete_token":
        m = _nth_match(draw, TOKEN_RE, data)
        if m is None:
            return data, "delete_token(none)"
        return data[:m.start()] + data[m.end():], f"delete_token({m.group().decode('latin-1')}@{m.start()})"
    if kind == "swap_type":
        m = _nth_match(draw, TYPE_RE, data)
        if m is None:
            return data, "swap_type(none)"
        new = draw(st.sampled_from(TYPE_NAMES)).encode()
        return data[:m.start()] + new + data[m.end():], \
            f"swap_type({m.group().decode()}->{new.decode()}@{m.start()})"
    if kind == "truncate":
        p = _pos(draw, data)
        return data[:p], f"truncate({p})"
    if kind == "insert_bytes":
        p = _pos(draw, data)
        if draw(st.booleans()):
            ins = draw(st.sampled_from(INTERESTING_BYTES))
        else:
            ins = draw(st.binary(min_size=1, max_size=8))
        return data[:p] + ins + data[p:], f"insert_bytes({ins!r}@{p})"
    if kind == "duplicate_line":
        lines = data.split(b"\n")
        i = draw(st.integers(0, len(lines) - 1))
        lines.insert(i, lines[i])
        return b"\n".join(lines), f"duplicate_line({i + 1})"
    m = _nth_match(draw, IDENT_RE, data)
    if m is None:
        return data, "replace_ident(none)"
    if draw(st.booleans()):
        others = sorted(set(IDENT_RE.findall(data)))
        new = draw(st.sampled_from(others))
    else:
        new = draw(st.sampled_from(REPLACEMENT_IDENTS))
    return data[:m.start()] + new + data[m.end():], \
        f"replace_ident({m.group().decode()}->{new.decode()}@{m.start()})"


def mutate(draw, data: bytes, max_steps: int = 3) -> tuple[bytes, list[str]]:
    steps = []
    for _ in range(draw(st.integers(1, max_steps))):
        data, what = draw(_mutate_once(data))
        steps.append(what)
    return data, steps


@st.composite
def corpus_mutations(draw, files: list[Path] | None = None, max_steps: int = 3) -> Mutation:
    """A corpus file with one to ``max_steps`` stacked mutations."""
    files = CORPUS_FILES if files is None else files
    path = draw(st.sampled_from(files))
    data, steps = mutate(draw, path.read_bytes(), max_steps)
    return Mutation(path.name, data, steps)


@st.composite
def program_mutations(draw, max_steps: int = 2) -> Mutation:
    """A generated program with one to ``max_steps`` mutations."""
    prog = draw(programs())
    data, steps = mutate(draw, prog.source.encode(), max_steps)
    return Mutation("generated.adsl", data, steps)
