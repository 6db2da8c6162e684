"""The commands' signal handling: SIGTERM stops a command as Ctrl-C does
(``terminate_as_interrupt``), and SIGINT/SIGTERM are held while a command
writes its outputs (``signals_deferred``, passed to ``fit`` and ``bench``
as ``while_writing``), so that an interrupt cannot leave a mix of old and
new files.  Only the main thread can set handlers: elsewhere both do
nothing."""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["terminate_as_interrupt", "signals_deferred"]


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


@contextlib.contextmanager
def terminate_as_interrupt():
    """SIGTERM raises KeyboardInterrupt meanwhile: the commands then write
    what they finished and exit with status 130."""
    if not _main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def signals_deferred():
    """Hold SIGINT/SIGTERM meanwhile; yields a list that records any that
    arrived (true: the command was interrupted)."""
    got: list[int] = []
    if not _main_thread():
        yield got
        return
    old = {}

    def handler(signum, frame):
        got.append(signum)

    for s in (signal.SIGINT, signal.SIGTERM):
        old[s] = signal.signal(s, handler)
    try:
        yield got
    finally:
        for s, h in old.items():
            signal.signal(s, h)
