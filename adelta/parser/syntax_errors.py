"""Syntax error messages: a Lark ``UnexpectedToken`` to one located diagnostic.

The message names the offending token and, when few tokens could follow,
what was expected, in the grammar's own spelling (``';'``, ``identifier``)
and never in Lark's terminal names.  A few common mistakes get their own
wording: a missing ``;`` (located just after the token it should follow,
when the next token is on a later line) or ``)``, an undeclared struct used
as a type, ``init`` without ``in`` after a parameter, end of input inside
a block (with a note pointing at the unclosed ``{``).
"""

from __future__ import annotations

from lark import Lark, Tree
from lark.exceptions import UnexpectedToken
from lark.lexer import PatternStr

from adelta.diagnostics import AdeltaError, Diagnostic, SourceFile, Span
from adelta.parser import ast
from adelta.parser.lexer import READABLE_TERMINALS
from adelta.parser.preprocess import IDENT, PPToken

# Order in which expected tokens are listed.
_LISTING_ORDER = ["';'", "')'", "']'", "'}'", "','", "'='", "'('", "'{'", "identifier", "type"]
_MAX_LISTED = 4
# Clauses that may come before a ';' but are rarely what is missing: a
# parameter's range already given, ``param float r = 0.5 in [0, 1]`` then a
# new line still reads "expected ';'" (the ``init in`` clause is optional).
_OPTIONAL_CLAUSES = frozenset({"'init in'"})


def syntax_error(err: UnexpectedToken, tokens: list[PPToken], source: SourceFile,
                 parser: Lark) -> AdeltaError:
    names = _readable_names(parser)
    # `accepts` replays the parser on every terminal; `expected` is the LALR
    # state's merged lookahead set and may name tokens that cannot follow here.
    acceptable = err.accepts if err.interactive_parser is not None else err.expected
    expected = {names.get(t, t.lower()) for t in acceptable}
    if err.token.type == "$END":
        return _end_of_input_error(tokens, source, expected)

    unknown_type = _unknown_type(err, tokens, expected)
    if unknown_type is not None:
        return AdeltaError(f"unknown type '{unknown_type.value}'", unknown_type.span)
    span = getattr(err.token, "span", None) or Span(source, err.token.line, err.token.column)
    after_expression = "'*'" in expected  # only an operator can come next
    if "';'" in expected and after_expression:
        message = "expected ';' after expression"
    elif {"';'", "'='", "','"} <= expected:
        message = "expected ';' after declaration"
    elif after_expression and (closer := next((c for c in ("')'", "']'", "':'") if c in expected), None)):
        message = f"expected {closer}"
    elif "'init in'" in expected and err.token.type == "IDENT" and err.token.value == "init":
        message = "expected 'in' after 'init' (a restart interval reads 'init in [LO, HI]')"
    elif expected - _OPTIONAL_CLAUSES == {"';'"}:
        message = f"expected ';' before {_describe(err.token)}"
    else:
        message = f"unexpected {_describe(err.token)}"
        if err.token.type != "STRINGCONST":
            message += _expectation(expected)
    if message.startswith("expected ';'"):
        span = _after_previous_token(err, tokens, source, span)
    return AdeltaError(message, span)


def _after_previous_token(err: UnexpectedToken, tokens: list[PPToken], source: SourceFile, span: Span) -> Span:
    """Where a missing ';' goes: just after the token before the offending
    one, when that token ends on an earlier line (the ';' is missing at the
    end of that line, not at the start of the next statement)."""
    index = getattr(err.token, "index", None)
    if not index or index > len(tokens):
        return span
    prev = tokens[index - 1].span
    if prev.end_line >= span.line:
        return span
    return Span(source, prev.end_line, prev.end_col, prev.end_line, prev.end_col + 1)


def _readable_names(parser: Lark) -> dict[str, str]:
    names = dict(READABLE_TERMINALS)
    for term in parser.terminals:
        if isinstance(term.pattern, PatternStr):
            names[term.name] = f"'{term.pattern.value}'"
    return names


def _describe(token) -> str:
    if token.type == "IDENT":
        return f"identifier '{token.value}'"
    if token.type in ("FLOATCONST", "INTCONST"):
        return f"number '{token.value}'"
    if token.type == "ANNOT":
        return f"annotation '@{token.value}'"
    if token.type == "STRINGCONST":
        return f"string {token.value} (strings are only allowed as annotation arguments)"
    return f"'{token.value}'"


def _expectation(expected: set[str]) -> str:
    """`` (expected X or Y)`` when that is short enough to help, else ''."""
    if "number" in expected and "';'" not in expected:
        return " (expected an expression)"
    if len(expected) > _MAX_LISTED:
        return ""
    listed = sorted(expected, key=lambda n: (_LISTING_ORDER.index(n) if n in _LISTING_ORDER
                                            else len(_LISTING_ORDER), n))
    text = listed[0] if len(listed) == 1 else ", ".join(listed[:-1]) + " or " + listed[-1]
    return f" (expected {text})"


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
            and following.kind == IDENT:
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
    missing = next((c for c in ("'}'", "';'", "')'") if c in expected), None)
    message = "unexpected end of input" + (f" (missing {missing}?)" if missing else "")
    if missing == "'}'" and (opened := _unclosed_brace(tokens)) is not None:
        notes.append(f"the '{{' at {opened.line}:{opened.col} is not closed")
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
