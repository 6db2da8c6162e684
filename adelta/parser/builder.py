"""Grammar rules to AST nodes: the callbacks Lark runs while it parses.

``AstBuilder`` is given to Lark as its (inline) transformer, so the LALR
parser builds ``adelta.parser.ast`` nodes directly, without a parse tree in
between.  Each method is named after a rule or alias of
``adsl.lark`` and receives all the rule's children, punctuation
included (the grammar is loaded with ``keep_all_tokens``), so that a node's
span runs from its first token to its last.  A parenthesised expression's
span includes its parentheses.

The callbacks only build nodes.  The few errors raised here are about
shape, not meaning (a storage qualifier on a local variable, an array of
arrays); type checking is ``adelta.sema``'s.
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass
from typing import Optional

from lark import Token

from adelta.diagnostics import AdeltaError, Span
from adelta.parser import ast
from adelta.parser.lexer import PRECISION_QUALIFIERS
from adelta.parser.preprocess import int_literal_value

# Qualifiers meaningful only on globals of a real GLSL program; a top-level
# declaration using one becomes an ``ast.Unsupported`` named after the
# first of them in this order (`flat in vec3 n;` is an "in declaration").
STORAGE_QUALIFIERS = ("uniform", "in", "out", "inout", "varying", "attribute",
                      "centroid", "flat", "smooth", "invariant")
PRECISIONS = PRECISION_QUALIFIERS


# ------------------------------------------------------------------ helpers

@dataclass
class _Qualifiers:
    words: list[str]
    spans: list[Span]
    span: Span

    def first_not_in(self, allowed: frozenset) -> Optional[int]:
        """Index of the first word not in ``allowed``."""
        for i, word in enumerate(self.words):
            if word not in allowed:
                return i
        return None

    def precision(self) -> Optional[str]:
        return next((w for w in self.words if w in PRECISIONS), None)


@dataclass
class _Layout:
    span: Span


@dataclass
class _ArraySuffix:
    size: Optional[ast.Expr]
    span: Span


@dataclass
class _Header:
    return_type: ast.TypeSpec
    name: str
    params: list[ast.FuncParam]
    span: Span


@dataclass
class _Range:
    lo: ast.Expr
    hi: ast.Expr
    span: Span


@dataclass
class _FieldDeclarator:
    name: str
    suffix: Optional[_ArraySuffix]
    span: Span


@dataclass
class _Members:
    fields: list[ast.StructField]
    span: Span


@dataclass
class _Many:
    """Several nodes from one construct (``struct S {...} s;``)."""

    nodes: list[ast.Node]
    span: Span


@dataclass
class _Dropped:
    """A construct that leaves no node (``precision highp float;``)."""

    span: Span


def span_of(children) -> Span:
    """From the start of the first child to the end of the last one."""
    items = [c for c in children if c is not None]
    first, last = items[0].span, items[-1].span
    return Span(first.source, first.line, first.col, last.end_line, last.end_col)


def _join(first: Span, last: Span) -> Span:
    return Span(first.source, first.line, first.col, last.end_line, last.end_col)


def _bounds(children, what: str) -> _Range:
    """The two bounds of ``in [LO, HI]`` / ``init in [LO, HI]``; any other
    count is an error located at the brackets."""
    bounds = _nodes(children, ast.Expr)
    if len(bounds) != 2:
        opening = next(c for c in children if isinstance(c, Token) and c.value == "[")
        closing = [c for c in children if isinstance(c, Token) and c.value == "]"][-1]
        raise AdeltaError(f"{what} takes two bounds, got {len(bounds)}", _join(opening.span, closing.span))
    return _Range(bounds[0], bounds[1], span_of(children))


def _nodes(children, cls=ast.Node) -> list:
    return [c for c in children if isinstance(c, cls)]


def _statements(children) -> list[ast.Stmt]:
    out = []
    for child in children:
        if isinstance(child, _Many):
            out.extend(child.nodes)
        elif isinstance(child, ast.Node):
            out.append(child)
    return out


def _statement(child) -> ast.Stmt:
    """A single statement (an ``if`` branch, a loop body)."""
    if isinstance(child, _Dropped):
        return ast.EmptyStmt(span=child.span)
    if isinstance(child, _Many):
        return ast.Block(child.nodes, span=child.span)
    return child


def _with_array(type_spec: ast.TypeSpec, suffix: Optional[_ArraySuffix]) -> ast.TypeSpec:
    """``type_spec`` with the dimension written after a name (``float a[3]``)."""
    if suffix is None:
        return type_spec
    if type_spec.is_array:
        raise AdeltaError("arrays of arrays are not supported", suffix.span)
    out = copy.copy(type_spec)
    out.array_size, out.is_array = suffix.size, True
    return out


def _reject_qualifiers(quals: Optional[_Qualifiers], allowed: frozenset, where: str) -> None:
    if quals is not None and (i := quals.first_not_in(allowed)) is not None:
        raise AdeltaError(f"'{quals.words[i]}' is not allowed on {where}", quals.spans[i])


def _unsupported(quals: _Qualifiers, span: Span) -> Optional[ast.Unsupported]:
    """The Unsupported node for a global using storage or layout qualifiers."""
    if "layout" in quals.words:
        return ast.Unsupported("layout qualifiers", span=span)
    for word in STORAGE_QUALIFIERS:
        if word in quals.words:
            return ast.Unsupported(f"{word} declarations", span=span)
    return None


def _string_lit(tok) -> ast.StringLit:
    value = re.sub(r"\\(.)", r"\1", tok.value[1:-1])
    return ast.StringLit(value, span=tok.span)


# ------------------------------------------------------------------ callbacks

class AstBuilder:
    """Lark callbacks, one per rule or alias of the grammar."""

    # -------------------------------------------------------------- top level

    def translation_unit(self, children):
        decls = _statements(children)
        span = span_of(children) if decls else ast.NO_SPAN
        return ast.TranslationUnit(decls, span=span)

    def empty_external(self, children):
        return _Dropped(span_of(children))

    def annotated_external(self, children):
        decl = children[-1]
        decl.annotations = _nodes(children, ast.Annotation)
        decl.span = span_of(children)
        return decl

    def annotation(self, children):
        name = children[0]
        args = [_string_lit(c) if isinstance(c, Token) and c.type == "STRINGCONST" else c
                for c in children[2:-1] if not isinstance(c, Token) or c.type == "STRINGCONST"]
        return ast.Annotation(name.value, args, span=span_of(children))

    def precision_decl(self, children):
        return _Dropped(span_of(children))

    # -------------------------------------------------------------- types and qualifiers

    def qualifiers(self, children):
        words = ["layout" if isinstance(c, _Layout) else c.value for c in children]
        return _Qualifiers(words, [c.span for c in children], span_of(children))

    def layout(self, children):
        return _Layout(span_of(children))

    def type_spec(self, children):
        name, suffix = children
        type_spec = ast.TypeSpec(name.value, span=name.span)
        if suffix is not None:
            type_spec.array_size, type_spec.is_array = suffix.size, True
            type_spec.span = span_of(children)
        return type_spec

    def array_suffix(self, children):
        if children[3] is not None:
            raise AdeltaError("arrays of arrays are not supported", children[3].span)
        return _ArraySuffix(children[1], span_of(children))

    # -------------------------------------------------------------- declarations

    def global_decl(self, children):
        quals = children[0]
        if quals is not None and (node := _unsupported(quals, span_of(children))) is not None:
            return node
        return self._var_decl(children)

    def qualifiers_only_decl(self, children):
        quals = children[0]
        node = _unsupported(quals, span_of(children))
        if node is None:
            raise AdeltaError("declaration declares nothing", span_of(children))
        return node

    def decl_stmt(self, children):
        _reject_qualifiers(children[0], frozenset({"const"}) | PRECISIONS, "a local variable")
        return self._var_decl(children)

    def _var_decl(self, children):
        quals, type_spec = children[0], children[1]
        words = quals.words if quals is not None else []
        if quals is not None:
            type_spec.precision = quals.precision()
        return ast.VarDecl(type_spec, _nodes(children[2:], ast.Declarator),
                           const="const" in words, qualifiers=list(words), span=span_of(children))

    def declarator(self, children):
        name, suffix, _, init = children
        size = suffix.size if suffix is not None else None
        return ast.Declarator(name.value, size, suffix is not None, init, span=span_of(children))

    def function_header(self, children):
        quals, return_type, name = children[0], children[1], children[2]
        _reject_qualifiers(quals, PRECISIONS, "a function's return type")
        if quals is not None:
            return_type.precision = quals.precision()
        params = _nodes(children[3:], ast.FuncParam)
        if len(params) == 1 and params[0].type.name == "void" and not params[0].name \
                and not params[0].type.is_array and not params[0].qualifier:
            params = []  # f(void)
        return _Header(return_type, name.value, params, span_of(children))

    def function_def(self, children):
        header, body = children
        return ast.FunctionDef(header.return_type, header.name, header.params, body,
                               span=span_of(children))

    def prototype(self, children):
        header = children[0]
        return ast.FunctionDef(header.return_type, header.name, header.params, None,
                               span=span_of(children))

    def func_param(self, children):
        quals, type_spec, name, suffix = children
        _reject_qualifiers(quals, frozenset({"const", "in", "out", "inout"}) | PRECISIONS,
                           "a function parameter")
        qualifier, const = "", False
        if quals is not None:
            type_spec.precision = quals.precision()
            const = "const" in quals.words
            directions = [(w, s) for w, s in zip(quals.words, quals.spans) if w in ("in", "out", "inout")]
            if len(directions) > 1:
                raise AdeltaError("a parameter takes at most one of 'in', 'out', 'inout'", directions[1][1])
            if directions:
                qualifier = directions[0][0]
        return ast.FuncParam(_with_array(type_spec, suffix), name.value if name is not None else "",
                             qualifier, const, span=span_of(children))

    def param_decl(self, children):
        _, precision, type_spec, name, suffix, _, init, range_, init_range, _ = children
        if precision is not None:
            type_spec.precision = precision.value
        lo, hi = (range_.lo, range_.hi) if range_ is not None else (None, None)
        ilo, ihi = (init_range.lo, init_range.hi) if init_range is not None else (None, None)
        return ast.ParamDecl(_with_array(type_spec, suffix), name.value, init, lo, hi,
                             init_lo=ilo, init_hi=ihi, span=span_of(children))

    def param_range(self, children):
        return _bounds(children, "a parameter's range 'in [LO, HI]'")

    def param_init_range(self, children):
        return _bounds(children, "a parameter's restart interval 'init in [LO, HI]'")

    def struct_decl(self, children):
        name = children[1]
        fields = [f for members in children if isinstance(members, _Members) for f in members.fields]
        span = span_of(children)
        struct = ast.StructDecl(name.value, fields, span=span)
        declarators = _nodes(children, ast.Declarator)
        if not declarators:
            return struct
        var = ast.VarDecl(ast.TypeSpec(name.value, span=name.span), declarators, span=span)
        return _Many([struct, var], span)

    def struct_member(self, children):
        quals, type_spec = children[0], children[1]
        _reject_qualifiers(quals, PRECISIONS, "a struct member")
        if quals is not None:
            type_spec.precision = quals.precision()
        fields = []
        for i, decl in enumerate(c for c in children[2:] if isinstance(c, _FieldDeclarator)):
            field_type = _with_array(copy.copy(type_spec), decl.suffix)
            span = _join(children[0].span if quals is not None else type_spec.span, decl.span) \
                if i == 0 else decl.span
            fields.append(ast.StructField(field_type, decl.name, span=span))
        return _Members(fields, span_of(children))

    def field_declarator(self, children):
        name, suffix = children
        return _FieldDeclarator(name.value, suffix, span_of(children))

    def interface_block(self, children):
        return _unsupported(children[0], span_of(children)) or \
            ast.Unsupported("interface blocks", span=span_of(children))

    # -------------------------------------------------------------- statements

    def block(self, children):
        return ast.Block(_statements(children), span=span_of(children))

    def switch_body(self, children):
        return ast.Block(_statements(children), span=span_of(children))

    def case_label(self, children):
        # Switch is rejected by sema as a whole; its labels leave no trace.
        return ast.EmptyStmt(span=span_of(children))

    def if_stmt(self, children):
        otherwise = _statement(children[6]) if len(children) > 5 else None
        return ast.If(children[2], _statement(children[4]), otherwise, span=span_of(children))

    def for_stmt(self, children):
        _, _, init, cond, _, step, _, body = children
        return ast.For(init, cond, step, _statement(body), span=span_of(children))

    def for_init(self, children):
        first = children[0]
        if isinstance(first, ast.VarDecl):
            return first
        if isinstance(first, ast.Expr):
            return ast.ExprStmt(first, span=span_of(children))
        return None

    def while_stmt(self, children):
        return ast.While(children[2], _statement(children[4]), span=span_of(children))

    def do_while(self, children):
        return ast.DoWhile(_statement(children[1]), children[4], span=span_of(children))

    def annotated(self, children):
        annotation, stmt = children[0], _statement(children[1])
        if isinstance(stmt, ast.Annotated):
            return ast.Annotated([annotation] + stmt.annotations, stmt.stmt, span=span_of(children))
        return ast.Annotated([annotation], stmt, span=span_of(children))

    def expr_stmt(self, children):
        return ast.ExprStmt(children[0], span=span_of(children))

    def empty_stmt(self, children):
        return ast.EmptyStmt(span=span_of(children))

    def break_stmt(self, children):
        return ast.Break(span=span_of(children))

    def continue_stmt(self, children):
        return ast.Continue(span=span_of(children))

    def discard_stmt(self, children):
        return ast.Discard(span=span_of(children))

    def return_stmt(self, children):
        return ast.Return(children[1], span=span_of(children))

    def switch_stmt(self, children):
        return ast.Switch(children[2], children[4], span=span_of(children))

    # -------------------------------------------------------------- expressions

    def comma(self, children):
        return ast.Comma(_nodes(children, ast.Expr), span=span_of(children))

    def assign(self, children):
        target, op, value = children
        return ast.Assign(op.value, target, value, span=span_of(children))

    def ternary(self, children):
        cond, _, then, _, otherwise = children
        return ast.Ternary(cond, then, otherwise, span=span_of(children))

    def binary(self, children):
        left, op, right = children
        return ast.Binary(op.value, left, right, span=span_of(children))

    def prefix_incdec(self, children):
        op, target = children
        return ast.IncDec(op.value, target, True, span=span_of(children))

    def postfix_incdec(self, children):
        target, op = children
        return ast.IncDec(op.value, target, False, span=span_of(children))

    def unary_op(self, children):
        op, operand = children
        return ast.Unary(op.value, operand, span=span_of(children))

    def index(self, children):
        return ast.Index(children[0], children[2], span=span_of(children))

    def field(self, children):
        return ast.Field(children[0], children[2].value, span=span_of(children))

    def method_call(self, children):
        return ast.MethodCall(children[0], children[2].value, _nodes(children[3:], ast.Expr),
                              span=span_of(children))

    def call(self, children):
        callee = children[0]
        if isinstance(callee, Token):
            callee = ast.TypeSpec(callee.value, span=callee.span)
        return ast.Call(callee, _nodes(children[1:], ast.Expr), span=span_of(children))

    def paren(self, children):
        inner = children[1]
        inner.span = span_of(children)
        return inner

    def name(self, children):
        tok = children[0]
        return ast.Name(tok.value, span=tok.span)

    def float_lit(self, children):
        tok = children[0]
        return ast.FloatLit(float(tok.value.rstrip("fF")), tok.value, span=tok.span)

    def int_lit(self, children):
        tok = children[0]
        return ast.IntLit(int_literal_value(tok.value), tok.value, tok.value[-1] in "uU", span=tok.span)

    def bool_lit(self, children):
        tok = children[0]
        return ast.BoolLit(tok.value == "true", span=tok.span)
