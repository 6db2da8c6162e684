"""The .adsl front end: source text to ``ast.TranslationUnit``.

``parse`` runs the preprocessor (``preprocess.py``), feeds its tokens to an
LALR parser built once from ``grammar/adsl.lark`` with a custom lexer
(``lexer.py``) and builds the AST while parsing (``builder.py``).  Every
problem is an ``AdeltaError`` located in the user's file; syntax errors are
worded by ``syntax_errors.py``.  ``parse_file`` adds the checks on the file
itself (``FileError``).
"""

from __future__ import annotations

import functools
from pathlib import Path

from lark import Lark
from lark.exceptions import LarkError, UnexpectedToken

from adelta.diagnostics import AdeltaError, FileError, SourceFile, Span
from adelta.parser import ast
from adelta.parser.builder import AstBuilder
from adelta.parser.lexer import AdslLexer
from adelta.parser.preprocess import has_code, preprocess
from adelta.parser.syntax_errors import syntax_error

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
        raise syntax_error(err, tokens, source, parser) from None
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
