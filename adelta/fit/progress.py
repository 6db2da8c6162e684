"""What ``fit`` and ``bench`` report while they run: one small event type.

The library prints nothing.  ``fit(..., progress=f)`` and ``bench(...,
progress=f)`` call ``f(event)`` in the calling process with a
``Progress`` for each of

``start``       the run begins (after every option and input is checked):
                ``message`` says what runs, ``plan`` holds the iterations
                each restart (bench: each variant x restart task) is to
                run (None where they follow ``time_budget``)
``iteration``   a restart's latest logged iteration: ``restart`` (bench:
                the task's index), ``iteration`` (0: its starting point,
                the restart has begun), ``seconds`` since its kernels were
                built, its noiseless ``loss`` and ``best`` so far; ``done``
                on its last message (in this process every iteration, from
                worker processes the first, the last and a few a second)
``warning``     something the user should know (``message``; ``where``
                names the file it is about, None: the run itself)
``note``        a remark that is not a warning (a converted target image)
``done``        the run ended and its outputs are written: ``message``
                (one or more lines) sums it up

Raising ``KeyboardInterrupt`` from ``f`` stops the run like Ctrl-C.
Without a callback (``progress=None``) a warning becomes a Python warning
(``adelta.diagnostics.AdeltaWarning``) and the rest is dropped.  The
command line prints these events (``adelta.cli.progress``).
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from dataclasses import dataclass

from adelta.diagnostics import AdeltaWarning

__all__ = ["Progress", "START", "ITERATION", "WARNING", "NOTE", "DONE", "iteration", "reporter"]

START, ITERATION, WARNING, NOTE, DONE = "start", "iteration", "warning", "note", "done"
_PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep


@dataclass(frozen=True)
class Progress:
    """One event of a fit or a benchmark (the module docstring)."""

    kind: str
    restart: int = -1
    iteration: int = 0
    seconds: float = 0.0
    loss: float = math.nan
    best: float = math.nan
    done: bool = False
    message: str = ""
    where: str | None = None
    plan: tuple = ()
    time_budget: float | None = None


def iteration(restart: int, iteration: int, seconds: float, loss: float, best: float,
              done: bool = False) -> Progress:
    """The ``iteration`` event of ``restart``."""
    return Progress(ITERATION, restart, iteration, seconds, loss, best, done)


def reporter(progress):
    """The callable a run reports through: ``progress``, or without one a
    function that turns warnings into Python warnings and drops the rest."""
    if progress is not None:
        return progress

    def quiet(event: Progress) -> None:
        if event.kind == WARNING:
            text = f"{event.where}: {event.message}" if event.where else event.message
            warnings.warn(text, AdeltaWarning, stacklevel=_outside_adelta())
    return quiet


def _outside_adelta() -> int:
    """The ``stacklevel`` of the first caller outside the adelta package
    (the user's call of ``fit``), seen from ``warnings.warn``'s caller."""
    level, frame = 1, sys._getframe(1)
    while frame is not None and frame.f_code.co_filename.startswith(_PACKAGE):
        level, frame = level + 1, frame.f_back
    return level
