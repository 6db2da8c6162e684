"""The .adsl front end: source text to ``ast.TranslationUnit``.

``parse`` runs the preprocessor (``preprocess.py``), feeds its tokens to an
LALR parser made once per process from ``adsl.lark`` (beside this module,
shipped in the package as package data) with a custom
lexer (``lexer.py``) and builds the AST while parsing (``builder.py``).
Every problem is an ``AdeltaError`` located in the user's file; syntax
errors are worded by ``syntax_errors.py``.  ``parse_file`` adds the checks on
the file itself (``FileError``).

Analysing the grammar into LALR tables takes about a second, so the tables
are kept in the user cache (``adelta.cache``: ``~/.cache/adelta/parser/``)
through Lark's own grammar cache and loaded from there in a few tens of
milliseconds.  The file's name carries a hash of the grammar text, the
parser options and the Lark and Python versions, so a changed grammar or
upgraded Lark never meets stale tables.  Lark checks the hash stored in the
file and rebuilds (and rewrites) a file that does not match or does not
unpickle, so one cut short by a crash or read while another process writes
it costs a rebuild, never a wrong parser.  An unwritable cache only costs
the build.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
from pathlib import Path

import lark
from lark import Lark
from lark.exceptions import LarkError, UnexpectedToken

from adelta.cache import writable_cache_dir
from adelta.diagnostics import AdeltaError, FileError, SourceFile, Span
from adelta.parser import ast
from adelta.parser.builder import AstBuilder
from adelta.parser.lexer import AdslLexer
from adelta.parser.preprocess import has_code, preprocess

__all__ = ["parse", "parse_file", "GRAMMAR_PATH"]

# package data (setup.cfg [options.package_data]): found the same way in a
# checkout, an editable install and a regular one
GRAMMAR_PATH = Path(__file__).resolve().parent / "adsl.lark"


# everything but the transformer shapes the tables (it is passed on load)
_OPTIONS = dict(parser="lalr", strict=True, lexer=AdslLexer, keep_all_tokens=True, maybe_placeholders=True)
CACHE_PREFIX = "adsl-"


def _lark(grammar: str, cache) -> Lark:
    return Lark(grammar, transformer=AstBuilder(), cache=cache, **_OPTIONS)


def tables_cache_file(grammar: str) -> Path | None:
    """Where the LALR tables of ``grammar`` are cached (None: no usable
    cache directory)."""
    directory = writable_cache_dir("parser")
    if directory is None:
        return None
    key = "\0".join([grammar, repr(sorted((k, str(v)) for k, v in _OPTIONS.items())), lark.__version__,
                     "%d.%d" % sys.version_info[:2]])
    return directory / f"{CACHE_PREFIX}{hashlib.sha256(key.encode('utf-8')).hexdigest()[:20]}.lark"


@functools.cache
def _parser() -> Lark:
    """The LALR parser, made on first use and reused: tables from the user
    cache when they are there, otherwise built (about a second) and saved."""
    grammar = GRAMMAR_PATH.read_text(encoding="utf-8")
    cached = tables_cache_file(grammar)
    if cached is None:
        return _lark(grammar, cache=False)
    fresh = not cached.is_file()
    # Lark loads the file if its stored hash matches, and otherwise (absent,
    # damaged, cut short) builds the tables and writes them there; a failed
    # write is skipped silently.  (The path is part of Lark's hash, so the
    # file cannot be written under a temporary name and renamed.)
    parser = _lark(grammar, cache=str(cached))
    if fresh:
        for old in cached.parent.glob(f"{CACHE_PREFIX}*.lark"):  # tables of earlier grammars
            if old != cached:
                _remove_quietly(old)
    return parser


def _remove_quietly(path: Path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def parse(text: str, path: str = "<input>") -> ast.TranslationUnit:
    """Parse .adsl source text; ``path`` is the name diagnostics show."""
    source = SourceFile(str(path), text)
    tokens = preprocess(source)
    parser = _parser()
    try:
        unit = parser.parse(tokens)
    except UnexpectedToken as err:
        from adelta.parser.syntax_errors import syntax_error  # only a syntax error pays for it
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
