"""Elaboration: check an .adsl AST and lower it to the scalar SSA IR.

One abstract interpreter does both jobs.  In *check* mode it walks every
function body once with opaque arguments, visiting both arms of every
``if`` and each loop body once, so that every name, type and call in the
file is checked (also in functions that are never called) and the call
graph is known (recursion is rejected).  In *lower* mode it executes
``mainImage`` symbolically:

- functions are inlined at each call, with ``in``/``out``/``inout``
  copy-in/copy-out;
- loops are unrolled; a loop must stop because its condition becomes a
  compile-time constant ``false`` within ``MAX_ITERATIONS`` (dynamic
  conditions and ``break`` become predicates);
- ``if``/``?:``/``&&``/``||`` whose condition is not constant execute both
  arms under a predicate: every assignment becomes
  ``x = select(predicate, new, old)``; ``return``, ``break`` and
  ``continue`` update the predicate;
- vectors, matrices, arrays and structs are flattened to scalar components
  (see ``adelta.sema.types``), so swizzle writes and dynamic indexing are
  selects over components;
- constant folding and common subexpression elimination happen in the IR
  builder as instructions are created.

The result is a ``Program`` whose outputs ``r``, ``g``, ``b`` are
``fragColor.rgb`` and the list of ``ParamInfo`` of the file.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from adelta.diagnostics import AdeltaError, Diagnostic, Span, NO_SPAN
from adelta.ir.ops import Op
from adelta.ir.program import Builder, Program, WorkBudgetExceeded
from adelta.ir.uniforms import SHADERTOY as SHADERTOY_UNIFORMS
from adelta.params import ParamInfo, BASE_SIZES
from adelta.parser import ast as A
from adelta.sema import builtins as B
from adelta.sema.types import (
    ArrayType, BOOL, BUILTIN_TYPES, FLOAT, INT, MatrixType, ScalarType, StructType,
    Type, UNSUPPORTED_TYPES, VOID, VectorType, element_kind, vec, width,
)
from adelta.sema.values import Frame, LoopState, Val, Var

MAX_ITERATIONS = 4096  # of one loop
MAX_TOTAL_ITERATIONS = 16_384  # unrolled loop iterations in one program
MAX_INSTRUCTIONS = 1_000_000
MAX_INLINED_CALLS = 20_000  # inlined function calls in one program
# The compile budget: IR instructions requested while lowering (new, shared,
# simplified or folded; ``Builder.work``), unrolled iterations and inlined
# calls included.  It counts work, not seconds, so the error is the same on
# any machine.  The largest corpus shader (raymarch/siggraph_logo) needs
# about 33 000; 250 000 is a few seconds of lowering.
MAX_WORK = 250_000
MAX_VALUE_COMPONENTS = 1 << 16  # scalar components of one variable

# With ``elaborate(..., switchable=True)`` a ``@prunable(L)`` block runs only
# where the uniform ``PRUNED_UNIFORM + L`` is below 0.5 (backends read a
# missing uniform as 0: every block runs): a fit drops blocks without
# compiling new programs (``adelta.fit.optimize.Problem.use_pruned``).
PRUNED_UNIFORM = "__pruned."

_GLSL_TYPES = {"float": FLOAT, "int": INT, "vec3": VectorType("float", 3), "vec4": VectorType("float", 4)}
# the Shadertoy uniforms (``adelta.ir.uniforms``): type and (leaf name, IR type) per component
UNIFORMS: dict[str, tuple[Type, list[tuple[str, str]]]] = {
    u.name: (_GLSL_TYPES[u.glsl_type], [(c, u.kind) for c in u.components]) for u in SHADERTOY_UNIFORMS}
UNSUPPORTED_NAMES = {
    "iChannel0": "texture channels (iChannel0..3)", "iChannel1": "texture channels (iChannel0..3)",
    "iChannel2": "texture channels (iChannel0..3)", "iChannel3": "texture channels (iChannel0..3)",
    "iChannelResolution": "texture channels (iChannelResolution)",
    "iChannelTime": "texture channels (iChannelTime)",
}
KNOWN_ANNOTATIONS = {"prunable", "animate"}


@dataclass
class FuncSig:
    name: str
    params: list[tuple[str, Type, str]]  # (name, type, qualifier 'in'/'out'/'inout')
    return_type: Type
    node: A.FunctionDef
    body: A.Block | None = None

    def describe(self) -> str:
        args = ", ".join((q + " " if q != "in" else "") + str(t) for _, t, q in self.params)
        return f"{self.return_type} {self.name}({args})"


@dataclass
class Elaborated:
    program: Program
    params: list[ParamInfo]
    functions: dict[str, list[FuncSig]]
    structs: dict[str, StructType]
    prunable: list[tuple[str, Span]] = field(default_factory=list)
    animate: list[Span] = field(default_factory=list)
    main: A.FunctionDef | None = None
    # Expressions of int type that were implicitly converted (leniency over
    # GLSL ES): id(node) -> (node, target type).  The GLSL export writes
    # these conversions out so that it stays strict.
    conversions: dict[int, tuple[object, Type]] = field(default_factory=dict)
    # The type of every checked expression node: id(node) -> Type.
    expr_types: dict[int, Type] = field(default_factory=dict)
    # The compile budget this program used (``Builder.work``; at most MAX_WORK).
    work: int = 0


class _Stop(Exception):
    """Internal: abandon check-mode walking of an unreachable region."""


def err(span, message) -> AdeltaError:
    return AdeltaError(message, span if span is not None else NO_SPAN)


def _did_you_mean(name: str, known) -> str:
    """`` (did you mean 'x'?)`` for the closest known name, or ''."""
    import difflib  # only an error pays for it
    close = difflib.get_close_matches(name, known, n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


class Elaborator:
    def __init__(self, unit: A.TranslationUnit, pruned: frozenset[str] = frozenset(),
                 switchable: bool = False):
        self.unit = unit
        self.b = Builder()
        self.b.max_work = MAX_WORK
        self.structs: dict[str, StructType] = {}
        self.functions: dict[str, list[FuncSig]] = {}
        self.globals: dict[str, Var] = {}
        self.params: list[ParamInfo] = []
        self.param_offset = 0
        self.check = False
        self.frames: list[Frame] = []
        self.call_stack: list[FuncSig] = []
        self.call_edges: dict[str, list[tuple[str, Span]]] = {}
        self.pruned = pruned
        self.switchable = switchable   # @prunable blocks under a run-time switch (``PRUNED_UNIFORM``)
        self.prunable: list[tuple[str, Span]] = []
        self.animate: list[Span] = []
        self.builtins = B.BUILTINS
        self.conversions: dict[int, tuple[object, Type]] = {}
        self.expr_types: dict[int, Type] = {}
        self.raymarch_roots: list[int] = []  # SDF values at the marched points
        self.iterations = 0
        self.inlined_calls = 0

    def record_conversion(self, v: Val, t: Type):
        if v.node is not None:
            self.conversions[id(v.node)] = (v.node, t)

    # ================================================================ driver

    def run(self) -> Elaborated:
        from adelta.sema.raymarch import HIT_TYPE
        if not any(isinstance(d, A.StructDecl) and d.name == HIT_TYPE.name for d in self.unit.decls):
            self.structs[HIT_TYPE.name] = HIT_TYPE
        T = self.b.b(True)
        self.global_frame = Frame("<global>", VOID, T, [], self.b.b(False), [self.globals], [], T)
        self.frames = [self.global_frame]
        for d in self.unit.decls:
            if isinstance(d, A.FunctionDef):
                self.declare_function(d)
            elif isinstance(d, A.StructDecl):
                self.declare_struct(d)
        # Globals and params are evaluated in order; functions may refer to
        # globals declared before their use at run time (GLSL order rules
        # are checked for globals only).
        for d in self.unit.decls:
            if isinstance(d, A.ParamDecl):
                self.declare_param(d)
            elif isinstance(d, A.VarDecl):
                self.global_vardecl(d)
            elif isinstance(d, A.Unsupported):
                raise err(d.span, f"{d.what} are not supported in .adsl files"
                          if d.what.endswith("s") else f"{d.what} is not supported")
            elif isinstance(d, (A.FunctionDef, A.StructDecl)):
                pass
            else:
                raise err(d.span, f"unexpected top-level {type(d).__name__}")
        main = self.find_main()
        self.check_all_functions()
        self.check_recursion()
        program = self.lower_main(main)
        return Elaborated(program, self.params, self.functions, self.structs, self.prunable,
                          self.animate, main.node, self.conversions, self.expr_types, self.b.work)

    # ================================================================ declarations

    def resolve_type(self, ts: A.TypeSpec, declarator_array=None, is_array=False) -> Type:
        name = ts.name
        if name in UNSUPPORTED_TYPES:
            raise err(ts.span, f"{name} is not supported ({UNSUPPORTED_TYPES[name]} is outside "
                      f"adelta's GLSL subset)")
        if name in BUILTIN_TYPES:
            t = BUILTIN_TYPES[name]
        elif name in self.structs:
            t = self.structs[name]
        else:
            raise err(ts.span, f"unknown type '{name}'")
        if ts.is_array or ts.array_size is not None:
            t = ArrayType(t, self.const_size(ts.array_size, ts.span) if ts.array_size is not None else -1)
        if is_array or declarator_array is not None:
            n = self.const_size(declarator_array, ts.span) if declarator_array is not None else -1
            t = ArrayType(t, n)
        return t

    def const_size(self, e: A.Expr, span) -> int:
        saved = self.check
        self.check = False
        try:
            v = self.expr(e)
        finally:
            self.check = saved
        c = self.b.const_value(v.comps[0]) if len(v.comps) == 1 else None
        if c is None or isinstance(c, bool) or not isinstance(v.type, ScalarType) or v.type.kind != "int":
            if isinstance(c, float) and c == int(c) and c > 0:
                return int(c)
            raise err(e.span, "array size must be a constant integer expression")
        if c <= 0:
            raise err(e.span, f"array size must be positive, got {c}")
        return int(c)

    def declare_struct(self, d: A.StructDecl):
        if d.name in self.structs or d.name in BUILTIN_TYPES:
            raise err(d.span, f"redefinition of type '{d.name}'")
        fields = []
        seen = set()
        for f in d.fields:
            t = self.resolve_type(f.type)
            if isinstance(t, ArrayType) and t.n < 0:
                raise err(f.span, "struct member arrays need a size")
            if f.name in seen:
                raise err(f.span, f"duplicate member '{f.name}' in struct '{d.name}'")
            seen.add(f.name)
            fields.append((f.name, t))
        self.structs[d.name] = StructType(d.name, tuple(fields))

    def declare_function(self, d: A.FunctionDef):
        clash = next((x for x in self.unit.decls if isinstance(x, A.ParamDecl) and x.name == d.name), None)
        if clash is None:
            clash = next((dec for x in self.unit.decls if isinstance(x, A.VarDecl)
                          for dec in x.declarators if dec.name == d.name), None)
        if clash is not None:
            raise err(d.span, f"redefinition of '{d.name}' as a function (first defined at {clash.span})")
        if d.name in B.UNSUPPORTED_FUNCTIONS:
            raise err(d.span, f"cannot redefine the built-in function '{d.name}'")
        for a in d.annotations:
            raise err(a.span, f"annotation '@{a.name}' cannot be applied to a function")
        rt = self.resolve_type(d.return_type)
        params = []
        for p in d.params:
            t = self.resolve_type(p.type)
            if t == VOID:
                if len(d.params) == 1 and not p.name:
                    continue
                raise err(p.span, "a parameter cannot have type void")
            params.append((p.name, t, p.qualifier or "in"))
        sig = FuncSig(d.name, params, rt, d, d.body)
        overloads = self.functions.setdefault(d.name, [])
        for other in overloads:
            if [t for _, t, _ in other.params] == [t for _, t, _ in params]:
                if other.return_type != rt:
                    raise err(d.span, f"'{d.name}' redeclared with a different return type")
                if other.body is not None and d.body is not None:
                    raise err(d.span, f"redefinition of function '{sig.describe()}'")
                if d.body is not None:
                    other.body = d.body
                    other.node = d
                return
        overloads.append(sig)

    def declare_param(self, d: A.ParamDecl):
        name = d.name
        self.check_new_global(name, d.span)
        t = self.resolve_type(d.type)
        base = t.elem if isinstance(t, ArrayType) else t
        if base.glsl() not in BASE_SIZES:
            raise err(d.type.span, f"parameter '{name}' has type {t}; parameters must be float, "
                      f"vec2, vec3, vec4 or arrays of these")
        annotations = []
        for a in d.annotations:
            if a.name not in KNOWN_ANNOTATIONS:
                raise err(a.span, f"unknown annotation '@{a.name}'")
            annotations.append(a.name)
        init = self.expr(d.init)
        if isinstance(t, ArrayType) and t.n < 0:
            if not isinstance(init.type, ArrayType):
                raise err(d.init.span, f"initial value of '{name}' must be an array")
            t = ArrayType(t.elem, init.type.n)
        init = self.coerce(init, t, d.init.span, f"initial value of parameter '{name}'")
        values = []
        for c in init.comps:
            v = self.b.const_value(c)
            if v is None:
                raise err(d.init.span, f"initial value of parameter '{name}' must be a constant expression")
            if not (abs(float(v)) < float("inf")):
                raise err(d.init.span, f"initial value of parameter '{name}' is not finite ({float(v)})")
            values.append(float(v))
        lo = hi = None
        if d.lo is not None:
            lo = self.const_scalar(d.lo, f"lower bound of '{name}'")
            hi = self.const_scalar(d.hi, f"upper bound of '{name}'")
            if lo == hi:
                raise err(d.lo.span, f"empty range [{lo:g}, {hi:g}] for parameter '{name}'")
            if lo > hi:
                raise err(d.lo.span, f"inverted range [{lo:g}, {hi:g}] for parameter '{name}': "
                          f"the lower bound must come first")
        init_lo = init_hi = None
        if d.init_lo is not None:
            init_lo = self.const_scalar(d.init_lo, f"lower bound of the restart interval of '{name}'")
            init_hi = self.const_scalar(d.init_hi, f"upper bound of the restart interval of '{name}'")
            where = f"restart interval 'init in [{init_lo:g}, {init_hi:g}]' of parameter '{name}'"
            bounds = Span(d.init_lo.span.source, d.init_lo.span.line, d.init_lo.span.col,
                          d.init_hi.span.end_line, d.init_hi.span.end_col)
            if init_lo > init_hi:
                raise err(bounds, f"inverted {where}: the lower bound must come first")
            if lo is not None and not lo <= init_lo <= init_hi <= hi:
                raise err(bounds, f"{where} is not inside its range [{lo:g}, {hi:g}]")
        info = ParamInfo(name, base.glsl(), t.n if isinstance(t, ArrayType) else None,
                         tuple(values), lo, hi, span=d.span, init_span=d.init.span,
                         annotations=tuple(annotations), init_lo=init_lo, init_hi=init_hi)
        comps = []
        for j in range(info.size):
            self.b.span = d.span
            comps.append(self.b.leaf(Op.PARAM, self.param_offset + j, "f"))
        self.param_offset += info.size
        self.params.append(info)
        self.globals[name] = Var(name, t, comps, d.span, readonly="parameter", is_global=True)

    def const_scalar(self, e: A.Expr, what: str) -> float:
        v = self.expr(e)
        if not isinstance(v.type, ScalarType) or v.type.kind == "bool":
            raise err(e.span, f"{what} must be a number")
        c = self.b.const_value(v.comps[0])
        if c is None:
            raise err(e.span, f"{what} must be a constant")
        c = float(c)
        if c != c or c in (float("inf"), float("-inf")):
            raise err(e.span, f"{what} must be finite")
        return c

    def check_new_global(self, name: str, span):
        if name in self.globals:
            raise err(span, f"redefinition of '{name}' (first defined at {self.globals[name].span})")
        if name in UNIFORMS:
            raise err(span, f"'{name}' is a Shadertoy built-in uniform and cannot be redefined")

    def global_vardecl(self, d: A.VarDecl):
        for q in d.qualifiers:
            if q in ("uniform", "in", "out", "varying", "attribute", "buffer", "shared"):
                raise err(d.span, f"'{q}' declarations are not supported in .adsl files "
                          f"(use 'param' for tunable values)")
        base = self.resolve_type(d.type)
        for dec in d.declarators:
            self.check_new_global(dec.name, dec.span)
            t = self.declarator_type(base, dec)
            val, t = self.init_value(t, dec, d.const)
            self.globals[dec.name] = Var(dec.name, t, list(val.comps), dec.span,
                                         readonly="constant" if d.const else None, is_global=True)

    def declarator_type(self, base: Type, dec: A.Declarator) -> Type:
        if dec.is_array or dec.array_size is not None:
            n = self.const_size(dec.array_size, dec.span) if dec.array_size is not None else -1
            return ArrayType(base, n)
        return base

    def init_value(self, t: Type, dec: A.Declarator, const: bool) -> tuple[Val, Type]:
        if dec.init is None:
            if const:
                raise err(dec.span, f"constant '{dec.name}' needs an initial value")
            if isinstance(t, ArrayType) and t.n < 0:
                raise err(dec.span, f"array '{dec.name}' needs a size or an initial value")
            return self.zero(t, dec.span), t
        v = self.expr(dec.init)
        if isinstance(t, ArrayType) and t.n < 0:
            if not isinstance(v.type, ArrayType):
                raise err(dec.init.span, f"'{dec.name}' is an array; its initial value is {v.type}")
            t = ArrayType(t.elem, v.type.n)
        v = self.coerce(v, t, dec.init.span, f"initial value of '{dec.name}'")
        return v, t

    def find_main(self) -> FuncSig:
        sigs = self.functions.get("mainImage")
        span0 = self.unit.span
        if not sigs:
            raise err(span0, "no mainImage function: an .adsl file must define "
                      "'void mainImage(out vec4 fragColor, in vec2 fragCoord)'")
        for s in sigs:
            ok = (s.return_type == VOID and len(s.params) == 2
                  and s.params[0][1] == VectorType("float", 4) and s.params[0][2] == "out"
                  and s.params[1][1] == VectorType("float", 2) and s.params[1][2] == "in")
            if ok:
                if s.body is None:
                    raise err(s.node.span, "mainImage is declared but never defined")
                return s
        s = sigs[0]
        raise err(s.node.span, f"mainImage has the wrong signature '{s.describe()}'; expected "
                  f"'void mainImage(out vec4 fragColor, in vec2 fragCoord)'")

    # ================================================================ checking

    def check_all_functions(self):
        saved_globals = {name: list(var.comps) for name, var in self.globals.items()}
        self.check = True
        try:
            for name, sigs in self.functions.items():
                for sig in sigs:
                    if sig.body is None:
                        continue
                    args = []
                    for k, (pname, t, q) in enumerate(sig.params):
                        comps = [self.b.leaf(Op.UNIFORM, f"__check.{sig.name}.{k}.{j}", c)
                                 for j, c in enumerate(t.comps())]
                        args.append(Val(t, comps))
                    self.inline(sig, args, sig.node.span)
        finally:
            self.check = False
            for name, comps in saved_globals.items():
                self.globals[name].comps = comps

    def check_recursion(self):
        state: dict[str, int] = {}

        def visit(name, path):
            state[name] = 1
            for callee, span in self.call_edges.get(name, []):
                if state.get(callee) == 1:
                    cycle = " -> ".join(p.split("(")[0].split()[-1] for p in path + [callee])
                    raise err(span, f"recursion is not supported: {cycle}")
                if state.get(callee, 0) == 0:
                    visit(callee, path + [callee])
            state[name] = 2

        for name in list(self.call_edges):
            if state.get(name, 0) == 0:
                visit(name, [name])

    # ================================================================ lowering main

    def lower_main(self, main: FuncSig) -> Program:
        b = self.b
        b.span = main.node.span
        frag_coord = Val(VectorType("float", 2), [b.leaf(Op.COORD, 0), b.leaf(Op.COORD, 1)])
        color = self.zero(VectorType("float", 4))
        outs = self.inline(main, [color, frag_coord], main.node.span, return_outs=True)
        out_color = outs[0]
        for name, c in zip("rgb", out_color.comps[:3]):
            b.output(name, c)
        from adelta.ir.passes import eliminate_dead_code
        marched = set()
        if self.raymarch_roots:
            from adelta.ir.continuity import analyse
            pdep = analyse(b.program).pdep
            for root in self.raymarch_roots:
                marched.update(i for i in range(pdep[root].bit_length()) if pdep[root] >> i & 1)
        program = eliminate_dead_code(b.program)
        program.meta.pop("remap", None)
        program.meta["param_count"] = self.param_offset
        program.meta["raymarch_params"] = sorted(marched)
        return program

    # ================================================================ frames and predicates

    @property
    def frame(self) -> Frame:
        return self.frames[-1]

    def pred(self) -> int:
        """The predicate under which the current statement executes."""
        f = self.frame
        p = self.b.and_(f.mask, self.b.not_(f.done))
        if f.loops:
            lp = f.loops[-1]
            p = self.b.and_(p, self.b.not_(self.b.or_(lp.broken, lp.continued)))
        return p

    def reachable(self) -> bool:
        return self.check or not self.b.is_const(self.pred(), False)

    def lookup(self, name: str, span) -> Var:
        for scope in reversed(self.frame.scopes):
            if name in scope:
                return scope[name]
        if name in self.globals:
            return self.globals[name]
        if name in UNIFORMS:
            t, leaves = UNIFORMS[name]
            comps = [self.b.leaf(Op.UNIFORM, n, ty) for n, ty in leaves]
            return Var(name, t, comps, span, readonly="Shadertoy uniform")
        if name in UNSUPPORTED_NAMES:
            raise err(span, f"{name} is not supported: {UNSUPPORTED_NAMES[name]} are outside "
                      f"adelta's GLSL subset (no texture sampling)")
        known = [n for sc in self.frame.scopes for n in sc] + list(self.globals) + list(UNIFORMS)
        raise err(span, f"unknown name '{name}'{_did_you_mean(name, known)}")

    def find_var(self, name: str) -> Var | None:
        for scope in reversed(self.frame.scopes):
            if name in scope:
                return scope[name]
        return self.globals.get(name)

    def declare_local(self, name: str, t: Type, comps: list[int], span, readonly=None):
        scope = self.frame.scopes[-1]
        if name in scope:
            raise err(span, f"redefinition of '{name}' in the same scope")
        if name in self.structs or name in BUILTIN_TYPES:
            raise err(span, f"'{name}' is a type name")
        scope[name] = Var(name, t, list(comps), span, readonly=readonly)

    def zero(self, t: Type, span=None) -> Val:
        if t.size > MAX_VALUE_COMPONENTS:
            raise err(span if span is not None else self.b.span,
                      f"{t} has {t.size} components; adelta supports at most {MAX_VALUE_COMPONENTS} per value")
        comps = []
        for c in t.comps():
            comps.append(self.b.const(0, c))
        return Val(t, comps)

    def check_size(self, span):
        if len(self.b.program.instrs) > MAX_INSTRUCTIONS:
            raise err(span, f"program too large after inlining and unrolling "
                      f"(over {MAX_INSTRUCTIONS} instructions)")

    # ================================================================ function calls

    def inline(self, sig: FuncSig, args: list[Val], span, return_outs=False):
        """Inline ``sig`` with evaluated arguments; returns (result, out values)."""
        if sig.body is None:
            raise err(span, f"function '{sig.describe()}' is declared but never defined")
        if any(s is sig for s in self.call_stack):
            cycle = " -> ".join([s.name for s in self.call_stack] + [sig.name])
            raise err(span, f"recursion is not supported: {cycle}")
        self.inlined_calls += 1
        if self.inlined_calls > MAX_INLINED_CALLS:
            raise err(span, f"the program inlines more than {MAX_INLINED_CALLS} function calls in all; "
                      f"it is too large to compile")
        caller_pred = self.pred()
        F = self.b.b(False)
        frame = Frame(sig.name, sig.return_type, caller_pred, self.zero(sig.return_type).comps,
                      F, [{}], [], caller_pred, sig.describe())
        for (pname, t, q), a in zip(sig.params, args):
            if not pname:
                continue
            comps = self.zero(t).comps if q == "out" else a.comps
            frame.scopes[0][pname] = Var(pname, t, list(comps), sig.node.span)
        self.frames.append(frame)
        self.call_stack.append(sig)
        try:
            try:
                self.block(sig.body, new_scope=False)
            except _Stop:
                pass
            outs = []
            for (pname, t, q) in sig.params:
                if q in ("out", "inout") and pname:
                    outs.append(frame.scopes[0][pname].value())
                else:
                    outs.append(None)
        finally:
            self.call_stack.pop()
            self.frames.pop()
        if return_outs:
            return outs
        return Val(sig.return_type, frame.ret), outs

    def call_user(self, name: str, e: A.Call) -> Val:
        sigs = self.functions[name]
        args = [self.expr(a) for a in e.args]
        sig, conv = self.resolve_overload(name, sigs, args, e)
        if self.frames and self.frame.name != "<global>":
            self.call_edges.setdefault(self.frame.key, []).append((sig.describe(), e.span))
        lvalues = []
        final_args = []
        for k, ((pname, t, q), a, arg_e) in enumerate(zip(sig.params, args, e.args)):
            if q in ("out", "inout"):
                lv = self.lvalue(arg_e, f"argument {k + 1} of '{name}' is an {q} parameter and")
                lvalues.append((lv, t, arg_e))
            else:
                lvalues.append(None)
            final_args.append(self.coerce(a, t, arg_e.span, f"argument {k + 1} of '{name}'") if conv else a)
        if self.check:
            # Signature-level call: an opaque result; bodies are checked once each.
            result = Val(sig.return_type, [self.b.leaf(Op.UNIFORM, f"__call.{len(self.b.program.instrs)}.{j}", c)
                                           for j, c in enumerate(sig.return_type.comps())])
            for item in lvalues:
                if item is not None:
                    lv, t, arg_e = item
                    opaque = Val(t, [self.b.leaf(Op.UNIFORM, f"__out.{len(self.b.program.instrs)}.{j}", c)
                                     for j, c in enumerate(t.comps())])
                    self.store(lv, self.coerce(opaque, lv.type, arg_e.span, "out argument"), arg_e.span)
            return result
        result, outs = self.inline(sig, final_args, e.span)
        for item, out in zip(lvalues, outs):
            if item is not None and out is not None:
                lv, t, arg_e = item
                self.store(lv, self.coerce(out, lv.type, arg_e.span, "out argument"), arg_e.span)
        self.check_size(e.span)
        return result

    def resolve_overload(self, name, sigs, args, e):
        types = [a.type for a in args]
        exact = [s for s in sigs if [t for _, t, _ in s.params] == types]
        if exact:
            return exact[0], False
        loose = [s for s in sigs if len(s.params) == len(types)
                 and all(self.convertible(a, t) for a, (_, t, _) in zip(types, s.params))]
        if len(loose) >= 1:
            return loose[0], True
        got = ", ".join(str(t) for t in types)
        cands = "; ".join(s.describe() for s in sigs)
        if len(sigs) == 1 and len(sigs[0].params) != len(types):
            raise err(e.span, f"'{name}' takes {len(sigs[0].params)} argument"
                      f"{'s' if len(sigs[0].params) != 1 else ''}, got {len(types)} (declared as {cands})")
        raise err(e.span, f"no matching overload for {name}({got}); candidates: {cands}")

    @staticmethod
    def convertible(src: Type, dst: Type) -> bool:
        if src == dst:
            return True
        if isinstance(src, ScalarType) and isinstance(dst, ScalarType):
            return src.kind == "int" and dst.kind == "float"
        if isinstance(src, VectorType) and isinstance(dst, VectorType):
            return src.n == dst.n and src.kind == "int" and dst.kind == "float"
        if isinstance(src, ArrayType) and isinstance(dst, ArrayType):
            return src.n == dst.n and Elaborator.convertible(src.elem, dst.elem)
        return False

    def coerce(self, v: Val, t: Type, span, what: str) -> Val:
        if v.type == t:
            return v
        if self.convertible(v.type, t):
            self.record_conversion(v, t)
            return Val(t, [self.convert(c, k) for c, k in zip(v.comps, t.comps())])
        raise err(span, f"{what} has type {v.type}, expected {t}")

    def convert(self, c: int, kind: str) -> int:
        """Convert one scalar IR value to component kind 'f', 'i' or 'b'."""
        src = self.b.type_of(c)
        if src == kind:
            return c
        b = self.b
        if kind == "f":
            return b.op(Op.ITOF, c) if src == "i" else b.op(Op.BTOF, c)
        if kind == "i":
            return b.op(Op.FTOI, c) if src == "f" else b.op(Op.BTOI, c)
        return b.op(Op.NE, c, b.const(0, src))

    # ================================================================ statements

    def block(self, blk: A.Block, new_scope=True):
        if new_scope:
            self.frame.scopes.append({})
        try:
            for s in blk.stmts:
                if not self.reachable():
                    if self.check:
                        continue
                    break
                self.stmt(s)
        finally:
            if new_scope:
                self.frame.scopes.pop()

    def stmt(self, s: A.Stmt):
        self.b.span = s.span
        method = getattr(self, "stmt_" + type(s).__name__, None)
        if method is None:
            raise err(s.span, f"{type(s).__name__} statements are not supported")
        method(s)

    def stmt_StructDecl(self, s: A.StructDecl):
        if not self.check and s.name in self.structs:
            return  # declared when the function was first checked
        self.declare_struct(s)

    def stmt_Block(self, s: A.Block):
        self.block(s)

    def stmt_EmptyStmt(self, s):
        pass

    def stmt_ExprStmt(self, s: A.ExprStmt):
        self.expr(s.expr)

    def stmt_VarDecl(self, d: A.VarDecl):
        for q in d.qualifiers:
            if q in ("uniform", "in", "out", "varying", "attribute"):
                raise err(d.span, f"'{q}' is not allowed on a local variable")
        base = self.resolve_type(d.type)
        for dec in d.declarators:
            t = self.declarator_type(base, dec)
            val, t = self.init_value(t, dec, d.const)
            self.declare_local(dec.name, t, val.comps, dec.span, readonly="constant" if d.const else None)

    def stmt_If(self, s: A.If):
        c = self.condition(s.cond, "if condition")
        cv = self.b.const_value(c)
        f = self.frame
        saved = f.mask
        if cv is not None and not self.check:
            if cv:
                self.scoped(s.then)
            elif s.otherwise is not None:
                self.scoped(s.otherwise)
            return
        try:
            f.mask = self.b.and_(saved, c)
            self.scoped(s.then)
            if s.otherwise is not None:
                f.mask = self.b.and_(saved, self.b.not_(c))
                self.scoped(s.otherwise)
        finally:
            f.mask = saved

    def scoped(self, s: A.Stmt):
        self.frame.scopes.append({})
        try:
            self.stmt(s)
        finally:
            self.frame.scopes.pop()

    def condition(self, e: A.Expr, what: str) -> int:
        v = self.expr(e)
        if v.type != BOOL:
            raise err(e.span, f"{what} must be a bool, got {v.type}")
        return v.comps[0]

    def stmt_For(self, s: A.For):
        self.frame.scopes.append({})
        try:
            self.loop(s, s.cond, s.body, s.step, check_first=True, init=s.init)
        finally:
            self.frame.scopes.pop()

    def stmt_While(self, s: A.While):
        self.loop(s, s.cond, s.body, None, check_first=True)

    def stmt_DoWhile(self, s: A.DoWhile):
        self.loop(s, s.cond, s.body, None, check_first=False)

    def loop(self, s, cond_e, body, step_e, check_first: bool, init=None):
        """Unroll a loop.  The condition and the step run under the loop's
        entry predicate only (not under ``break``/``return`` flags), so that a
        counter stays a compile-time constant after a dynamic ``break``; the
        variables they write are restored, for the pixels that broke out, to
        their values when they broke."""
        f = self.frame
        F = self.b.b(False)
        state = LoopState(F, F)
        f.loops.append(state)
        saved_mask = f.mask
        init_e = init.expr if isinstance(init, A.ExprStmt) else None
        control_vars = self.assigned_vars([init_e, cond_e, step_e])
        at_entry = {id(v): list(v.comps) for v in control_vars}
        entry_pred = self.pred()
        if init is not None:
            with self.control_flow_free(f):
                self.stmt(init)
        at_break = {id(v): list(v.comps) for v in control_vars}
        try:
            iterations = MAX_ITERATIONS if not self.check else 1
            for it in range(iterations + 1):
                broken_before = state.broken
                if check_first or it > 0:
                    if cond_e is not None:
                        with self.control_flow_free(f):
                            c = self.condition(cond_e, "loop condition")
                        cv = self.b.const_value(c)
                        if cv is False and not self.check:
                            return
                        if cv is None:
                            state.broken = self.b.or_(state.broken, self.b.and_(self.pred(), self.b.not_(c)))
                if not self.reachable():
                    return
                if it == iterations:
                    if self.check:
                        return
                    raise err(s.span, f"loop does not finish within {MAX_ITERATIONS} iterations: its "
                              f"trip count must be bounded by a compile-time constant "
                              f"(for example 'for (int i = 0; i < 64; i++)' with 'break')")
                self.frame.scopes.append({})
                try:
                    self.stmt(body) if not isinstance(body, A.Block) else self.block(body, new_scope=False)
                finally:
                    self.frame.scopes.pop()
                state.continued = F
                for v in control_vars:
                    at_break[id(v)] = [self.b.select(broken_before, old, cur)
                                       for old, cur in zip(at_break[id(v)], v.comps)]
                if step_e is not None:
                    self.b.span = step_e.span
                    with self.control_flow_free(f):
                        self.expr(step_e)
                self.check_size(s.span)
                self.iterations += 1
                if self.iterations > MAX_TOTAL_ITERATIONS:
                    raise err(s.span, f"the program unrolls to more than {MAX_TOTAL_ITERATIONS} loop "
                              f"iterations in all (nested loops multiply); reduce the trip counts")
                if self.check:
                    return
        finally:
            for v in control_vars:
                final = [self.b.select(state.broken, old, cur) for old, cur in zip(at_break[id(v)], v.comps)]
                v.comps = [self.b.select(entry_pred, x, e) for x, e in zip(final, at_entry[id(v)])]
            f.loops.pop()
            f.mask = saved_mask

    def assigned_vars(self, exprs) -> list[Var]:
        """Variables written (assigned, incremented) by the given expressions."""
        out: list[Var] = []
        for e in exprs:
            if e is None:
                continue
            for node in A.walk(e):
                target = None
                if isinstance(node, (A.Assign, A.IncDec)):
                    target = node.target
                while isinstance(target, (A.Field, A.Index)):
                    target = target.base
                if isinstance(target, A.Name):
                    try:
                        var = self.lookup(target.id, target.span)
                    except AdeltaError:
                        continue
                    if all(var is not v for v in out):
                        out.append(var)
        return out

    def control_flow_free(self, f: Frame):
        elab = self

        class _Free:
            def __enter__(self_inner):
                self_inner.saved = (f.done, f.loops, f.mask)
                f.done = elab.b.b(False)
                f.loops = []
                f.mask = elab.b.b(True)

            def __exit__(self_inner, *exc):
                f.done, f.loops, f.mask = self_inner.saved
                return False
        return _Free()

    def stmt_Break(self, s):
        f = self.frame
        if not f.loops:
            raise err(s.span, "'break' outside a loop")
        lp = f.loops[-1]
        lp.broken = self.b.or_(lp.broken, self.pred())

    def stmt_Continue(self, s):
        f = self.frame
        if not f.loops:
            raise err(s.span, "'continue' outside a loop")
        lp = f.loops[-1]
        lp.continued = self.b.or_(lp.continued, self.pred())

    def stmt_Return(self, s: A.Return):
        f = self.frame
        if f.name == "<global>":
            raise err(s.span, "'return' outside a function")
        if s.value is None:
            if f.return_type != VOID:
                raise err(s.span, f"'{f.name}' must return a value of type {f.return_type}")
        else:
            if f.return_type == VOID:
                raise err(s.value.span, f"'{f.name}' returns void; it cannot return a value")
            v = self.coerce(self.expr(s.value), f.return_type, s.value.span, "return value")
            p = self.pred()
            f.ret = [self.b.select(p, new, old) for new, old in zip(v.comps, f.ret)]
        f.done = self.b.or_(f.done, self.pred())

    def stmt_Discard(self, s):
        raise err(s.span, "discard is not supported: every pixel of an .adsl shader produces a colour")

    def stmt_Switch(self, s):
        raise err(s.span, "switch statements are not supported (use if / else if)")

    def stmt_Annotated(self, s: A.Annotated):
        labels = []
        for a in s.annotations:
            if a.name not in KNOWN_ANNOTATIONS:
                raise err(a.span, f"unknown annotation '@{a.name}' (known: @prunable, @animate)")
            if a.name == "prunable":
                label = self.annotation_label(a) if a.args else f"line {s.span.line}"
                labels.append(label)
                if not self.check and all(label != known for known, _ in self.prunable):
                    self.prunable.append((label, s.span))
            elif a.name == "animate":
                if not isinstance(s.stmt, A.VarDecl):
                    raise err(a.span, "@animate applies to a local variable declaration")
                if not self.check and s.span not in self.animate:
                    self.animate.append(s.span)
        if not self.check and any(label in self.pruned for label in labels):
            return
        if self.switchable and labels and not self.check:
            # the block runs where none of its labels' switches is on (a uniform, 0 by default)
            f = self.frame
            saved = f.mask
            try:
                for label in labels:
                    on = self.b.leaf(Op.UNIFORM, PRUNED_UNIFORM + label, "f")
                    f.mask = self.b.and_(f.mask, self.b.op(Op.LT, on, self.b.f(0.5)))
                self.stmt(s.stmt)
            finally:
                f.mask = saved
            return
        self.stmt(s.stmt)

    def annotation_label(self, a: A.Annotation) -> str:
        """A label names a block; ``@prunable(i)`` with ``i`` an integer
        variable (a loop counter) labels each iteration: ``i=0``, ``i=1``..."""
        if len(a.args) != 1:
            raise err(a.span, "@prunable takes at most one label (a name or a number)")
        arg = a.args[0]
        if isinstance(getattr(arg, "value", None), str):  # a string literal label
            return arg.value
        if isinstance(arg, A.Name):
            var = self.find_var(arg.id)
            if var is not None and var.type == INT and var.comps:
                value = self.b.const_value(var.comps[0])
                if value is not None and not self.check:
                    return f"{arg.id}={value}"
                if self.check:
                    return f"{arg.id}=?"
            return arg.id
        if isinstance(arg, (A.IntLit, A.FloatLit)):
            return arg.text or str(arg.value)
        raise err(arg.span, "@prunable takes a label: a name or a number")

    # ================================================================ lvalues

    @dataclass
    class LValue:
        var: Var
        indices: list[int]  # flat component indices of var
        type: Type
        dynamic: object = None  # (index IR value, element size, element offsets) for a[i] writes

    def lvalue(self, e: A.Expr, what: str = "the left side of an assignment") -> "Elaborator.LValue":
        if isinstance(e, A.Name):
            var = self.lookup(e.id, e.span)
            if var.readonly:
                raise err(e.span, self.readonly_message(var))
            return self.LValue(var, list(range(var.type.size)), var.type)
        if isinstance(e, A.Field):
            base = self.lvalue(e.base, what)
            if base.dynamic is not None:
                raise err(e.span, "assignment through a dynamically indexed element is not supported")
            t = base.type
            if isinstance(t, StructType):
                fo = t.field_offset(e.name)
                if fo is None:
                    raise err(e.span, f"struct {t.name} has no member '{e.name}'")
                off, ft = fo
                return self.LValue(base.var, base.indices[off:off + ft.size], ft)
            if isinstance(t, (VectorType, ScalarType)):
                idx = B.swizzle_indices(e.name, width(t), e.span)
                if len(set(idx)) != len(idx):
                    raise err(e.span, f"swizzle '{e.name}' repeats a component and cannot be assigned to")
                kind = element_kind(t)
                return self.LValue(base.var, [base.indices[i] for i in idx], vec(len(idx), kind))
            raise err(e.span, f"type {t} has no member '{e.name}'")
        if isinstance(e, A.Index):
            base = self.lvalue(e.base, what)
            if base.dynamic is not None:
                raise err(e.span, "nested dynamic indexing in an assignment is not supported")
            elem_t, n, esize = self.index_shape(base.type, e.span)
            iv = self.index_value(e.index)
            c = self.b.const_value(iv)
            if c is not None:
                self.bounds(c, n, e.index.span)
                return self.LValue(base.var, base.indices[c * esize:(c + 1) * esize], elem_t)
            return self.LValue(base.var, base.indices, elem_t, dynamic=(iv, esize, n))
        if isinstance(e, A.Call) or isinstance(e, A.Binary) or isinstance(e, A.Ternary):
            raise err(e.span, f"{what} must be a variable, not an expression")
        raise err(e.span, f"{what} must be a variable")

    def readonly_message(self, var: Var) -> str:
        if var.readonly == "parameter":
            return f"cannot assign to parameter '{var.name}': parameters are read-only"
        if var.readonly == "constant":
            return f"cannot assign to constant '{var.name}'"
        return f"cannot assign to {var.readonly} '{var.name}'"

    def load(self, lv: "Elaborator.LValue") -> Val:
        if lv.dynamic is None:
            return Val(lv.type, [lv.var.comps[i] for i in lv.indices])
        iv, esize, n = lv.dynamic
        return self.dynamic_read([lv.var.comps[i] for i in lv.indices], iv, esize, n, lv.type)

    def store(self, lv: "Elaborator.LValue", v: Val, span):
        if v.type != lv.type:
            v = self.coerce(v, lv.type, span, "assigned value")
        p = self.pred()
        comps = lv.var.comps
        if lv.dynamic is None:
            for i, new in zip(lv.indices, v.comps):
                comps[i] = self.b.select(p, new, comps[i])
            return
        iv, esize, n = lv.dynamic
        for k in range(n):
            hit = self.b.and_(p, self.b.op(Op.EQ, iv, self.b.i(k)))
            for j in range(esize):
                i = lv.indices[k * esize + j]
                comps[i] = self.b.select(hit, v.comps[j], comps[i])

    def index_shape(self, t: Type, span):
        if isinstance(t, ArrayType):
            return t.elem, t.n, t.elem.size
        if isinstance(t, VectorType):
            return t.elem, t.n, 1
        if isinstance(t, MatrixType):
            return t.column, t.cols, t.rows
        raise err(span, f"type {t} cannot be indexed")

    def index_value(self, e: A.Expr) -> int:
        v = self.expr(e)
        if not isinstance(v.type, ScalarType) or v.type.kind == "bool":
            raise err(e.span, f"an index must be an integer, got {v.type}")
        c = v.comps[0]
        if v.type.kind == "float":
            c = self.b.op(Op.FTOI, c)
        return c

    def bounds(self, c, n, span):
        if self.check and c is None:
            return
        if not (0 <= c < n):
            raise err(span, f"index {c} is out of range [0, {n - 1}]")

    def dynamic_read(self, comps, iv, esize, n, elem_t) -> Val:
        out = [comps[(n - 1) * esize + j] for j in range(esize)]
        for k in range(n - 2, -1, -1):
            hit = self.b.op(Op.EQ, iv, self.b.i(k))
            out = [self.b.select(hit, comps[k * esize + j], out[j]) for j in range(esize)]
        return Val(elem_t, out)

    # ================================================================ expressions

    def expr(self, e: A.Expr) -> Val:
        saved = self.b.span
        self.b.span = e.span
        try:
            method = getattr(self, "expr_" + type(e).__name__, None)
            if method is None:
                raise err(e.span, f"{type(e).__name__} expressions are not supported")
            v = method(e)
            v = Val(v.type, v.comps, e)
            self.expr_types[id(e)] = v.type
            return v
        finally:
            self.b.span = saved

    def expr_FloatLit(self, e):
        return Val(FLOAT, [self.b.f(e.value)])

    def expr_IntLit(self, e):
        v = e.value
        if not (-2**31 <= v < 2**32):
            raise err(e.span, f"integer literal {e.text or v} does not fit in 32 bits")
        return Val(INT, [self.b.i(v)])

    def expr_BoolLit(self, e):
        return Val(BOOL, [self.b.b(e.value)])

    def expr_Name(self, e: A.Name):
        return self.lookup(e.id, e.span).value()

    def expr_Comma(self, e: A.Comma):
        v = None
        for x in e.exprs:
            v = self.expr(x)
        return v

    def expr_Field(self, e: A.Field):
        base = self.expr(e.base)
        t = base.type
        if isinstance(t, StructType):
            fo = t.field_offset(e.name)
            if fo is None:
                raise err(e.span, f"struct {t.name} has no member '{e.name}'")
            off, ft = fo
            return Val(ft, base.comps[off:off + ft.size])
        if isinstance(t, (VectorType, ScalarType)) and t.glsl() != "void":
            idx = B.swizzle_indices(e.name, width(t), e.span)
            return Val(vec(len(idx), element_kind(t)), [base.comps[i] for i in idx])
        raise err(e.span, f"type {t} has no member '{e.name}'")

    def expr_MethodCall(self, e: A.MethodCall):
        base = self.expr(e.base)
        if e.name == "length" and not e.args:
            if isinstance(base.type, ArrayType):
                return Val(INT, [self.b.i(base.type.n)])
            if isinstance(base.type, VectorType):
                return Val(INT, [self.b.i(base.type.n)])
            if isinstance(base.type, MatrixType):
                return Val(INT, [self.b.i(base.type.cols)])
        raise err(e.span, f"type {base.type} has no method '{e.name}'")

    def expr_Index(self, e: A.Index):
        base = self.expr(e.base)
        elem_t, n, esize = self.index_shape(base.type, e.span)
        iv = self.index_value(e.index)
        c = self.b.const_value(iv)
        if c is not None:
            self.bounds(c, n, e.index.span)
            return Val(elem_t, base.comps[c * esize:(c + 1) * esize])
        return self.dynamic_read(base.comps, iv, esize, n, elem_t)

    def expr_Unary(self, e: A.Unary):
        v = self.expr(e.operand)
        return B.unary(self, e.op, v, e.span)

    def expr_Binary(self, e: A.Binary):
        if e.op in ("&&", "||"):
            l = self.expr(e.left)
            if l.type != BOOL:
                raise err(e.left.span, f"operands of '{e.op}' must be bool, got {l.type}")
            c = l.comps[0]
            f = self.frame
            saved = f.mask
            try:
                f.mask = self.b.and_(saved, c if e.op == "&&" else self.b.not_(c))
                r = self.expr(e.right)
            finally:
                f.mask = saved
            if r.type != BOOL:
                raise err(e.right.span, f"operands of '{e.op}' must be bool, got {r.type}")
            op = Op.AND if e.op == "&&" else Op.OR
            return Val(BOOL, [self.b.op(op, c, r.comps[0])])
        l = self.expr(e.left)
        r = self.expr(e.right)
        return B.binary(self, e.op, l, r, e.span)

    def expr_Ternary(self, e: A.Ternary):
        c = self.condition(e.cond, "condition of '?:'")
        f = self.frame
        saved = f.mask
        try:
            f.mask = self.b.and_(saved, c)
            a = self.expr(e.then)
            f.mask = self.b.and_(saved, self.b.not_(c))
            o = self.expr(e.otherwise)
        finally:
            f.mask = saved
        if a.type != o.type:
            if self.convertible(a.type, o.type):
                a = self.coerce(a, o.type, e.then.span, "branch of '?:'")
            elif self.convertible(o.type, a.type):
                o = self.coerce(o, a.type, e.otherwise.span, "branch of '?:'")
            else:
                raise err(e.span, f"the branches of '?:' have different types: {a.type} and {o.type}")
        return Val(a.type, [self.b.select(c, x, y) for x, y in zip(a.comps, o.comps)])

    def expr_Assign(self, e: A.Assign):
        lv = self.lvalue(e.target)
        v = self.expr(e.value)
        if e.op != "=":
            old = self.load(lv)
            v = B.binary(self, e.op[:-1], old, v, e.span)
            if v.type != lv.type:
                v = self.coerce(v, lv.type, e.span, f"result of '{e.op}'")
        else:
            v = self.coerce(v, lv.type, e.value.span, "assigned value")
        self.store(lv, v, e.span)
        return self.load(lv)

    def expr_IncDec(self, e: A.IncDec):
        lv = self.lvalue(e.target, f"the operand of '{e.op}'")
        old = self.load(lv)
        if element_kind(old.type) not in ("float", "int") or isinstance(old.type, (ArrayType, StructType)):
            raise err(e.span, f"'{e.op}' needs a numeric variable, got {old.type}")
        one = Val(INT, [self.b.i(1)]) if element_kind(old.type) == "int" else Val(FLOAT, [self.b.f(1.0)])
        new = B.binary(self, "+" if e.op == "++" else "-", old, one, e.span)
        self.store(lv, new, e.span)
        return new if e.prefix else old

    def expr_Call(self, e: A.Call):
        ts = e.callee
        name = ts.name
        if ts.is_array or ts.array_size is not None:
            return self.array_ctor(e)
        if name in BUILTIN_TYPES or name in self.structs or name in UNSUPPORTED_TYPES:
            t = self.resolve_type(ts)
            args = [self.expr(a) for a in e.args]
            return B.construct(self, t, args, e.span)
        if name in self.functions:
            return self.call_user(name, e)
        if name == "raymarch":
            from adelta.sema.raymarch import lower_raymarch
            return lower_raymarch(self, e)
        if name in self.builtins:
            args = [self.expr(a) for a in e.args]
            lvals = None
            if name in B.OUT_BUILTINS:
                k = B.OUT_BUILTINS[name]
                if len(e.args) > k:
                    lvals = self.lvalue(e.args[k], f"argument {k + 1} of '{name}' is an out parameter and")
            res = self.builtins[name](self, args, e.span)
            if isinstance(res, tuple):
                res, out = res
                if lvals is not None:
                    self.store(lvals, self.coerce(out, lvals.type, e.args[B.OUT_BUILTINS[name]].span,
                                                  "out argument"), e.span)
            return res
        if name in B.UNSUPPORTED_FUNCTIONS:
            raise err(e.span, f"{name}() is not supported: {B.UNSUPPORTED_FUNCTIONS[name]}")
        known = list(self.functions) + list(self.builtins)
        raise err(e.span, f"unknown function '{name}'{_did_you_mean(name, known)}")

    def array_ctor(self, e: A.Call) -> Val:
        ts = e.callee
        elem = self.resolve_type(A.TypeSpec(ts.name, span=ts.span))
        args = [self.expr(a) for a in e.args]
        n = self.const_size(ts.array_size, ts.span) if ts.array_size is not None else len(args)
        if len(args) != n:
            raise err(e.span, f"array constructor {elem}[{n}] needs {n} elements, got {len(args)}")
        comps = []
        for k, (a, ae) in enumerate(zip(args, e.args)):
            comps.extend(self.coerce(a, elem, ae.span, f"element {k} of the array constructor").comps)
        return Val(ArrayType(elem, n), comps)


RECURSION_LIMIT = 200_000


def elaborate(unit: A.TranslationUnit, pruned=frozenset(), switchable: bool = False) -> Elaborated:
    """Check ``unit`` and lower its ``mainImage`` to IR (raises AdeltaError),
    without the ``@prunable`` blocks ``pruned``; ``switchable``: every other
    such block under its run-time switch (``PRUNED_UNIFORM``).

    The elaborator recurses once per nesting level of the source (operands,
    blocks, else-if chains); Python-to-Python calls use no C stack in
    CPython 3.11+, so the recursion limit is raised for it."""
    import sys
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, RECURSION_LIMIT))
    try:
        return Elaborator(unit, frozenset(pruned), bool(switchable)).run()
    except RecursionError:
        raise err(unit.span, "the program is nested too deeply to compile") from None
    except WorkBudgetExceeded as e:
        raise err(e.span, f"the program exceeds the compile budget: lowering it builds more than "
                  f"{e.max_work} IR instructions (unrolled loop iterations and inlined calls "
                  f"included); reduce the loop trip counts or the calls") from None
    finally:
        sys.setrecursionlimit(old)
