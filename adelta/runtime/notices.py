"""Build notices: what a backend is about to compile that is not cached,
for a front end to tell the user about (``adelta.cli.notices`` prints
"building kernels for X (first time; cached after)").

The library prints nothing; a listener is any callable taking a
:class:`BuildNotice`, added to ``listeners`` (and removed) by the caller.
This module imports nothing, so that installing a listener costs a command
nothing when it never builds a kernel.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["BuildNotice", "listeners", "notify"]


@dataclass(frozen=True)
class BuildNotice:
    """The kernels of one program, about to be built, none of them cached
    in this process and at least one not in the on-disk kernel cache."""

    kernels: int          # kernels to build
    chars: int            # their OpenCL C, in characters
    instructions: int     # of the IR program they come from
    estimate_s: float     # the build's estimated seconds (``adelta.runtime.opencl.estimated_build_seconds``)


listeners: list = []


def notify(notice: BuildNotice) -> None:
    for listener in list(listeners):
        listener(notice)
