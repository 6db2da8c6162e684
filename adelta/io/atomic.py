"""Writing output files so that they are either complete or untouched.

Every file adelta writes (images, parameter files, CSV logs, summaries) goes
through here.  The data is written to a temporary file in the destination's
own directory and then renamed over the destination with ``os.replace``,
which is atomic on POSIX file systems: a reader, a crash or a Ctrl-C in the
middle of a fit sees either the old file or the new one, never half of one,
and a failed write leaves the old file as it was and no temporary behind.

``check_output_path`` is the guard the commands run before any work starts:
an output must not be one of the inputs (the contract says inputs are never
modified) and its directory must exist and be writable.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path
from typing import Iterator

from adelta.diagnostics import FileError

PathLike = str | os.PathLike


def _reserve_temp(target: Path) -> Path:
    """Create an empty, uniquely named file beside ``target`` with the same
    suffix (image writers choose the format by extension).  It is created
    with mode 0666 less the umask, like any new file, so the permissions
    survive the rename."""
    directory = target.parent
    for _ in range(100):
        temp = directory / f".{target.stem}.{secrets.token_hex(4)}.tmp{target.suffix}"
        try:
            fd = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except FileNotFoundError:
            raise FileError(str(target), f"cannot write: the directory {directory} does not exist") from None
        except PermissionError:
            raise FileError(str(target), f"cannot write: permission denied in {directory}") from None
        except OSError as exc:
            raise FileError(str(target), f"cannot write: {exc.strerror or exc}") from None
        os.close(fd)
        return temp
    raise FileError(str(target), f"cannot write: could not create a temporary file in {directory}")


def _remove_quietly(path: Path) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` with the same suffix; when the
    block finishes normally the temporary is renamed over ``path``.  If the
    block raises (Ctrl-C included), the temporary is removed, ``path`` is
    left as it was, and the exception propagates.

    The temporary exists, empty, when the block starts; a writer may
    overwrite or replace it.  A writer that leaves no file there is an
    error.  If ``path`` is a symbolic link, the link itself is replaced,
    not the file it points to.
    """
    target = Path(path)
    if target.is_dir():
        raise FileError(str(target), "cannot write: it is a directory")
    temp = _reserve_temp(target)
    try:
        yield temp
        if not temp.is_file():
            raise FileError(str(target), "cannot write: the writer produced no file")
        _fsync_file(temp)
        try:
            os.replace(temp, target)
        except OSError as exc:
            raise FileError(str(target), f"cannot write: {exc.strerror or exc}") from None
    except BaseException:
        _remove_quietly(temp)
        raise


def atomic_write_bytes(path: PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see ``atomic_path``)."""
    with atomic_path(path) as temp:
        try:
            with open(temp, "wb") as f:
                f.write(data)
        except OSError as exc:
            raise FileError(str(path), f"cannot write: {exc.strerror or exc}") from None


def atomic_write_text(path: PathLike, text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically, encoded as UTF-8 by default.
    Newlines are written as given (no platform translation)."""
    atomic_write_bytes(path, text.encode(encoding))


def _same_file(a: Path, b: Path) -> bool:
    if a == b:
        return True
    try:
        return os.path.samefile(a, b)  # hard links, bind mounts
    except OSError:
        return False


def check_output_path(out: PathLike, inputs: list[PathLike]) -> Path:
    """Check, before any work, that ``out`` may be written; return it
    resolved.  Raises ``FileError`` if ``out`` is (after resolving symbolic
    links and ``..``) one of ``inputs``, is a directory, or its directory
    does not exist or is not writable."""
    out_path = Path(out)
    resolved = out_path.resolve()
    for given in inputs:
        if _same_file(resolved, Path(given).resolve()):
            raise FileError(str(out), f"refusing to overwrite the input file {given}")
    if resolved.is_dir():
        raise FileError(str(out), "cannot write: it is a directory")
    directory = resolved.parent
    if not directory.is_dir():
        raise FileError(str(out), f"cannot write: the directory {out_path.parent} does not exist")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise FileError(str(out), f"cannot write: the directory {out_path.parent} is not writable")
    return resolved
