"""What the OpenCL runtime knows about its kernels' on-disk cache before it
builds: whether a kernel is there, and how long a cold build would take.

PoCL keeps every kernel it builds in its cache (``POCL_CACHE_DIR``,
``adelta.runtime.opencl.configure_pocl_cache``), keyed on the OpenCL C
text, the build options and the device; it cannot be asked whether a
program is there.  So the runtime marks each kernel it has built with an
empty file named by the same key (``BuiltMarks``, in ``adelta-built/``
inside PoCL's cache: deleting the cache deletes the marks with it), and a
build whose kernels are all marked is a cache hit.

A build that is not cached and is estimated (``estimated_build_seconds``)
to take ``NOTICE_SECONDS`` or more is announced to the listeners of
``adelta.runtime.notices`` before it starts; the estimate counts kernels and
characters, not seconds, so that whether a build is announced does not
depend on the machine's load.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from adelta.runtime import notices

__all__ = ["BUILD_SECONDS_PER_KERNEL", "BUILD_CHARS_PER_SECOND", "NOTICE_SECONDS", "BuiltMarks",
           "estimated_build_seconds", "announce"]

# The cost of a cold build, measured on this project's CI machine (2 cores,
# PoCL 3.0, 2026-12-18, benchmarks/profile_build.py): about a second for
# every kernel (PoCL's Clang front end and the prelude, whatever the
# kernel's size) and one more for every 70 kB of OpenCL C (front end, LLVM
# and the first launch's work-group compilation).
BUILD_SECONDS_PER_KERNEL = 1.0
BUILD_CHARS_PER_SECOND = 70_000
NOTICE_SECONDS = 2.0
MARKS_DIR = "adelta-built"


def estimated_build_seconds(texts) -> float:
    """Seconds a cold build of the kernels ``texts`` (OpenCL C) takes."""
    return sum(BUILD_SECONDS_PER_KERNEL + len(text) / BUILD_CHARS_PER_SECOND for text in texts)


class BuiltMarks:
    """The kernels built into PoCL's cache at ``cache_dir`` by the device
    ``identity`` (its name and driver), one empty file each."""

    def __init__(self, cache_dir, identity: str):
        self.root = Path(cache_dir) / MARKS_DIR
        self.identity = identity

    def _path(self, text: str, options) -> Path:
        key = "\0".join([self.identity, *options, text])
        return self.root / hashlib.sha256(key.encode()).hexdigest()

    def add(self, text: str, options) -> None:
        """Mark a kernel built; a cache that cannot be written is no error."""
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            self._path(text, options).touch()
        except OSError:
            pass

    def has(self, text: str, options) -> bool:
        return self._path(text, options).exists()


def announce(texts: list[str], instructions: int) -> None:
    """Tell the listeners about a cold build of the kernels ``texts`` (those
    not cached) of a program of ``instructions`` IR instructions, where it
    is estimated to be slow."""
    estimate = estimated_build_seconds(texts)
    if texts and notices.listeners and estimate >= NOTICE_SECONDS:
        notices.notify(notices.BuildNotice(len(texts), sum(map(len, texts)), instructions, estimate))
