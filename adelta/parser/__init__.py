"""The .adsl front end: source text to ``ast.TranslationUnit``.

``parse`` runs the preprocessor (``preprocess.py``), feeds its tokens to an
LALR parser built once from ``grammar/adsl.lark`` with a custom lexer
(``lexer.py``) and builds the AST while parsing (``builder.py``).  Every
problem is an ``AdeltaError`` located in the user's file; a syntax error
names the offending token and what was expected in the grammar's own
spelling (``';'``, ``identifier``), never Lark's terminal names.
``parse_file`` adds the checks on the file itself (``FileError``).
"""

from __future__ import annotations

import functools
from pathlib import Path

from lark import Lark, Tree
from lark.exceptions import LarkError, UnexpectedToken
from lark.lexer import PatternStr

from adelta.diagnostics import AdeltaError, Diagnostic, FileError, SourceFile, Span
from adelta.parser import ast
from adelta.parser.builder import AstBuilder
from adelta.parser.lexer import READABLE_TERMINALS, AdslLexer
from adelta.parser.preprocess import PPToken, has_code, preprocess

__all__ = ["parse", "parse_file", "GRAMMAR_PATH"]

GRAMMAR_PATH = Path(__file__).resolve().parents[2] / "grammar" / "adsl.lark"


@functools.cache
def _parser() -> Lark:
    """The LALR parser, built on first use (a fraction of a second) and reused."""
    return Lark(GRAMMAR_PATH.read_text(encoding="utf-8"), parser="lalr", strict=True,
                lexer=AdslLexer, transformer=AstBuilder(), keep_all_tokens=True,
                maybe_placeholders=True)


def parse(text: str, path: str = "<input>") -> ast.TranslationUnit:
    """Parse .adsl source text; ``path`` is the name diagnostics show."""
    source = SourceFile(str(path), text)
    tokens = preprocess(source)
    parser = _parser()
    try:
        unit = parser.parse(tokens)
    except UnexpectedToken as err:
        raise _syntax_error(err, tokens, source, parser) from None
    except LarkError as err:  # not expected from an LALR parse over a token list
        where = tokens[-1].span if tokens else Span(source, 1, 1)
        raise AdeltaError(f"syntax error ({type(err).__name__})", where) from None
    if not unit.decls:
        unit.span = Span(source, 1, 1, 1, 1)
    return unit


def parse_file(path) -> ast.TranslationUnit:
    """Read and parse one .adsl (or plain Shadertoy .glsl) file."""
    name = str(path)
    file = Path(path)
    if not file.exists():
        raise FileError(name, "no such file")
    if file.is_dir():
        raise FileError(name, "is a directory, not a shader file")
    try:
        data = file.read_bytes()
    except OSError as err:
        raise FileError(name, f"cannot read the file: {err.strerror or err}") from None
    if b"\0" in data:
        raise FileError(name, "not a text file (it contains NUL bytes)")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise FileError(name, f"not valid UTF-8 (byte 0x{data[err.start]:02x} on line {line})") from None
    if not has_code(SourceFile(name, text)):
        raise FileError(name, "file is empty")
    return parse(text, name)


# ------------------------------------------------------------------ syntax errors

# Order in which expected tokens are listed.
_LISTING_ORDER = ["';'", "')'", "']'", "'}'", "','", "'='", "'('", "'{'", "identifier", "type"]


def _readable_names(parser: Lark) -> dict[str, str]:
    names = dict(READABLE_TERMINALS)
    for term in parser.terminals:
        if isinstance(term.pattern, PatternStr):
            names[term.name] = f"'{term.pattern.value}'"
    return names


def _describe(token, names: dict[str, str]) -> str:
    if token.type == "IDENT":
        return f"identifier '{token.value}'"
    if token.type in ("FLOATCONST", "INTCONST"):
        return f"number '{token.value}'"
    if token.type == "ANNOT":
        return f"annotation '@{token.value}'"
    if token.type == "STRINGCONST":
        return f"string {token.value} (strings are only allowed as annotation arguments)"
    return f"'{token.value}'"


def _or_list(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]


