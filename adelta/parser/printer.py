"""AST back to .adsl source, and structural comparison of ASTs.

``to_source`` is a visitor returning strings (in the style of pycparser's
``CGenerator``): one precedence table decides where parentheses are
needed, so ``parse(to_source(tree))`` gives back a tree that ``ast_equal``
finds equal to ``tree``.  Literals keep their original spelling.  Macros are
gone by the time an AST exists, so the output is the expanded program.
``ast.Unsupported`` nodes print as comments (they have no source to give back).
"""

from __future__ import annotations

import math

from adelta.parser import ast

INDENT = "    "

# Binding strength of each expression form, loosest first (GLSL ES 3.00).
COMMA, ASSIGN, TERNARY = 1, 2, 3
BINARY_PRECEDENCE = {
    "||": 4, "^^": 5, "&&": 6, "|": 7, "^": 8, "&": 9,
    "==": 10, "!=": 10, "<": 11, ">": 11, "<=": 11, ">=": 11,
    "<<": 12, ">>": 12, "+": 13, "-": 13, "*": 14, "/": 14, "%": 14,
}
PREFIX, POSTFIX, PRIMARY = 15, 16, 17


def precedence(expr: ast.Expr) -> int:
    if isinstance(expr, ast.Comma):
        return COMMA
    if isinstance(expr, ast.Assign):
        return ASSIGN
    if isinstance(expr, ast.Ternary):
        return TERNARY
    if isinstance(expr, ast.Binary):
        return BINARY_PRECEDENCE[expr.op]
    if isinstance(expr, ast.Unary) or (isinstance(expr, ast.IncDec) and expr.prefix):
        return PREFIX
    if isinstance(expr, (ast.FloatLit, ast.IntLit)) and expr.value < 0:
        return PREFIX  # a synthesised negative literal prints with its sign
    if isinstance(expr, (ast.IncDec, ast.Index, ast.Field, ast.MethodCall, ast.Call)):
        return POSTFIX
    return PRIMARY


def to_source(node: ast.Node) -> str:
    """The .adsl text of ``node`` (a whole unit, a statement or an expression)."""
    return SourcePrinter().visit(node)


