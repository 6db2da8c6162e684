"""adelta's per-user cache directory: ``$XDG_CACHE_HOME/adelta``, else
``~/.cache/adelta``.

It holds what is expensive to make and cheap to remake: PoCL's compiled
kernels (``pocl/``, ``adelta.runtime.opencl``) and the parser's LALR tables
(``parser/``, ``adelta.parser``).  Deleting it is always safe.  A cache that
cannot be created or written is not an error: the caller builds what it
needs in memory instead.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_root() -> Path:
    """``$XDG_CACHE_HOME/adelta`` (``~/.cache/adelta`` when unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "adelta"


def writable_cache_dir(name: str) -> Path | None:
    """``cache_root() / name``, created if needed; None where it cannot be
    (no home directory, a read-only or full disk, a file in the way)."""
    path = cache_root() / name
    if not path.is_absolute():  # no HOME: expanduser left '~' (a relative path)
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return path if os.access(path, os.W_OK | os.X_OK) else None