def _syntax_error(err: UnexpectedToken, tokens: list[PPToken], source: SourceFile,
                  parser: Lark) -> AdeltaError:
    names = _readable_names(parser)
    # `accepts` replays the parser on every terminal; `expected` is the LALR
    # state's merged lookahead set and may name tokens that cannot follow here.
    acceptable = err.accepts if err.interactive_parser is not None else err.expected
    expected = {names.get(t, t.lower()) for t in acceptable}
    listed = sorted(expected, key=lambda n: (_LISTING_ORDER.index(n) if n in _LISTING_ORDER
                                            else len(_LISTING_ORDER), n))
    after_expression = "'*'" in expected  # only an operator can come next
    wants_expression = "number" in expected and "';'" not in expected

    if err.token.type == "$END":
        return _end_of_input_error(tokens, source, expected)
    span = getattr(err.token, "span", None) or Span(source, err.token.line, err.token.column)
    unknown_type = _unknown_type(err, tokens, expected)
    if unknown_type is not None:
        return AdeltaError(f"unknown type '{unknown_type.value}'", unknown_type.span)
    if "';'" in expected and after_expression:
        message = "expected ';' after expression"
    elif "';'" in expected and "'='" in expected and "','" in expected:
        message = "expected ';' after declaration"
    elif "')'" in expected and after_expression:
        message = "expected ')'"
    elif "']'" in expected and after_expression:
        message = "expected ']'"
    elif "':'" in expected and after_expression:
        message = "expected ':'"
    else:
        message = f"unexpected {_describe(err.token, names)}"
        if err.token.type == "STRINGCONST":
            pass
        elif wants_expression:
            message += " (expected an expression)"
        elif len(listed) <= 4:
            message += f" (expected {_or_list(listed)})"
    return AdeltaError(message, span)


def _unknown_type(err: UnexpectedToken, tokens: list[PPToken], expected: set[str]):
    """The identifier used as a type in ``Name name``, if that is the error."""
    if err.token.type != "IDENT":
        return None
    stack = err.interactive_parser.parser_state.value_stack if err.interactive_parser else []
    if len(stack) >= 2 and getattr(stack[-1], "type", None) == "IDENT" and _starts_statement(stack):
        return stack[-1]  # `S s` inside a function: S was read as a variable
    index = getattr(err.token, "index", None)
    following = tokens[index + 1] if index is not None and index + 1 < len(tokens) else None
    if "type" in expected and "identifier" not in expected and following is not None \
            and following.kind == "ident":
        return err.token  # `S s` at top level
    return None


def _starts_statement(stack) -> bool:
    """Whether the top of the parser's value stack begins a statement."""
    before = stack[-2]
    if isinstance(before, (ast.Stmt, ast.Annotation)):
        return True
    if isinstance(before, Tree):  # Lark's helper node collecting a `statement*` list
        return str(before.data).startswith(("__block_", "__switch_body_"))
    text = getattr(before, "value", None)
    if text == "(":
        return len(stack) >= 3 and getattr(stack[-3], "value", None) == "for"
    return isinstance(before, str) and text in ("{", "}", ";", ")", "else", "do")


def _end_of_input_error(tokens: list[PPToken], source: SourceFile, expected: set[str]) -> AdeltaError:
    if tokens:
        last = tokens[-1].span
        span = Span(source, last.end_line, last.end_col, last.end_line, last.end_col + 1)
    else:
        span = Span(source, 1, 1)
    notes = []
    if "'}'" in expected:
        message = "unexpected end of input (missing '}'?)"
        opened = _unclosed_brace(tokens)
        if opened is not None:
            notes.append(f"the '{{' at {opened.line}:{opened.col} is not closed")
    elif "';'" in expected:
        message = "unexpected end of input (missing ';'?)"
    elif "')'" in expected:
        message = "unexpected end of input (missing ')'?)"
    else:
        message = "unexpected end of input"
    return AdeltaError(Diagnostic(span, message, notes=notes))


def _unclosed_brace(tokens: list[PPToken]):
    """The span of the innermost '{' left open at the end of the file."""
    open_braces = []
    for tok in tokens:
        if tok.is_punct("{"):
            open_braces.append(tok.span)
        elif tok.is_punct("}") and open_braces:
            open_braces.pop()
    return open_braces[-1] if open_braces else None
