"""The Lark custom lexer: preprocessor tokens to grammar terminals.

``parse`` hands Lark the preprocessor's ``PPToken`` list instead of text;
``AdslLexer.lex`` gives each token its terminal name.  Fixed spellings
(keywords, punctuation) are looked up in the grammar's own string
terminals, so the grammar file stays the one place that lists them.  The
rest is classified here, with the little context GLSL needs:

* a struct name becomes ``TYPE_NAME`` once ``struct NAME`` has been seen, so
  ``S s;`` is a declaration and ``S(1.0)`` a constructor (C's typedef
  problem, solved in the lexer so the grammar stays LALR(1));
* ``param`` is the ``PARAM`` keyword only at top level before a type, so old
  shaders may keep a variable called ``param``;
* ``@name`` is one ``ANNOT`` token, and a ``(`` written right after it is
  ``ANNOT_LPAR``, which keeps ``@name (x);`` apart from ``@name(x)``;
* an identifier after ``.`` is always a field name.

Each Lark token carries the ``Span`` of its preprocessor token.
"""

from __future__ import annotations

import re
from typing import Iterator

from lark import Token
from lark.lexer import Lexer, PatternStr

from adelta.diagnostics import AdeltaError, Span
from adelta.parser.preprocess import IDENT, NUMBER, OTHER, PUNCT, STRING, PPToken, int_literal_value

BASIC_TYPES = frozenset(
    "void bool int uint float".split()
    + [f"{p}vec{n}" for p in ("", "b", "i", "u") for n in (2, 3, 4)]
    + [f"mat{n}" for n in (2, 3, 4)]
    + [f"mat{n}x{m}" for n in (2, 3, 4) for m in (2, 3, 4)]
    + [f"{p}sampler{s}" for p in ("", "i", "u") for s in ("2D", "3D", "Cube", "2DArray")]
    + ["sampler2DShadow", "samplerCubeShadow", "sampler2DArrayShadow"]
)
PRECISION_QUALIFIERS = frozenset(("lowp", "mediump", "highp"))
COMPOUND_ASSIGN_OPS = frozenset(("+=", "-=", "*=", "/=", "%=", "&=", "|=", "^=", "<<=", ">>="))

_FLOAT_LITERAL = re.compile(r"(?:(?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)[fF]?", re.ASCII)

# How the terminals the lexer classifies read in an error message.
READABLE_TERMINALS = {
    "IDENT": "identifier", "TYPE_NAME": "type", "BASIC_TYPE": "type",
    "PRECISION_QUALIFIER": "precision qualifier", "FLOATCONST": "number",
    "INTCONST": "number", "BOOLCONST": "'true' or 'false'", "PARAM": "'param'",
    "ANNOT": "annotation", "ANNOT_LPAR": "'('", "COMPOUND_ASSIGN": "assignment operator", "STRINGCONST": "string",
    "$END": "end of input",
}


class SpannedToken(Token):
    """A Lark token that also knows its ``Span`` (in the original file) and
    its ``index`` in the preprocessor's token list (for error messages)."""

    __slots__ = ("span", "index")


def make_token(type_: str, tok: PPToken, index: int, span: Span | None = None) -> SpannedToken:
    span = span or tok.span
    out = SpannedToken(type_, tok.text, None, span.line, span.col, span.end_line, span.end_col, None)
    out.span = span
    out.index = index
    return out


def is_float_literal(text: str) -> bool:
    return _FLOAT_LITERAL.fullmatch(text) is not None


class AdslLexer(Lexer):
    """Reads a list of ``PPToken`` (the "text" given to ``Lark.parse``)."""

    __future_interface__ = 2  # lex(lexer_state, parser_state) with our input as lexer_state.text

    def __init__(self, lexer_conf):
        self.fixed = {t.pattern.value: t.name for t in lexer_conf.terminals
                      if isinstance(t.pattern, PatternStr)}
        self._dot, self._struct = self.fixed["."], self.fixed["struct"]

    def lex(self, lexer_state, parser_state) -> Iterator[Token]:
        return self.tokens(lexer_state.text)

    def tokens(self, pp_tokens: list[PPToken]) -> Iterator[SpannedToken]:
        fixed = self.fixed
        struct_names: set[str] = set()
        depth = 0  # of braces and parentheses, for the top-level-only `param`
        previous = ""  # terminal name of the last token
        i, n = 0, len(pp_tokens)
        while i < n:
            tok = pp_tokens[i]
            kind, text = tok.kind, tok.text
            i += 1
            if kind == IDENT:
                if previous == self._dot:
                    type_ = "IDENT"
                elif text in fixed:
                    type_ = fixed[text]
                elif text in BASIC_TYPES:
                    type_ = "BASIC_TYPE"
                elif text in PRECISION_QUALIFIERS:
                    type_ = "PRECISION_QUALIFIER"
                elif text in ("true", "false"):
                    type_ = "BOOLCONST"
                elif text in struct_names:
                    type_ = "TYPE_NAME"
                elif text == "param" and depth == 0 and i < n and self._starts_type(pp_tokens[i], struct_names):
                    type_ = "PARAM"
                else:
                    type_ = "IDENT"
                if previous == self._struct:
                    struct_names.add(text)
            elif kind == NUMBER:
                if is_float_literal(text):
                    type_ = "FLOATCONST"
                elif int_literal_value(text) is not None:
                    type_ = "INTCONST"
                else:
                    raise AdeltaError(f"invalid number '{text}'", tok.span)
            elif kind == PUNCT and text == "@":
                name = pp_tokens[i] if i < n else None
                if name is None or name.kind != IDENT or name.space_before:
                    raise AdeltaError("expected an annotation name after '@'", tok.span)
                i += 1
                span = Span(tok.span.source, tok.span.line, tok.span.col, name.span.end_line, name.span.end_col)
                yield make_token("ANNOT", name, i - 2, span=span)
                if i < n and pp_tokens[i].is_punct("(") and not pp_tokens[i].space_before:
                    yield make_token("ANNOT_LPAR", pp_tokens[i], i)
                    depth += 1
                    i += 1
                previous = "ANNOT"
                continue
            elif kind == PUNCT and text in fixed:
                type_ = fixed[text]
                if text in "({":
                    depth += 1
                elif text in ")}":
                    depth -= 1
            elif kind == STRING:
                type_ = "STRINGCONST"
            elif kind == PUNCT and text in COMPOUND_ASSIGN_OPS:
                type_ = "COMPOUND_ASSIGN"
            elif kind == OTHER and text[0] in "0123456789.":
                raise AdeltaError(f"invalid number '{text}'", tok.span)
            else:
                raise AdeltaError(f"unexpected character '{text}'", tok.span)
            previous = type_
            yield make_token(type_, tok, i - 1)

    @staticmethod
    def _starts_type(tok: PPToken, struct_names: set[str]) -> bool:
        return tok.kind == IDENT and (tok.text in BASIC_TYPES or tok.text in PRECISION_QUALIFIERS
                                      or tok.text in struct_names)
