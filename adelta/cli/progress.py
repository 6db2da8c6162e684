"""The commands' progress on stderr.

``ProgressPrinter``: how ``adelta fit`` and ``adelta bench`` show the
events their library functions report (``adelta.fit.progress``): the
run's header and summary as ``adelta fit: ...`` lines, warnings as
``adelta fit: warning: ...`` (or ``FILE: warning: ...``), notes as they
are, and the restarts' progress as a one-line bar on a terminal, plain
lines every ~10% (or 5 s) otherwise.  ``--quiet`` drops the header, the
progress and the summary; warnings and notes are always shown.

``MetricPrinter``: ``adelta metric``'s two phases (the ``progress(phase,
done, total)`` callback of ``adelta.evaluate.metric.gradient_error``).
"""

from __future__ import annotations

import math
import sys
import time as _time

from adelta.fit.progress import DONE, ITERATION, NOTE, START, WARNING, Progress

__all__ = ["ProgressPrinter", "MetricPrinter"]


class ProgressPrinter:
    """A ``progress`` callback that prints, headed by the command's ``name``."""

    def __init__(self, name: str = "fit", quiet: bool = False, stream=None):
        self.stream = sys.stderr if stream is None else stream
        self.name = name
        self.quiet = quiet
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.plan: tuple = ()
        self.budget = None
        self.t0 = _time.monotonic()
        self.clock = None   # when the first restart began iterating (kernels built)
        self.done: dict[int, int] = {}
        self.finished: set[int] = set()
        self.best = math.inf
        self.last_draw = 0.0
        self.next_tenth = 1
        self.last_line = self.t0
        self.width = 0

    # ---------------------------------------------------------------- events

    def __call__(self, event: Progress) -> None:
        if event.kind == ITERATION:
            self._iteration(event)
        elif event.kind == START:
            self.plan, self.budget, self.t0 = tuple(event.plan), event.time_budget, _time.monotonic()
            self.last_line = self.t0
            self._line(event.message, self.quiet)
        elif event.kind == WARNING:
            self._line(f"warning: {event.message}", False, event.where)
        elif event.kind == NOTE:
            self._write(event.message)
        elif event.kind == DONE:
            for line in event.message.splitlines():
                self._line(line, self.quiet)

    def close(self) -> None:
        """Clear the bar (a run that ended, or raised)."""
        self._clear()
        self.stream.flush()

    # ---------------------------------------------------------------- text

    def _write(self, text: str) -> None:
        self._clear()
        self.stream.write(text + "\n")
        self.stream.flush()

    def _line(self, text: str, hidden: bool, where: str | None = None) -> None:
        if not hidden:
            self._write(f"{where or 'adelta ' + self.name}: {text}")

    def _clear(self) -> None:
        if self.tty and self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.width = 0

    # ---------------------------------------------------------------- progress

    def fraction(self) -> float:
        """The part of the run done: each restart's iterations of its plan
        (one that follows the time budget counts when it is done), at
        least the part of the budget spent, 100% only once every restart
        is done."""
        n = len(self.plan) or 1
        parts = []
        for k in range(n):
            planned = self.plan[k] if k < len(self.plan) else None
            if k in self.finished:
                parts.append(1.0)
            elif planned:
                parts.append(min(self.done.get(k, 0), planned) / planned)
            else:
                parts.append(0.0)
        frac = sum(parts) / n
        if self.budget and self.clock is not None:
            frac = max(frac, (_time.monotonic() - self.clock) / self.budget)
        if len(self.finished) < n:
            frac = min(frac, 0.99)
        return min(1.0, frac)

    def _iteration(self, msg: Progress) -> None:
        if self.clock is None:
            self.clock = _time.monotonic()
        self.done[msg.restart] = msg.iteration
        if msg.done:
            self.finished.add(msg.restart)
        if math.isfinite(msg.best):
            self.best = min(self.best, msg.best)
        if self.quiet:
            return
        now = _time.monotonic()
        frac = self.fraction()
        elapsed = now - self.t0
        total = len(self.plan)
        if self.tty:
            if now - self.last_draw < 0.1 and frac < 1.0:
                return
            self.last_draw = now
            n = 24
            filled = int(round(frac * n))
            text = (f"{self.name} [{'#' * filled}{'-' * (n - filled)}] {frac * 100:3.0f}%  "
                    f"restarts {len(self.finished)}/{total}  best L2 {self.best:.3e}  {elapsed:.1f} s")
            pad = max(0, self.width - len(text))
            self.width = len(text)
            self.stream.write("\r" + text + " " * pad)
            self.stream.flush()
        elif frac * 10 >= self.next_tenth or now - self.last_line >= 5.0:
            while self.next_tenth <= frac * 10:
                self.next_tenth += 1
            self.last_line = now
            self.stream.write(f"adelta {self.name}: {frac * 100:.0f}% ({len(self.finished)}/{total} "
                              f"restarts done), best L2 {self.best:.4e}, {elapsed:.1f} s\n")
            self.stream.flush()


class MetricPrinter:
    """Progress of ``adelta metric`` on a stream (stderr): a one-line
    counter on a terminal, otherwise a plain line every 10% of each phase
    (or every 5 s)."""

    def __init__(self, stream):
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.t0 = _time.monotonic()
        self.phase = None
        self.next_tenth = 1
        self.last = 0.0
        self.width = 0

    def __call__(self, phase: str, done: int, total: int) -> None:
        now = _time.monotonic()
        if phase != self.phase:
            self.phase, self.next_tenth, self.last = phase, 1, now
        frac = done / total
        what = "samples of the line's ends" if phase == "rhs" else "points along the line"
        text = f"adelta metric: {phase} {frac * 100:3.0f}% ({done}/{total} {what}), {now - self.t0:.1f} s"
        if self.tty:
            if now - self.last < 0.1 and done < total:
                return
            self.last = now
            self.stream.write("\r" + text + " " * max(0, self.width - len(text)))
            self.width = len(text)
        else:
            if frac * 10 < self.next_tenth and now - self.last < 5.0:
                return
            while self.next_tenth <= frac * 10:
                self.next_tenth += 1
            self.last = now
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()
