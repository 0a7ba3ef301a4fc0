"""Crash-safe file writes: a reader sees the old file or the new one, never half.

Each writer puts the data in a temporary file in the target's own folder (so
the final rename stays on one file system), flushes and fsyncs it, then
:func:`os.replace` s it over the target, which POSIX and Windows both do
atomically. An interrupted run therefore never leaves a truncated
``summary.csv`` or checkpoint behind, and a failed write leaves no temporary
file either.

The target's folder must exist; these functions do not create it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["atomic_write_bytes", "atomic_write_csv", "atomic_write_text"]


def _current_umask() -> int:
    # os.umask can only be read by setting it; done once, at import.
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically, replacing any existing file.

    The new file gets the mode of the file it replaces, or the usual
    ``0o666 & ~umask`` for a new file (temporary files are created ``0o600``).

    Args:
        path: The target file; its folder must exist.
        data: The complete new content.

    Returns:
        The target path.
    """
    path = Path(path)
    try:
        mode = path.stat().st_mode & 0o7777
    except FileNotFoundError:
        mode = 0o666 & ~_UMASK
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        # Covers KeyboardInterrupt too: an interrupted write must not leave
        # a stray temporary file beside the reports.
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)
    return path


def atomic_write_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (no newline translation).

    Args:
        path: The target file; its folder must exist.
        text: The complete new content.
        encoding: Text encoding.

    Returns:
        The target path.
    """
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_write_csv(path: str | os.PathLike[str], df: pd.DataFrame, **to_csv_kwargs: Any) -> Path:
    """Write ``df`` as CSV to ``path`` atomically.

    Args:
        path: The target file; its folder must exist.
        df: The frame to write.
        **to_csv_kwargs: Passed to :meth:`pandas.DataFrame.to_csv` (e.g.
            ``index=False``, ``float_format="%.1f"``); ``lineterminator``
            defaults to ``"\\n"`` so files are identical on every platform.

    Returns:
        The target path.
    """
    to_csv_kwargs.setdefault("lineterminator", "\n")
    text = df.to_csv(None, **to_csv_kwargs)
    return atomic_write_text(path, text)


def _fsync_dir(folder: Path) -> None:
    """Make the rename itself durable (POSIX only; a no-op where unsupported)."""
    flags = getattr(os, "O_DIRECTORY", None)
    if flags is None:
        return
    try:
        fd = os.open(folder, os.O_RDONLY | flags)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):  # some file systems refuse fsync on folders
            os.fsync(fd)
    finally:
        os.close(fd)
