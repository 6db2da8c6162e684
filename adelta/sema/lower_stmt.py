"""Lowering of statements (a part of ``adelta.sema.lower.Elaborator``):
blocks, declarations, ``if``, loops (unrolled under predicates), ``break``,
``continue``, ``return``, ``discard``, annotations (``@prunable``,
``@animate``)."""

from __future__ import annotations

from adelta.diagnostics import AdeltaError
from adelta.ir.ops import Op
from adelta.parser import ast as A
from adelta.sema.limits import KNOWN_ANNOTATIONS, MAX_ITERATIONS, MAX_TOTAL_ITERATIONS, PRUNED_UNIFORM, err
from adelta.sema.types import BOOL, INT, VOID
from adelta.sema.values import Frame, LoopState, Var


class StatementLowering:
    """The statement methods of ``Elaborator`` (``self`` is one)."""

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
        size_before, done = len(self.b.program.instrs), 0
        try:
            iterations = MAX_ITERATIONS if not self.check else 1
            for it in range(iterations + 1):
                done = it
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
            if not self.check:
                self.account("loop", s, done, size_before)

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
