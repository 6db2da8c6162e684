"""A source text with (line, column) <-> offset conversion and edits.

Lines and columns are the parser's (1-based, a tab one column); spans are
:class:`adelta.diagnostics.Span`.  Offsets index the text as given (a
caller strips a byte-order mark first: the parser's columns do not count
it).
"""

from __future__ import annotations

import bisect

__all__ = ["SourceText"]


class SourceText:
    """``text`` with the offsets of its line starts."""

    def __init__(self, text: str):
        self.text = text
        self.starts = [0]
        for i, ch in enumerate(text):
            if ch == "\n":
                self.starts.append(i + 1)

    def off(self, line: int, col: int) -> int:
        """The offset of 1-based ``line``, ``col`` (clamped to the text)."""
        if line < 1:
            return 0
        if line > len(self.starts):
            return len(self.text)
        return min(self.starts[line - 1] + col - 1, len(self.text))

    def span(self, sp) -> tuple[int, int]:
        """The [start, end) offsets of a span (empty where it has no end)."""
        s = self.off(sp.line, sp.col)
        e = self.off(sp.end_line, sp.end_col) if sp.end_line else s
        return s, max(s, e)

    def line_of(self, off: int) -> int:
        """The 1-based line that holds offset ``off``."""
        return bisect.bisect_right(self.starts, off)

    def line_start(self, off: int) -> int:
        return self.starts[self.line_of(off) - 1]

    def line_end(self, off: int) -> int:
        """Offset of the newline ending the line of ``off`` (or len)."""
        e = self.text.find("\n", off)
        return len(self.text) if e < 0 else e

    def whole_lines(self, s: int, e: int) -> tuple[int, int]:
        """Widen [s, e) to whole lines when only whitespace precedes it on
        its first line and only whitespace or a // comment follows it on its
        last line; otherwise return it unchanged."""
        ls = self.line_start(s)
        le = self.line_end(e)
        before = self.text[ls:s]
        after = self.text[e:le]
        if before.strip() == "" and (after.strip() == "" or after.strip().startswith("//")):
            return ls, min(le + 1, len(self.text))
        return s, e

    def splice(self, edits) -> str:
        """The text with ``edits`` (``(start, end, replacement)``, offsets
        into this text, none overlapping another) applied; insertions at one
        offset keep their order in ``edits``."""
        out, pos = [], 0
        for s, e, t in sorted(edits, key=lambda x: (x[0], x[1])):
            if s < pos:
                raise ValueError(f"overlapping source edits at offset {s}")
            out.append(self.text[pos:s])
            out.append(t)
            pos = e
        out.append(self.text[pos:])
        return "".join(out)
