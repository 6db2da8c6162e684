"""Lowering of expressions (a part of ``adelta.sema.lower.Elaborator``):
l-values and stores, indexing (constant and dynamic), literals, names,
fields and swizzles, operators, calls and constructors."""

from __future__ import annotations

from dataclasses import dataclass

from adelta.ir.ops import Op
from adelta.parser import ast as A
from adelta.sema import builtins as B
from adelta.sema.limits import _did_you_mean, err
from adelta.sema.types import (
    ArrayType, BOOL, BUILTIN_TYPES, FLOAT, INT, MatrixType, ScalarType, StructType,
    Type, UNSUPPORTED_TYPES, VectorType, element_kind, vec, width,
)
from adelta.sema.values import Val, Var


class ExpressionLowering:
    """The expression methods of ``Elaborator`` (``self`` is one)."""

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
