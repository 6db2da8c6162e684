"""What the OpenCL runtime knows before it builds a program's kernels:
whether they are in the on-disk cache, how long a cold build would take,
and whether the program is too large to build at all.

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

A program of more than ``MAX_KERNEL_INSTRUCTIONS`` IR instructions is not
emitted, and kernels of more than ``MAX_KERNEL_CHARS`` characters of
OpenCL C in all are not built (``check_kernel_size``): PoCL's compile
time grows faster than the kernel (2026-12-18, benchmarks/profile_build.py:
the largest corpus gradients, raymarch/tf_logo_march's 46,000
instructions and 3.1 MB of OpenCL C, celtic_knot's 4,800 and 2.3 MB, took
two to three minutes cold; with the silhouettes' virtual hits,
transform/limb.py, tf_logo_march's is 56,000 and 3.8 MB), so a larger one would build for many minutes
with no word.  The error names the loop or function that built most of
the program (``adelta.ir.program.SizeShare``, recorded by the elaborator)
and what to do.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from adelta.diagnostics import NO_SPAN, AdeltaError
from adelta.ir.program import SIZE_SHARES
from adelta.runtime import notices

__all__ = ["BUILD_SECONDS_PER_KERNEL", "BUILD_CHARS_PER_SECOND", "NOTICE_SECONDS", "MAX_KERNEL_INSTRUCTIONS",
           "MAX_KERNEL_CHARS",
           "BuiltMarks", "estimated_build_seconds", "announce", "check_kernel_size"]

# The cost of a cold build, measured on this project's CI machine (2 cores,
# PoCL 3.0, 2026-12-18, benchmarks/profile_build.py): about a second for
# every kernel (PoCL's Clang front end and the prelude, whatever the
# kernel's size) and one more for every 70 kB of OpenCL C (front end, LLVM
# and the first launch's work-group compilation).
BUILD_SECONDS_PER_KERNEL = 1.0
BUILD_CHARS_PER_SECOND = 70_000
NOTICE_SECONDS = 2.0
MARKS_DIR = "adelta-built"
# the largest program the OpenCL backend builds: the largest corpus gradient
# (raymarch/tf_logo_march, fitting form) is 56,000 with the silhouettes'
# virtual hits (transform/limb.py)
MAX_KERNEL_INSTRUCTIONS = 80_000
# the most OpenCL C one program's kernels may have (the largest corpus
# gradient's: 3.8 MB)
MAX_KERNEL_CHARS = 8_000_000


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


def check_kernel_size(program, texts=None) -> None:
    """An AdeltaError, located at the loop or function that built most of
    ``program``, where it is too large to emit (``MAX_KERNEL_INSTRUCTIONS``)
    or its kernels ``texts`` (OpenCL C), once emitted, too large to build
    (``MAX_KERNEL_CHARS``)."""
    n = len(program.instrs)
    chars = 0 if texts is None else sum(map(len, texts))
    if n > MAX_KERNEL_INSTRUCTIONS:
        size = (f"{n:,} IR instructions after unrolling and inlining (and differentiating), over the "
                f"{MAX_KERNEL_INSTRUCTIONS:,} a kernel may have")
    elif chars > MAX_KERNEL_CHARS:
        size = (f"{chars / 1e6:.1f} MB of OpenCL C from {n:,} IR instructions, over the "
                f"{MAX_KERNEL_CHARS / 1e6:g} MB a program's kernels may have")
    else:
        return
    head = f"the program is too large to build as OpenCL kernels: {size}"
    shares = program.meta.get(SIZE_SHARES) or []
    if shares:
        top = shares[0]
        advice = "reduce its trip count" if top.kind == "loop" else "call it fewer times (in fewer loop iterations)"
        raise AdeltaError(f"{head}; most of it comes from {top.describe()}: {advice}, or use --backend numpy",
                          top.span)
    raise AdeltaError(f"{head}; simplify the shader, or use --backend numpy", NO_SPAN)
