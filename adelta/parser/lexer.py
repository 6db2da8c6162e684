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
  shaders may keep a variable called ``param``; likewise ``init`` is the
  ``INIT`` keyword only at top level before ``in`` (a parameter's
  ``init in [LO, HI]`` clause), an identifier everywhere else;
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
    "INTCONST": "number", "BOOLCONST": "'true' or 'false'", "PARAM": "'param'", "INIT": "'init in'",
    "ANNOT": "annotation", "ANNOT_LPAR": "'('", "COMPOUND_ASSIGN": "assignment operator", "STRINGCONST": "string",
    "$END": "end of input",
}


def _describe_char(text: str) -> str:
    """A character as a message can show it: visible ones quoted, others
    by code point and Unicode name."""
    import unicodedata
    if text.isprintable() and not text.isspace() and unicodedata.category(text[:1]) not in ("Cf",):
        return f"'{text}'"
    ch = text[:1]
    name = unicodedata.name(ch, "")
    return f"U+{ord(ch):04X}" + (f" ({name})" if name else " (a control character)")


# Struct types adelta predefines (the ray-marching primitive's result).
PREDEFINED_STRUCTS = ("RaymarchHit",)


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
        # spelling -> terminal name, for every quoted string in the grammar
        self.fixed = {t.pattern.value: t.name for t in lexer_conf.terminals
                      if isinstance(t.pattern, PatternStr)}
        self._dot, self._struct = self.fixed["."], self.fixed["struct"]

    def lex(self, lexer_state, parser_state) -> Iterator[Token]:
        return self.tokens(lexer_state.text)

    def tokens(self, pp_tokens: list[PPToken]) -> Iterator[SpannedToken]:
        struct_names: set[str] = set(PREDEFINED_STRUCTS)
        depth = 0  # of braces and parentheses, for the top-level-only `param`
        previous = ""  # terminal name of the last token
        i, n = 0, len(pp_tokens)
        while i < n:
            tok = pp_tokens[i]
            following = pp_tokens[i + 1] if i + 1 < n else None
            if tok.is_punct("@"):
                if following is None or following.kind != IDENT or following.space_before:
                    raise AdeltaError("expected an annotation name after '@'", tok.span)
                yield make_token("ANNOT", following, i, span=_join(tok.span, following.span))
                i += 2
                if i < n and pp_tokens[i].is_punct("(") and not pp_tokens[i].space_before:
                    yield make_token("ANNOT_LPAR", pp_tokens[i], i)
                    depth += 1
                    i += 1
                previous = "ANNOT"
                continue
            if tok.kind == IDENT:
                type_ = self._identifier_type(tok.text, previous, following, struct_names, depth)
                if previous == self._struct:
                    struct_names.add(tok.text)
            else:
                type_ = self._other_type(tok)
                if tok.text in ("(", "{"):
                    depth += 1
                elif tok.text in (")", "}"):
                    depth -= 1
            previous = type_
            yield make_token(type_, tok, i)
            i += 1

    def _identifier_type(self, text: str, previous: str, following: PPToken | None,
                         struct_names: set[str], depth: int) -> str:
        if previous == self._dot:
            return "IDENT"  # a field or swizzle name, whatever its spelling
        if previous == self._struct:
            return "IDENT"  # a struct being declared (it may redefine a predefined one)
        if text in self.fixed:
            return self.fixed[text]
        if text in BASIC_TYPES:
            return "BASIC_TYPE"
        if text in PRECISION_QUALIFIERS:
            return "PRECISION_QUALIFIER"
        if text in ("true", "false"):
            return "BOOLCONST"
        if text in struct_names:
            return "TYPE_NAME"
        if text == "param" and depth == 0 and following is not None and following.kind == IDENT \
                and (following.text in BASIC_TYPES or following.text in PRECISION_QUALIFIERS
                     or following.text in struct_names):
            return "PARAM"
        if text == "init" and depth == 0 and following is not None and following.kind == IDENT \
                and following.text == "in":
            return "INIT"
        return "IDENT"

    def _other_type(self, tok: PPToken) -> str:
        """The terminal of a number, string or punctuator; errors for the rest."""
        kind, text = tok.kind, tok.text
        if kind == NUMBER:
            if is_float_literal(text):
                return "FLOATCONST"
            if int_literal_value(text) is not None:
                return "INTCONST"
            raise AdeltaError(f"invalid number '{text}'", tok.span)
        if kind == STRING:
            return "STRINGCONST"
        if kind == PUNCT and text in self.fixed:
            return self.fixed[text]
        if kind == PUNCT and text in COMPOUND_ASSIGN_OPS:
            return "COMPOUND_ASSIGN"
        if kind == OTHER and text[0] in "0123456789.":
            raise AdeltaError(f"invalid number '{text}'", tok.span)
        raise AdeltaError(f"unexpected character {_describe_char(text)}", tok.span)


def _join(first: Span, last: Span) -> Span:
    return Span(first.source, first.line, first.col, last.end_line, last.end_col)
