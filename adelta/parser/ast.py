"""The .adsl abstract syntax tree: one dataclass per node kind.

The parser (``adelta.parser.parse``) builds these from the Lark tree; the
semantic checker (``adelta.sema``) annotates them and the lowering turns them
into the scalar SSA IR.  Every node carries a ``span`` pointing into the
user's original file (tokens produced by a macro expansion point at the
macro's use).  Child nodes are the dataclass fields listed in
``NODE_CHILDREN``; a test keeps that table and the classes in step.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Optional, Union

from adelta.diagnostics import Span, NO_SPAN


@dataclass(eq=False)
class Node:
    span: Span = field(default=NO_SPAN, repr=False, compare=False, kw_only=True)

    def children(self):
        """Direct child nodes in source order."""
        for name in NODE_CHILDREN.get(type(self).__name__, ()):
            value = getattr(self, name)
            if isinstance(value, Node):
                yield value
            elif isinstance(value, (list, tuple)):
                for item in value:
                    if isinstance(item, Node):
                        yield item


# ---------------------------------------------------------------- types

@dataclass(eq=False)
class TypeSpec(Node):
    """A type name as written: ``float``, ``vec3``, ``Ray`` (a struct),
    optionally an array (``float[3]``); ``array_size`` is an expression or
    ``None`` for ``float[]`` (size taken from an initialiser)."""

    name: str
    array_size: Optional["Expr"] = None
    is_array: bool = False
    precision: Optional[str] = None  # lowp/mediump/highp, ignored


@dataclass(eq=False)
class Annotation(Node):
    """``@name`` or ``@name(args)`` before a statement, function or param."""

    name: str
    args: list["Expr"] = field(default_factory=list)


# ---------------------------------------------------------------- expressions

@dataclass(eq=False)
class Expr(Node):
    pass


@dataclass(eq=False)
class FloatLit(Expr):
    value: float
    text: str = ""


@dataclass(eq=False)
class IntLit(Expr):
    value: int
    text: str = ""
    unsigned: bool = False


@dataclass(eq=False)
class BoolLit(Expr):
    value: bool


@dataclass(eq=False)
class StringLit(Expr):
    """A string; only annotation arguments take one (``@prune("ring 3")``)."""

    value: str


@dataclass(eq=False)
class Name(Expr):
    id: str


@dataclass(eq=False)
class Unary(Expr):
    """Prefix ``-``, ``+``, ``!``, ``~``."""

    op: str
    operand: Expr


@dataclass(eq=False)
class IncDec(Expr):
    """``++x``, ``--x`` (prefix=True) or ``x++``, ``x--``."""

    op: str  # '++' or '--'
    target: Expr
    prefix: bool


@dataclass(eq=False)
class Binary(Expr):
    """Infix operators: ``+ - * / % < > <= >= == != && || ^^ & | ^ << >>``."""

    op: str
    left: Expr
    right: Expr


@dataclass(eq=False)
class Assign(Expr):
    """``target op value`` with op one of ``= += -= *= /= %= &= |= ^= <<= >>=``."""

    op: str
    target: Expr
    value: Expr


@dataclass(eq=False)
class Ternary(Expr):
    cond: Expr
    then: Expr
    otherwise: Expr


@dataclass(eq=False)
class Call(Expr):
    """A function call, a constructor (``vec3(1.0)``, ``Ray(o, d)``) or an
    array constructor (``float[3](...)``, where ``callee.is_array``)."""

    callee: TypeSpec
    args: list[Expr] = field(default_factory=list)


@dataclass(eq=False)
class Index(Expr):
    base: Expr
    index: Expr


@dataclass(eq=False)
class Field(Expr):
    """Struct member or swizzle: ``p.xy``, ``ray.origin``."""

    base: Expr
    name: str


@dataclass(eq=False)
class MethodCall(Expr):
    """``a.length()`` on arrays (the only method GLSL has)."""

    base: Expr
    name: str
    args: list[Expr] = field(default_factory=list)


@dataclass(eq=False)
class Comma(Expr):
    exprs: list[Expr]


# ---------------------------------------------------------------- statements

@dataclass(eq=False)
class Stmt(Node):
    pass


@dataclass(eq=False)
class Declarator(Node):
    """One name in a declaration: ``x``, ``a[3]``, ``v = vec2(0)``."""

    name: str
    array_size: Optional[Expr] = None
    is_array: bool = False
    init: Optional[Expr] = None


@dataclass(eq=False)
class VarDecl(Stmt):
    """``[const] TYPE d1, d2 = e, ...;`` locally or at top level."""

    type: TypeSpec
    declarators: list[Declarator]
    const: bool = False
    qualifiers: list[str] = field(default_factory=list)  # e.g. 'uniform', 'highp'


@dataclass(eq=False)
class Block(Stmt):
    stmts: list[Stmt] = field(default_factory=list)


@dataclass(eq=False)
class ExprStmt(Stmt):
    expr: Expr


@dataclass(eq=False)
class EmptyStmt(Stmt):
    pass


@dataclass(eq=False)
class If(Stmt):
    cond: Expr
    then: Stmt
    otherwise: Optional[Stmt] = None


@dataclass(eq=False)
class For(Stmt):
    init: Optional[Stmt]  # VarDecl, ExprStmt or None
    cond: Optional[Expr]
    step: Optional[Expr]
    body: Stmt


@dataclass(eq=False)
class While(Stmt):
    cond: Expr
    body: Stmt


@dataclass(eq=False)
class DoWhile(Stmt):
    body: Stmt
    cond: Expr


@dataclass(eq=False)
class Break(Stmt):
    pass


@dataclass(eq=False)
class Continue(Stmt):
    pass


@dataclass(eq=False)
class Return(Stmt):
    value: Optional[Expr] = None


@dataclass(eq=False)
class Discard(Stmt):
    pass


@dataclass(eq=False)
class Switch(Stmt):
    """``switch`` is parsed so that it can be reported as unsupported."""

    subject: Expr
    body: Block


@dataclass(eq=False)
class Annotated(Stmt):
    """A statement preceded by annotations: ``@prune("ring 3") { ... }``."""

    annotations: list[Annotation]
    stmt: Stmt


# ---------------------------------------------------------------- top level

@dataclass(eq=False)
class ParamDecl(Node):
    """``param TYPE NAME = INIT [in [LO, HI]] [init in [ILO, IHI]];``
    (``TYPE NAME[N]`` for arrays); ``init_lo``/``init_hi`` bound the
    values restarts start from."""

    type: TypeSpec
    name: str
    init: Expr
    lo: Optional[Expr] = None
    hi: Optional[Expr] = None
    annotations: list[Annotation] = field(default_factory=list)
    init_lo: Optional[Expr] = None
    init_hi: Optional[Expr] = None


@dataclass(eq=False)
class StructField(Node):
    type: TypeSpec
    name: str


@dataclass(eq=False)
class StructDecl(Node):
    name: str
    fields: list[StructField]


@dataclass(eq=False)
class FuncParam(Node):
    """One formal parameter; ``qualifier`` is 'in', 'out', 'inout' or ''.
    ``const`` is recorded but has no effect."""

    type: TypeSpec
    name: str  # '' when unnamed (prototypes)
    qualifier: str = ""
    const: bool = False


@dataclass(eq=False)
class FunctionDef(Node):
    """A function definition, or a prototype when ``body`` is None."""

    return_type: TypeSpec
    name: str
    params: list[FuncParam]
    body: Optional[Block]
    annotations: list[Annotation] = field(default_factory=list)


@dataclass(eq=False)
class Unsupported(Node):
    """A construct the parser recognised but adelta does not support
    (``precision`` statements are accepted silently and do not appear).
    ``what`` names it for the diagnostic: 'uniform declarations',
    'texture sampling'..."""

    what: str


@dataclass(eq=False)
class TranslationUnit(Node):
    decls: list[Node]


# Children of each node kind, in source order: the one table visitors,
# printers and the drift test use.
NODE_CHILDREN: dict[str, tuple[str, ...]] = {
    "TypeSpec": ("array_size",),
    "Annotation": ("args",),
    "FloatLit": (),
    "IntLit": (),
    "BoolLit": (),
    "StringLit": (),
    "Name": (),
    "Unary": ("operand",),
    "IncDec": ("target",),
    "Binary": ("left", "right"),
    "Assign": ("target", "value"),
    "Ternary": ("cond", "then", "otherwise"),
    "Call": ("callee", "args"),
    "Index": ("base", "index"),
    "Field": ("base",),
    "MethodCall": ("base", "args"),
    "Comma": ("exprs",),
    "Declarator": ("array_size", "init"),
    "VarDecl": ("type", "declarators"),
    "Block": ("stmts",),
    "ExprStmt": ("expr",),
    "EmptyStmt": (),
    "If": ("cond", "then", "otherwise"),
    "For": ("init", "cond", "step", "body"),
    "While": ("cond", "body"),
    "DoWhile": ("body", "cond"),
    "Break": (),
    "Continue": (),
    "Return": ("value",),
    "Discard": (),
    "Switch": ("subject", "body"),
    "Annotated": ("annotations", "stmt"),
    "ParamDecl": ("annotations", "type", "init", "lo", "hi", "init_lo", "init_hi"),
    "StructField": ("type",),
    "StructDecl": ("fields",),
    "FuncParam": ("type",),
    "FunctionDef": ("annotations", "return_type", "params", "body"),
    "Unsupported": (),
    "TranslationUnit": ("decls",),
}


def node_classes() -> dict[str, type]:
    """Every concrete node class by name (for the drift test)."""
    out = {}
    for name, obj in globals().items():
        if isinstance(obj, type) and issubclass(obj, Node) and obj not in (Node, Expr, Stmt):
            out[name] = obj
    return out


def node_fields(cls: type) -> list[str]:
    return [f.name for f in fields(cls) if f.name != "span"]


class Visitor:
    """Dispatch on class name: ``visit_Binary`` etc., falling back to
    ``generic_visit`` which visits the children."""

    def __init__(self):
        self._cache: dict[type, object] = {}

    def visit(self, node: Node):
        method = self._cache.get(type(node))
        if method is None:
            method = getattr(self, "visit_" + type(node).__name__, self.generic_visit)
            self._cache[type(node)] = method
        return method(node)

    def generic_visit(self, node: Node):
        for child in node.children():
            self.visit(child)


def walk(node: Node):
    """Yield ``node`` and every descendant, depth first, in source order."""
    stack = [node]
    while stack:
        n = stack.pop()
        yield n
        stack.extend(reversed(list(n.children())))


Expression = Union[FloatLit, IntLit, BoolLit, StringLit, Name, Unary, IncDec, Binary, Assign,
                   Ternary, Call, Index, Field, MethodCall, Comma]
