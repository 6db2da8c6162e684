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

from adelta.diagnostics import Span
from adelta.ir.ops import Op
from adelta.ir.program import SIZE_SHARES, Builder, Program, SizeShare, WorkBudgetExceeded
from adelta.ir.uniforms import SHADERTOY as SHADERTOY_UNIFORMS, TEXTURES
from adelta.params import ParamInfo, BASE_SIZES
from adelta.parser import ast as A
from adelta.sema import builtins as B
from adelta.sema.limits import (KNOWN_ANNOTATIONS, MAX_INLINED_CALLS, MAX_INSTRUCTIONS,  # noqa: F401 (re-exported)
                                MAX_ITERATIONS, MAX_TOTAL_ITERATIONS, MAX_VALUE_COMPONENTS, MAX_WORK,
                                PRUNED_UNIFORM, RECURSION_LIMIT, _did_you_mean, err)
from adelta.sema.lower_expr import ExpressionLowering
from adelta.sema.lower_stmt import StatementLowering
from adelta.sema.types import (
    ArrayType, BUILTIN_TYPES, FLOAT, INT, ScalarType, StructType, Type, UNSUPPORTED_TYPES, VOID, VectorType,
)
from adelta.sema.values import Frame, Val, Var

_GLSL_TYPES = {"float": FLOAT, "int": INT, "vec3": VectorType("float", 3), "vec4": VectorType("float", 4)}
# the Shadertoy uniforms (``adelta.ir.uniforms``): type and (leaf name, IR type) per component
UNIFORMS: dict[str, tuple[Type, list[tuple[str, str]]]] = {
    u.name: (_GLSL_TYPES[u.glsl_type], [(c, u.kind) for c in u.components]) for u in SHADERTOY_UNIFORMS}
UNSUPPORTED_NAMES = TEXTURES   # the texture uniforms (``adelta.ir.uniforms``), refused by name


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


class Elaborator(StatementLowering, ExpressionLowering):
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
        # what each loop and function cost the program: id(node) -> SizeShare
        self.shares: dict[int, SizeShare] = {}

    def account(self, kind: str, node, times: int, size_before: int, name: str = "") -> None:
        """Add one execution of a loop (``times`` iterations unrolled) or a
        call of a function to its share of the program's instructions."""
        share = self.shares.get(id(node))
        if share is None:
            share = self.shares[id(node)] = SizeShare(kind, name, node.span)
        share.times += times
        share.instructions += len(self.b.program.instrs) - size_before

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
        # The initial value and the ranges are folded to Python numbers and
        # the instructions built for them discarded: the program (and so every
        # kernel and its cache key) does not depend on them, only the
        # parameter vector and the fit's bounds do.
        scratch = self.b.mark()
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
        self.b.discard_since(scratch)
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
        # the loops and functions (run more than once) that built the most
        program.meta[SIZE_SHARES] = sorted((sh for sh in self.shares.values() if sh.times > 1),
                                           key=lambda sh: -sh.instructions)[:8]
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
        size_before = len(self.b.program.instrs)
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
            if not self.check:
                self.account("function", sig.node, 1, size_before, sig.name)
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
    elaborator = Elaborator(unit, frozenset(pruned), bool(switchable))
    try:
        return elaborator.run()
    except RecursionError:
        raise err(unit.span, "the program is nested too deeply to compile") from None
    except WorkBudgetExceeded as e:
        # the loops and calls under way were accounted as they unwound
        shares = sorted((sh for sh in elaborator.shares.values() if sh.times > 1), key=lambda sh: -sh.instructions)
        cause = (f"; most of it comes from {shares[0].describe()}: reduce its trip count"
                 if shares and shares[0].kind == "loop" else
                 f"; most of it comes from {shares[0].describe()}: call it fewer times" if shares else
                 "; reduce the loop trip counts or the calls")
        raise err(e.span, f"the program exceeds the compile budget: lowering it builds more than "
                  f"{e.max_work} IR instructions (unrolled loop iterations and inlined calls "
                  f"included){cause}") from None
    finally:
        sys.setrecursionlimit(old)
