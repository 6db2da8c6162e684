"""The command line's word before a slow kernel build: ``adelta: building
kernels for FILE (first time; cached after)`` on stderr, once a command,
before the first build that is not cached and is estimated to take about
2 s or more (``adelta.runtime.kernel_cache``: by the kernels' count and
size, not by a clock).  ``--quiet`` silences it."""

from __future__ import annotations

import sys
from contextlib import contextmanager

__all__ = ["build_notices"]


@contextmanager
def build_notices(args, stream=None):
    """While the block runs, announce the first slow cold build of the
    command's shader (``args.file``) on ``stream`` (stderr), unless
    ``args.quiet``."""
    path = getattr(args, "file", None)
    if getattr(args, "quiet", False) or path is None:
        yield
        return
    from adelta.runtime import notices
    said = []

    def listener(notice):
        if not said:
            said.append(notice)
            print(f"adelta: building kernels for {path} (first time; cached after)",
                  file=stream or sys.stderr, flush=True)

    notices.listeners.append(listener)
    try:
        yield
    finally:
        notices.listeners.remove(listener)
