"""The GLSL preprocessor: source text to a list of positioned tokens.

Works on tokens, not text, so that every token keeps the line and column
it has in the user's file: ``tokenize`` turns the text into ``PPToken`` s
(comments and line continuations become whitespace, tabs and UTF-8 inside
comments are fine), and ``preprocess`` runs the directives and expands the
macros.  A token produced by a macro expansion takes the span of the
macro's use (``NAME`` or ``NAME(args)``), so diagnostics and the AST point
at text the user wrote.

Supported: ``#define`` (object-like and function-like, arguments expanded
before substitution, no re-expansion of a macro inside its own expansion),
``#undef``, ``#if #ifdef #ifndef #elif #else #endif`` with integer constant
expressions (``defined X``, ``defined(X)``, C operators), the predefined
macros Shadertoy and GLSL ES 3.00 provide (``HW_PERFORMANCE``, ``GL_ES``,
``__VERSION__``, ``GL_FRAGMENT_PRECISION_HIGH``, ``__LINE__``, ``__FILE__``).
``#version #extension #pragma #line`` are accepted and ignored; ``#include``,
``#error``, and ``#``/``##`` inside macro bodies (which GLSL does not have)
are located errors.  As GLSL ES requires, an identifier left in an ``#if``
expression after macro expansion is an error rather than 0.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Iterator, Optional

from adelta.diagnostics import AdeltaError, SourceFile, Span

IDENT = "ident"
NUMBER = "number"
PUNCT = "punct"
STRING = "string"  # "text": only annotations take one
OTHER = "other"  # a character or malformed number; an error if it reaches the parser
NEWLINE = "newline"

PREDEFINED = {"HW_PERFORMANCE": "1", "GL_ES": "1", "__VERSION__": "300",
              "GL_FRAGMENT_PRECISION_HIGH": "1"}
_DYNAMIC = ("__LINE__", "__FILE__")


class PPToken:
    """One token with its span in the original file.

    ``space_before`` says whether whitespace or a comment preceded it (it
    tells ``#define F(x)`` from ``#define F (x)``); ``hide`` holds the macros
    whose expansion produced it and that must not expand again."""

    __slots__ = ("kind", "text", "span", "space_before", "hide")

    def __init__(self, kind: str, text: str, span: Span, space_before: bool = True,
                 hide: frozenset = frozenset()):
        self.kind = kind
        self.text = text
        self.span = span
        self.space_before = space_before
        self.hide = hide

    def moved(self, span: Span, hide: frozenset) -> "PPToken":
        return PPToken(self.kind, self.text, span, self.space_before, hide)

    def is_punct(self, text: str) -> bool:
        return self.kind == PUNCT and self.text == text

    def __repr__(self) -> str:
        return f"PPToken({self.kind}, {self.text!r}, {self.span.line}:{self.span.col})"


# ------------------------------------------------------------------ tokenizer

_SCAN = re.compile(r"""
    (?P<newline>\n)
  | (?P<space>(?:[ \t\f\v]|\\\n)+)
  | (?P<line_comment>//(?:[^\n\\]|\\\n?)*)
  | (?P<block_comment>/\*)
  | (?P<number>\.?\d(?:[eE][+-]|[\w.])*)
  | (?P<ident>[A-Za-z_]\w*)
  | (?P<string>"(?:[^"\\\n]|\\.)*")
  | (?P<punct><<=|>>=|\+\+|--|<<|>>|<=|>=|==|!=|&&|\|\||\^\^|[-+*/%&|^]=|\#\#
              |[\#()\[\]{}.,;:?+\-*/%<>!~=&|^@])
  | (?P<other>.)
""", re.VERBOSE | re.ASCII | re.DOTALL)

_TOKEN_KINDS = {"number": NUMBER, "ident": IDENT, "string": STRING, "punct": PUNCT, "other": OTHER}


def normalize_newlines(text: str) -> str:
    """``\\r\\n`` and ``\\r`` to ``\\n``; lines and columns do not change."""
    return text.replace("\r\n", "\n").replace("\r", "\n")


def tokenize(source: SourceFile) -> list[PPToken]:
    """All tokens of ``source`` with NEWLINE tokens at the ends of logical
    lines.  Raises ``AdeltaError`` for an unterminated block comment."""
    text = normalize_newlines(source.text)
    tokens: list[PPToken] = []
    line, line_start, pos, space = 1, 0, 0, True
    match = _SCAN.match
    while pos < len(text):
        m = match(text, pos)
        kind = m.lastgroup
        end = m.end()
        if kind == "block_comment":
            close = text.find("*/", end)
            if close < 0:
                span = Span(source, line, pos - line_start + 1, line, pos - line_start + 3)
                raise AdeltaError("unterminated comment ('/*' without '*/')", span)
            end = close + 2
        if kind in _TOKEN_KINDS:
            col = pos - line_start + 1
            span = Span(source, line, col, line, col + end - pos)
            tokens.append(PPToken(_TOKEN_KINDS[kind], m.group(), span, space))
            space = False
        else:
            if kind == "newline":
                col = pos - line_start + 1
                tokens.append(PPToken(NEWLINE, "\n", Span(source, line, col, line, col + 1)))
            space = True
            newlines = text.count("\n", pos, end)
            if newlines:
                line += newlines
                line_start = text.rfind("\n", pos, end) + 1
        pos = end
    return tokens


def has_code(source: SourceFile) -> bool:
    """Whether the file holds anything besides whitespace and comments."""
    return any(tok.kind != NEWLINE for tok in tokenize(source))


# ------------------------------------------------------------------ macros

@dataclass
class Macro:
    name: str
    params: Optional[list[str]]  # None for an object-like macro
    body: list[PPToken]


@dataclass
class _Conditional:
    """One open ``#if`` group."""

    span: Span
    parent_active: bool
    active: bool  # is the current branch being kept
    taken: bool  # has some branch of this group been kept
    seen_else: bool = False


class _Reader:
    """A token stream with push-back, for rescanning expansions."""

    def __init__(self, tokens):
        self._tokens = iter(tokens)
        self._pushed: list[PPToken] = []  # reversed: the next token is last

    def next(self) -> Optional[PPToken]:
        if self._pushed:
            return self._pushed.pop()
        return next(self._tokens, None)

    def push_front(self, tokens: list[PPToken]) -> None:
        self._pushed.extend(reversed(tokens))


def _error(span: Span, message: str) -> AdeltaError:
    return AdeltaError(message, span)


def _join(first: Span, last: Span) -> Span:
    return Span(first.source, first.line, first.col, last.end_line, last.end_col)


class Preprocessor:
    """Runs the directives of one file and expands its macros."""

    def __init__(self, source: SourceFile):
        self.source = source
        self.macros: dict[str, Macro] = {}
        self._conditionals: list[_Conditional] = []
        for name, value in PREDEFINED.items():
            self._define_text(name, value)

    def _define_text(self, name: str, value: str) -> None:
        span = Span(self.source, 0, 0)
        self.macros[name] = Macro(name, None, [PPToken(NUMBER, value, span)])

    def run(self) -> list[PPToken]:
        out: list[PPToken] = []
        self._expand(_Reader(self._text_tokens(tokenize(self.source))), out)
        return out

    # -------------------------------------------------------------- lines

    @property
    def _active(self) -> bool:
        return not self._conditionals or self._conditionals[-1].active

    def _text_tokens(self, tokens: list[PPToken]) -> Iterator[PPToken]:
        """The tokens of the kept non-directive lines, running each
        directive as the expansion reaches it."""
        line: list[PPToken] = []
        for tok in tokens:
            if tok.kind != NEWLINE:
                line.append(tok)
                continue
            if line:
                yield from self._line(line)
                line = []
        if line:
            yield from self._line(line)
        if self._conditionals:
            raise _error(self._conditionals[-1].span, "unterminated conditional directive (missing #endif)")

    def _line(self, line: list[PPToken]) -> list[PPToken]:
        if line[0].is_punct("#"):
            self._directive(line)
            return []
        return line if self._active else []

    # -------------------------------------------------------------- directives

    def _directive(self, line: list[PPToken]) -> None:
        if len(line) == 1:
            return  # the null directive
        name_tok, args = line[1], line[2:]
        name = name_tok.text
        span = _join(line[0].span, name_tok.span)
        if name in ("if", "ifdef", "ifndef", "elif", "else", "endif"):
            self._conditional(name, span, args)
            return
        if not self._active:
            return
        if name == "define":
            self._define(span, args)
        elif name == "undef":
            self.macros.pop(self._macro_name(span, args, "#undef"), None)
        elif name in ("version", "extension", "pragma", "line"):
            pass
        elif name == "include":
            raise _error(span, "#include is not supported (paste the file in)")
        elif name == "error":
            message = " ".join(tok.text for tok in args)
            raise _error(span, f"#error {message}".rstrip())
        else:
            raise _error(span, f"unknown preprocessor directive '#{name}'")

    def _macro_name(self, span: Span, args: list[PPToken], directive: str) -> str:
        if not args or args[0].kind != IDENT:
            where = args[0].span if args else span
            raise _error(where, f"{directive} needs a macro name")
        return args[0].text

    def _define(self, span: Span, args: list[PPToken]) -> None:
        name = self._macro_name(span, args, "#define")
        if name == "defined":
            raise _error(args[0].span, "'defined' cannot be a macro name")
        rest = args[1:]
        params = None
        if rest and rest[0].is_punct("(") and not rest[0].space_before:
            params, rest = self._macro_params(rest)
        for tok in rest:
            if tok.is_punct("#") or tok.is_punct("##"):
                raise _error(tok.span, f"'{tok.text}' in a macro is not supported (GLSL has no stringizing or token pasting)")
        self.macros[name] = Macro(name, params, rest)

    def _macro_params(self, tokens: list[PPToken]) -> tuple[list[str], list[PPToken]]:
        """Parse ``(a, b)`` at the start of ``tokens``; return the names and the body."""
        params: list[str] = []
        i = 1
        if i < len(tokens) and tokens[i].is_punct(")"):
            return params, tokens[i + 1:]
        while True:
            if i >= len(tokens) or tokens[i].kind != IDENT:
                where = tokens[i].span if i < len(tokens) else tokens[i - 1].span
                raise _error(where, "expected a parameter name in the macro parameter list")
            if tokens[i].text in params:
                raise _error(tokens[i].span, f"duplicate macro parameter '{tokens[i].text}'")
            params.append(tokens[i].text)
            i += 1
            if i < len(tokens) and tokens[i].is_punct(")"):
                return params, tokens[i + 1:]
            if i >= len(tokens) or not tokens[i].is_punct(","):
                where = tokens[i].span if i < len(tokens) else tokens[i - 1].span
                raise _error(where, "expected ',' or ')' in the macro parameter list")
            i += 1

    def _conditional(self, name: str, span: Span, args: list[PPToken]) -> None:
        stack = self._conditionals
        if name in ("if", "ifdef", "ifndef"):
            parent = self._active
            value = False
            if parent:
                if name == "if":
                    value = self._condition(span, args)
                else:
                    defined = self._macro_name(span, args, f"#{name}") in self.macros
                    value = defined if name == "ifdef" else not defined
            stack.append(_Conditional(span, parent, parent and value, value))
            return
        if not stack:
            raise _error(span, f"#{name} without #if")
        top = stack[-1]
        if name == "endif":
            stack.pop()
        elif top.seen_else:
            raise _error(span, f"#{name} after #else")
        elif name == "else":
            top.seen_else = True
            top.active = top.parent_active and not top.taken
            top.taken = True
        else:  # elif
            value = False
            if top.parent_active and not top.taken:
                value = self._condition(span, args)
            top.active = top.parent_active and not top.taken and value
            top.taken = top.taken or value

    def _condition(self, span: Span, args: list[PPToken]) -> bool:
        if not args:
            raise _error(span, "#if needs an expression")
        tokens = self._replace_defined(args)
        expanded: list[PPToken] = []
        self._expand(_Reader(tokens), expanded)
        return _ConditionParser(expanded, span).parse() != 0

    def _replace_defined(self, tokens: list[PPToken]) -> list[PPToken]:
        """``defined X`` and ``defined(X)`` to 1 or 0, before expansion."""
        out = []
        i = 0
        while i < len(tokens):
            tok = tokens[i]
            if tok.kind == IDENT and tok.text == "defined":
                parens = i + 1 < len(tokens) and tokens[i + 1].is_punct("(")
                j = i + 2 if parens else i + 1
                if j >= len(tokens) or tokens[j].kind != IDENT:
                    raise _error(tok.span, "expected a macro name after 'defined'")
                last = j
                if parens:
                    last = j + 1
                    if last >= len(tokens) or not tokens[last].is_punct(")"):
                        raise _error(tokens[j].span, "expected ')' after 'defined(NAME'")
                value = "1" if tokens[j].text in self.macros else "0"
                out.append(PPToken(NUMBER, value, _join(tok.span, tokens[last].span)))
                i = last + 1
            else:
                out.append(tok)
                i += 1
        return out

    # -------------------------------------------------------------- expansion

    def _expand(self, reader: _Reader, out: list[PPToken]) -> None:
        macros = self.macros
        while (tok := reader.next()) is not None:
            if tok.kind == IDENT and tok.text not in tok.hide:
                if tok.text in macros:
                    replacement = self._expand_use(tok, macros[tok.text], reader)
                    if replacement is not None:
                        reader.push_front(replacement)
                        continue
                elif tok.text in _DYNAMIC:
                    value = str(tok.span.line) if tok.text == "__LINE__" else "0"
                    tok = PPToken(NUMBER, value, tok.span, tok.space_before, tok.hide)
            out.append(tok)

    def _expand_use(self, tok: PPToken, macro: Macro, reader: _Reader) -> Optional[list[PPToken]]:
        """The tokens replacing one use of ``macro``, or None when a
        function-like macro's name is not followed by ``(``."""
        hide = tok.hide | {macro.name}
        if macro.params is None:
            self._count_expansion(len(macro.body), tok.span)
            body = [t.moved(tok.span, hide) for t in macro.body]
            if body:
                body[0].space_before = tok.space_before
            return body
        following = reader.next()
        if following is None or not following.is_punct("("):
            if following is not None:
                reader.push_front([following])
            return None
        args, close = self._collect_args(tok, reader)
        if macro.params == [] and args == [[]]:
            args = []
        if len(args) != len(macro.params):
            raise _error(_join(tok.span, close.span),
                         f"macro '{macro.name}' takes {len(macro.params)} argument(s), {len(args)} given")
        use = _join(tok.span, close.span)
        self._count_expansion(len(macro.body) + sum(len(a) for a in args), use)
        expanded_args = {}
        for name, arg in zip(macro.params, args):
            expanded: list[PPToken] = []
            self._expand(_Reader(arg), expanded)
            expanded_args[name] = expanded
        result = []
        for body_tok in macro.body:
            if body_tok.kind == IDENT and body_tok.text in expanded_args:
                result.extend(t.moved(use, t.hide | hide) for t in expanded_args[body_tok.text])
            else:
                result.append(body_tok.moved(use, hide))
        return result

    def _count_expansion(self, n: int, span: Span) -> None:
        self.expanded_tokens = getattr(self, "expanded_tokens", 0) + n
        if self.expanded_tokens > MAX_EXPANDED_TOKENS:
            raise _error(span, f"macro expansion produces more than {MAX_EXPANDED_TOKENS} tokens "
                         f"(a macro that uses another twice, nested, doubles each time)")

    def _collect_args(self, name_tok: PPToken, reader: _Reader) -> tuple[list[list[PPToken]], PPToken]:
        """Read the arguments up to the matching ``)``; return them and the ``)``."""
        args: list[list[PPToken]] = [[]]
        depth = 1
        while True:
            tok = reader.next()
            if tok is None:
                raise _error(name_tok.span, f"unterminated argument list of macro '{name_tok.text}'")
            if tok.kind == PUNCT:
                if tok.text == "(":
                    depth += 1
                elif tok.text == ")":
                    depth -= 1
                    if depth == 0:
                        return args, tok
                elif tok.text == "," and depth == 1:
                    args.append([])
                    continue
            args[-1].append(tok)


def preprocess(source: SourceFile) -> list[PPToken]:
    """The tokens the parser sees: directives run, macros expanded."""
    return Preprocessor(source).run()


# ------------------------------------------------------------------ #if expressions

MAX_EXPANDED_TOKENS = 200_000
TOO_LARGE = 1 << 64  # the value given to integer literals of over 40 digits


def int_literal_value(text: str) -> Optional[int]:
    """The value of a GLSL integer literal (decimal, ``0x`` hex, ``0`` octal,
    optional ``u``), or None when ``text`` is not one.  Literals of over 40
    digits get ``TOO_LARGE`` (every use reports them as out of range)."""
    digits = text[:-1] if text[-1:] in ("u", "U") else text
    if len(digits) > 40 and re.fullmatch(r"(0[xX])?[0-9a-fA-F]+", digits, re.ASCII):
        return TOO_LARGE
    if re.fullmatch(r"0[xX][0-9a-fA-F]+", digits, re.ASCII):
        return int(digits, 16)
    if re.fullmatch(r"0[0-7]*", digits, re.ASCII):
        return int(digits, 8)
    if re.fullmatch(r"[1-9][0-9]*", digits, re.ASCII):
        return int(digits)
    return None


# Binary operators by precedence level, loosest first.
_BINARY_LEVELS = [("||",), ("&&",), ("|",), ("^",), ("&",), ("==", "!="),
                  ("<", ">", "<=", ">="), ("<<", ">>"), ("+", "-"), ("*", "/", "%")]


def _c_divide(a: int, b: int, op: str) -> int:
    quotient = abs(a) // abs(b) * (1 if (a < 0) == (b < 0) else -1)
    return quotient if op == "/" else a - b * quotient


def _wrap64(v: int) -> int:
    """#if arithmetic is on 64-bit integers (C's intmax_t), wrapping."""
    return (v + (1 << 63)) % (1 << 64) - (1 << 63)


def _apply(op: str, a: int, b: int, span: Span) -> int:
    return _wrap64(_apply_exact(op, a, b, span))


def _apply_exact(op: str, a: int, b: int, span: Span) -> int:
    if op in ("/", "%"):
        if b == 0:
            raise _error(span, "division by zero in #if")
        return _c_divide(a, b, op)
    if op in ("<<", ">>") and not 0 <= b < 64:
        raise _error(span, f"shift count {b} is out of range [0, 63] in #if")
    return {
        "||": lambda: int(bool(a) or bool(b)), "&&": lambda: int(bool(a) and bool(b)),
        "|": lambda: a | b, "^": lambda: a ^ b, "&": lambda: a & b,
        "==": lambda: int(a == b), "!=": lambda: int(a != b),
        "<": lambda: int(a < b), ">": lambda: int(a > b),
        "<=": lambda: int(a <= b), ">=": lambda: int(a >= b),
        "<<": lambda: a << b, ">>": lambda: a >> b,
        "+": lambda: a + b, "-": lambda: a - b, "*": lambda: a * b,
    }[op]()


class _ConditionParser:
    """Evaluates the integer constant expression of ``#if``/``#elif``."""

    def __init__(self, tokens: list[PPToken], directive: Span):
        self.tokens = tokens
        self.pos = 0
        self.directive = directive

    def parse(self) -> int:
        value = self._ternary()
        if self.pos < len(self.tokens):
            tok = self.tokens[self.pos]
            raise _error(tok.span, f"unexpected '{tok.text}' in #if expression")
        return value

    def _peek(self) -> Optional[PPToken]:
        return self.tokens[self.pos] if self.pos < len(self.tokens) else None

    def _accept(self, *ops: str) -> Optional[PPToken]:
        tok = self._peek()
        if tok is not None and tok.kind == PUNCT and tok.text in ops:
            self.pos += 1
            return tok
        return None

    def _ternary(self) -> int:
        cond = self._binary(0)
        if self._accept("?"):
            then = self._ternary()
            if not self._accept(":"):
                raise _error(self._where(), "expected ':' in #if expression")
            otherwise = self._ternary()
            return then if cond else otherwise
        return cond

    def _binary(self, level: int) -> int:
        if level == len(_BINARY_LEVELS):
            return self._unary()
        value = self._binary(level + 1)
        while (op := self._accept(*_BINARY_LEVELS[level])) is not None:
            value = _apply(op.text, value, self._binary(level + 1), op.span)
        return value

    def _unary(self) -> int:
        op = self._accept("+", "-", "!", "~")
        if op is not None:
            value = self._unary()
            return {"+": value, "-": -value, "!": int(not value), "~": ~value}[op.text]
        if self._accept("("):
            value = self._ternary()
            if not self._accept(")"):
                raise _error(self._where(), "expected ')' in #if expression")
            return value
        tok = self._peek()
        if tok is None:
            raise _error(self._where(), "unexpected end of #if expression")
        self.pos += 1
        if tok.kind == NUMBER and (value := int_literal_value(tok.text)) is not None:
            if value >= TOO_LARGE:
                raise _error(tok.span, "integer literal too large in #if (at most 64 bits)")
            return _wrap64(value)
        if tok.kind == IDENT:
            raise _error(tok.span, f"'{tok.text}' is not defined (in #if, only macros and integers are allowed)")
        raise _error(tok.span, f"unexpected '{tok.text}' in #if expression")

    def _where(self) -> Span:
        tok = self._peek()
        if tok is not None:
            return tok.span
        return self.tokens[-1].span if self.tokens else self.directive
