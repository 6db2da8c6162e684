"""Source locations and user-facing diagnostics.

Every stage of adelta reports problems in a user's input as an
``AdeltaError`` carrying one or more ``Diagnostic`` objects.  A diagnostic
prints as ``FILE:LINE:COL: error: MESSAGE`` followed by the source line and
a caret, which is what the command line shows before exiting with status 2.
Errors pickle cleanly so that process pools (the fitting restarts) can
return them.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class SourceFile:
    """The text of one input file, kept for caret lines in diagnostics."""

    path: str
    text: str

    def line_text(self, line: int) -> str:
        # Only \n, \r\n and \r end lines (as the lexer counts them), not the
        # form feeds and Unicode separators str.splitlines() also breaks at.
        lines = self.text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
        if 1 <= line <= len(lines):
            return lines[line - 1]
        return ""


@dataclass(frozen=True)
class Span:
    """A location in a source file: 1-based line and column, inclusive start."""

    source: SourceFile | None
    line: int
    col: int
    end_line: int = 0
    end_col: int = 0

    @property
    def path(self) -> str:
        return self.source.path if self.source is not None else "<input>"

    def __str__(self) -> str:
        return f"{self.path}:{self.line}:{self.col}"

    def __repr__(self) -> str:
        return f"Span({self})"

    def __reduce__(self):
        return (Span, (self.source, self.line, self.col, self.end_line, self.end_col))


NO_SPAN = Span(None, 0, 0)


@dataclass
class Diagnostic:
    """One message about a location; ``severity`` is 'error' or 'warning'."""

    span: Span | None
    message: str
    severity: str = "error"
    notes: list[str] = field(default_factory=list)

    def format(self) -> str:
        if self.span is None or self.span.line <= 0:
            where = self.span.path if self.span is not None else "adelta"
            head = f"{where}: {self.severity}: {self.message}"
            return "\n".join([head] + [f"  note: {n}" for n in self.notes])
        head = f"{self.span}: {self.severity}: {self.message}"
        out = [head]
        if self.span.source is not None:
            text = self.span.source.line_text(self.span.line)
            if text:
                shown = text.expandtabs(1)
                col = max(1, self.span.col)
                out.append(f"  {shown}")
                width = 1
                if self.span.end_line == self.span.line and self.span.end_col > col:
                    width = self.span.end_col - col
                width = max(1, min(width, len(shown) - col + 2))
                out.append("  " + " " * (col - 1) + "^" + "~" * (width - 1))
        out.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(out)


class AdeltaError(Exception):
    """A user error: bad source, bad file, bad option.  Exit status 2."""

    def __init__(self, message: str | Diagnostic | list[Diagnostic], span: Span | None = None):
        if isinstance(message, Diagnostic):
            diags = [message]
        elif isinstance(message, list):
            diags = list(message)
        else:
            diags = [Diagnostic(span, message)]
        self.diagnostics = diags
        super().__init__(self.format())

    def format(self) -> str:
        return "\n".join(d.format() for d in self.diagnostics)

    @property
    def span(self) -> Span | None:
        return self.diagnostics[0].span if self.diagnostics else None

    @property
    def message(self) -> str:
        return self.diagnostics[0].message if self.diagnostics else ""

    def __reduce__(self):
        return (AdeltaError, (self.diagnostics,))


class FileError(AdeltaError):
    """A problem with a named file (missing, unreadable, malformed)."""

    def __init__(self, path: str, message: str):
        self.path = path
        super().__init__(Diagnostic(Span(SourceFile(str(path), ""), 0, 0), message))

    def __reduce__(self):
        return (FileError, (self.path, self.message))


class OptionError(AdeltaError):
    """A bad value of a library function's option ``name`` (its Python
    parameter name: ``iters``, ``rv_scale``); ``detail`` is the text after
    the name (``" must be an integer >= 1, got 0"``, ``": unknown parameter
    'x'"``).  The Python API says ``iters must be ...``; the command line
    (``adelta.cli.main``) names the flag instead: ``spelled("--iters")``."""

    def __init__(self, name: str, detail: str):
        self.name = name
        self.detail = detail
        super().__init__(name + detail)

    def spelled(self, label: str) -> str:
        """The message with the option called ``label``."""
        return label + self.detail

    def __reduce__(self):
        return (OptionError, (self.name, self.detail))


class AdeltaWarning(UserWarning):
    """A warning of a library call made without a progress callback
    (``adelta.fit.progress``): the command line prints it as a line."""


def error(span: Span | None, message: str) -> AdeltaError:
    return AdeltaError(message, span)