class SourcePrinter(ast.Visitor):
    def __init__(self):
        super().__init__()
        self.depth = 0

    def generic_visit(self, node):
        raise TypeError(f"cannot print {type(node).__name__}")

    # -------------------------------------------------------------- expressions

    def expr(self, node: ast.Expr, min_precedence: int) -> str:
        text = self.visit(node)
        return f"({text})" if precedence(node) < min_precedence else text

    def visit_FloatLit(self, node):
        if node.text:
            return node.text
        if not math.isfinite(node.value):
            raise ValueError(f"cannot print the float {node.value} as GLSL")
        text = repr(float(node.value))
        return text if any(c in text for c in ".en") else text + ".0"

    def visit_IntLit(self, node):
        if node.text:
            return node.text
        return str(node.value) + ("u" if node.unsigned else "")

    def visit_BoolLit(self, node):
        return "true" if node.value else "false"

    def visit_StringLit(self, node):
        return '"' + node.value.replace("\\", "\\\\").replace('"', '\\"') + '"'

    def visit_Name(self, node):
        return node.id

    def visit_Unary(self, node):
        operand = self.expr(node.operand, PREFIX)
        if operand[:1] == node.op and node.op in "+-":
            operand = " " + operand  # `- -x`, not the decrement `--x`
        return node.op + operand

    def visit_IncDec(self, node):
        if node.prefix:
            return node.op + self.expr(node.target, PREFIX)
        return self.postfix_base(node.target) + node.op

    def visit_Binary(self, node):
        level = BINARY_PRECEDENCE[node.op]
        return f"{self.expr(node.left, level)} {node.op} {self.expr(node.right, level + 1)}"

    def visit_Assign(self, node):
        return f"{self.expr(node.target, PREFIX)} {node.op} {self.expr(node.value, ASSIGN)}"

    def visit_Ternary(self, node):
        return (f"{self.expr(node.cond, TERNARY + 1)} ? {self.expr(node.then, ASSIGN)}"
                f" : {self.expr(node.otherwise, ASSIGN)}")

    def visit_Call(self, node):
        return f"{self.type_name(node.callee)}({self.arguments(node.args)})"

    def visit_Index(self, node):
        return f"{self.postfix_base(node.base)}[{self.visit(node.index)}]"

    def visit_Field(self, node):
        return f"{self.postfix_base(node.base)}.{node.name}"

    def visit_MethodCall(self, node):
        return f"{self.postfix_base(node.base)}.{node.name}({self.arguments(node.args)})"

    def visit_Comma(self, node):
        return ", ".join(self.expr(e, ASSIGN) for e in node.exprs)

    def postfix_base(self, base: ast.Expr) -> str:
        if isinstance(base, (ast.FloatLit, ast.IntLit)):
            return f"({self.visit(base)})"  # `1.x` would read as one number
        return self.expr(base, POSTFIX)

    def arguments(self, args: list[ast.Expr]) -> str:
        return ", ".join(self.expr(a, ASSIGN) for a in args)

    # -------------------------------------------------------------- types and declarations

    def type_name(self, spec: ast.TypeSpec, with_precision: bool = True) -> str:
        text = spec.name
        if with_precision and spec.precision:
            text = f"{spec.precision} {text}"
        if spec.is_array:
            text += self.dimension(spec.array_size)
        return text

    def dimension(self, size) -> str:
        return "[]" if size is None else f"[{self.expr(size, TERNARY)}]"

    def typed_name(self, spec: ast.TypeSpec, name: str) -> str:
        """``float a[3]`` for an array type with a name."""
        base = ast.TypeSpec(spec.name, precision=spec.precision)
        text = self.type_name(base)
        if name:
            text += " " + name
        if spec.is_array:
            text += self.dimension(spec.array_size)
        return text

    def visit_TypeSpec(self, node):
        return self.type_name(node)

    def visit_Declarator(self, node):
        text = node.name
        if node.is_array:
            text += self.dimension(node.array_size)
        if node.init is not None:
            text += " = " + self.expr(node.init, ASSIGN)
        return text

    def visit_VarDecl(self, node):
        words = list(node.qualifiers)
        if node.const and "const" not in words:
            words.insert(0, "const")
        type_text = self.type_name(node.type, with_precision=node.type.precision not in words)
        declarators = ", ".join(self.visit(d) for d in node.declarators)
        return " ".join(words + [type_text, declarators]) + ";"

    def visit_Annotation(self, node):
        if not node.args:
            return "@" + node.name
        return f"@{node.name}({self.arguments(node.args)})"

    def visit_ParamDecl(self, node):
        text = f"param {self.typed_name(node.type, node.name)} = {self.expr(node.init, ASSIGN)}"
        if node.lo is not None:
            text += f" in [{self.expr(node.lo, ASSIGN)}, {self.expr(node.hi, ASSIGN)}]"
        if node.init_lo is not None:
            text += f" init in [{self.expr(node.init_lo, ASSIGN)}, {self.expr(node.init_hi, ASSIGN)}]"
        return self.annotations_before(node.annotations) + text + ";"

    def visit_StructField(self, node):
        return self.typed_name(node.type, node.name) + ";"

    def visit_StructDecl(self, node):
        lines = [f"struct {node.name} {{"]
        lines += [INDENT * (self.depth + 1) + self.visit(f) for f in node.fields]
        return "\n".join(lines) + "\n" + INDENT * self.depth + "};"

    def visit_FuncParam(self, node):
        words = (["const"] if node.const else []) + ([node.qualifier] if node.qualifier else [])
        return " ".join(words + [self.typed_name(node.type, node.name)])

    def visit_FunctionDef(self, node):
        params = ", ".join(self.visit(p) for p in node.params)
        head = f"{self.type_name(node.return_type)} {node.name}({params})"
        body = ";" if node.body is None else " " + self.visit(node.body)
        return self.annotations_before(node.annotations) + head + body

    def annotations_before(self, annotations) -> str:
        return "".join(self.visit(a) + "\n" for a in annotations)

    def visit_Unsupported(self, node):
        return f"/* unsupported: {node.what} */"

    def visit_TranslationUnit(self, node):
        return "\n\n".join(self.visit(d) for d in node.decls) + "\n"

    # -------------------------------------------------------------- statements

    def body(self, stmt: ast.Stmt) -> str:
        """A statement after ``if (...)``/``for (...)``, starting after the header."""
        if isinstance(stmt, ast.Block):
            return " " + self.visit(stmt)
        self.depth += 1
        text = self.visit(stmt)
        self.depth -= 1
        return "\n" + INDENT * (self.depth + 1) + text

    def visit_Block(self, node):
        if not node.stmts:
            return "{}"
        self.depth += 1
        lines = [INDENT * self.depth + self.visit(s) for s in node.stmts]
        self.depth -= 1
        return "{\n" + "".join(line + "\n" for line in lines) + INDENT * self.depth + "}"

    def visit_ExprStmt(self, node):
        return self.visit(node.expr) + ";"

    def visit_EmptyStmt(self, node):
        return ";"

    def visit_If(self, node):
        then = node.then
        if node.otherwise is not None and _ends_in_open_if(then):
            then = ast.Block([then])  # keep the else with this if
        text = f"if ({self.visit(node.cond)})" + self.body(then)
        if node.otherwise is None:
            return text
        text += ("\n" + INDENT * self.depth) if not isinstance(then, ast.Block) else " "
        if isinstance(node.otherwise, ast.If):
            return text + "else " + self.visit(node.otherwise)
        return text + "else" + self.body(node.otherwise)

    def visit_For(self, node):
        init = self.visit(node.init) if node.init is not None else ";"
        cond = " " + self.visit(node.cond) if node.cond is not None else ""
        step = " " + self.visit(node.step) if node.step is not None else ""
        return f"for ({init}{cond};{step})" + self.body(node.body)

    def visit_While(self, node):
        return f"while ({self.visit(node.cond)})" + self.body(node.body)

    def visit_DoWhile(self, node):
        body = self.body(node.body)
        gap = " " if isinstance(node.body, ast.Block) else "\n" + INDENT * self.depth
        return f"do{body}{gap}while ({self.visit(node.cond)});"

    def visit_Break(self, node):
        return "break;"

    def visit_Continue(self, node):
        return "continue;"

    def visit_Discard(self, node):
        return "discard;"

    def visit_Return(self, node):
        return "return;" if node.value is None else f"return {self.visit(node.value)};"

    def visit_Switch(self, node):
        return f"switch ({self.visit(node.subject)}) {self.visit(node.body)}"

    def visit_Annotated(self, node):
        head = " ".join(self.visit(a) for a in node.annotations)
        return head + "\n" + INDENT * self.depth + self.visit(node.stmt)


def _ends_in_open_if(stmt: ast.Stmt) -> bool:
    """Whether an ``else`` written after ``stmt`` would attach inside it."""
    if isinstance(stmt, ast.If):
        return stmt.otherwise is None or _ends_in_open_if(stmt.otherwise)
    if isinstance(stmt, (ast.For, ast.While)):
        return _ends_in_open_if(stmt.body)
    if isinstance(stmt, ast.Annotated):
        return _ends_in_open_if(stmt.stmt)
    return False


# ------------------------------------------------------------------ comparison

def ast_equal(a, b) -> bool:
    """Same node kinds, attributes and children, spans ignored."""
    if isinstance(a, ast.Node) or isinstance(b, ast.Node):
        if type(a) is not type(b):
            return False
        return all(ast_equal(getattr(a, name), getattr(b, name)) for name in ast.node_fields(type(a)))
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return (isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) and len(a) == len(b)
                and all(ast_equal(x, y) for x, y in zip(a, b)))
    return a == b
