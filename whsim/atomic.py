"""Crash-safe writes: a reader sees the old file (or folder) or the new one, never half.

**Files.** Each writer puts the data in a temporary file in the target's own
folder (so the final rename stays on one file system), flushes and fsyncs it,
then :func:`os.replace` s it over the target, which POSIX and Windows both do
atomically. An interrupted run therefore never leaves a truncated
``summary.csv`` or checkpoint behind, and a failed write leaves no temporary
file either. The target's folder must exist; these functions do not create it.

**Folders.** Atomic files are not enough for a report folder: a run killed
between ``summary.csv`` and ``run.json`` would leave a folder whose files
describe different days. So a folder is never written in place.
:func:`staged_folder` yields a fresh staging folder beside the target
(``.NAME.staging-PID-XXXX``); the writer fills it completely and the folder is
committed with one rename: onto the target when there is none (or it is
empty), else an atomic exchange of the two (Linux ``renameat2`` with
``RENAME_EXCHANGE``) after which the old content, now in the staging path, is
deleted. Readers therefore see the previous commit or the new one, whatever
moment the writer is killed at. Where the exchange is unavailable (other
systems, some file systems) the commit falls back to two renames (target to
``.NAME.old-PID``, staging to target); a kill between them leaves no target
but a complete ``.old`` folder, which :func:`recover_folder` (run by the next
writer under the lock) renames back. Leftover staging folders of killed
writers are hidden (leading dot) and are removed by the next writer.

**Locks.** :class:`FolderLock` keeps two writers off one folder: a lock file
beside it (``.NAME.whsim.lock``, holding the holder's pid), created with
``O_CREAT`` and held with ``flock`` on POSIX, so the kernel drops the lock of
a killed holder and a stale file is simply taken over; elsewhere it is created
with ``O_CREAT | O_EXCL`` and a file naming a dead pid is taken over. The lock
is re-entrant within one process. The lock file lives beside the folder, not
in it, because the folder itself is swapped on every commit.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from whsim.errors import WhsimError

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "FolderBusy",
    "FolderLock",
    "atomic_write_bytes",
    "atomic_write_csv",
    "atomic_write_text",
    "check_folder_target",
    "commit_folder",
    "lock_path",
    "real_folder",
    "recover_folder",
    "staged_folder",
]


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


# ------------------------------------------------------------------ folders
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _renameat2() -> Any:
    """libc's ``renameat2``, or None where there is none (not Linux, old glibc)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _renameat2()


def _exchange(a: Path, b: Path) -> bool:
    """Swap two folders atomically; False where the system cannot (then nothing moved)."""
    if _RENAMEAT2 is None:
        return False
    rc = _RENAMEAT2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(b))


def commit_folder(stage: str | os.PathLike[str], target: str | os.PathLike[str]) -> Path:
    """Make the complete folder ``stage`` the folder ``target`` (see the module docstring).

    Args:
        stage: A complete folder beside ``target`` (same parent, so one file system).
        target: The folder to replace or create; what it held is deleted.

    Returns:
        The target path.
    """
    stage, target = Path(stage), Path(target)
    _fsync_dir(stage)
    if not os.path.lexists(target):
        os.rename(stage, target)
    elif target.is_dir() and not target.is_symlink() and not any(target.iterdir()):
        try:
            os.rename(stage, target)  # POSIX replaces an empty folder in one step
        except OSError:
            target.rmdir()
            os.rename(stage, target)
    elif _exchange(stage, target):
        shutil.rmtree(stage, ignore_errors=True)  # the old content, now at the staging path
    else:
        old = target.with_name(f".{target.name}.old-{os.getpid()}")
        shutil.rmtree(old, ignore_errors=True)
        os.rename(target, old)
        os.rename(stage, target)
        _fsync_dir(target.parent)
        shutil.rmtree(old, ignore_errors=True)
    _fsync_dir(target.parent)
    return target


@contextlib.contextmanager
def staged_folder(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield an empty staging folder beside ``target``; commit it on a clean exit.

    On any exception (Ctrl-C included) the staging folder is deleted and
    ``target`` keeps its previous content. The parents of ``target`` are
    created.

    Args:
        target: The folder the staging folder will become.

    Yields:
        The staging folder, to fill completely.
    """
    target = real_folder(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(
        tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.staging-{os.getpid()}-")
    )
    try:
        os.chmod(stage, 0o777 & ~_UMASK)  # mkdtemp makes it 0o700
        yield stage
        commit_folder(stage, target)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise


def recover_folder(target: str | os.PathLike[str]) -> None:
    """Repair what a killed writer left beside ``target``; call only while holding its lock.

    A missing ``target`` with a ``.NAME.old-PID`` folder (a kill between the
    two renames of the fallback commit) gets that folder back; leftover
    staging and old folders are deleted.
    """
    target = Path(target)
    parent = target.parent
    if not parent.is_dir():
        return
    olds = sorted(parent.glob(f".{_glob_escape(target.name)}.old-*"), key=os.path.getmtime)
    if olds and not os.path.lexists(target):
        os.rename(olds.pop(), target)
    leftovers = [*olds, *parent.glob(f".{_glob_escape(target.name)}.staging-*")]
    for path in leftovers:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)


def _glob_escape(name: str) -> str:
    """``name`` with the glob wildcards ``*?[`` taken literally."""
    return "".join(f"[{c}]" if c in "*?[" else c for c in name)


def check_folder_target(target: str | os.PathLike[str], *, option: str = "--out") -> Path:
    """Check, before any work, that a report folder can be made at ``target``.

    Creates the missing parents (a real write test: permission checks alone
    are wrong for root and for read-only file systems).

    Args:
        target: The report folder to be.
        option: How the message names the path's origin.

    Returns:
        The target path.

    Raises:
        WhsimError: The path has a NUL byte, is a file, lies under a file, or
            its folder cannot be created or written to (a message naming the
            path and the fix).
    """
    text = os.fspath(target)
    if "\0" in text:
        raise WhsimError(f"{option} {text!r}: a path cannot hold a NUL byte; choose another path")
    if not text.strip():
        raise WhsimError(f"{option}: the path is empty; give a folder, e.g. {option} reports/mine")
    target = Path(text)
    try:
        if target.exists() and not target.is_dir():
            raise WhsimError(
                f"{option} {target}: is a file, not a folder; choose a folder path "
                "(a new or empty folder, or a whsim report folder with --force)"
            )
        for above in target.parents:
            if above.exists():
                if not above.is_dir():
                    raise WhsimError(
                        f"{option} {target}: {above} is a file, so no folder can be made "
                        "under it; choose a path outside it"
                    )
                break
        if target.name in ("", ".", ".."):
            raise WhsimError(
                f"{option} {target}: name a folder of its own, e.g. {option} {target / 'report'}"
            )
        target.parent.mkdir(parents=True, exist_ok=True)
        probe = tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.probe-")
        os.rmdir(probe)
        if target.is_dir() and not os.access(target, os.W_OK | os.X_OK):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(target))
    except OSError as exc:
        reason = exc.strerror or str(exc)
        where = exc.filename or target
        if ".probe-" in str(where):  # our probe folder: name the folder it was made in
            where = target.parent
        raise WhsimError(
            f"{option} {target}: cannot write there ({where}: {reason}); "
            "choose a folder you can write to"
        ) from None
    return target


# -------------------------------------------------------------------- locks
class FolderBusy(WhsimError):
    """Another process holds the lock of a report folder."""


def real_folder(target: str | os.PathLike[str]) -> Path:
    """``target``, or the folder it links to when it is a symlink.

    A commit swaps folders by name, so a symlinked report folder is written
    where the link points (the link stays a link) and locked there.
    """
    target = Path(target)
    return target.resolve() if target.is_symlink() else target


def lock_path(target: str | os.PathLike[str]) -> Path:
    """The lock file of the report folder ``target``: ``.NAME.whsim.lock`` beside it."""
    target = real_folder(target)
    return target.with_name(f".{target.name}.whsim.lock")


_HELD: dict[str, list[Any]] = {}
"""Locks this process holds: resolved lock path -> [fd, depth]."""


class FolderLock:
    """An exclusive, re-entrant lock on one report folder (see the module docstring).

    Use as a context manager. A second process asking for a held lock gets
    :class:`FolderBusy`, whose message names the holder's pid.

    Args:
        target: The report folder.
    """

    def __init__(self, target: str | os.PathLike[str]) -> None:
        self.target = real_folder(target)
        self.path = lock_path(self.target)
        self._key = ""

    def __enter__(self) -> FolderLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def acquire(self) -> None:
        """Take the lock, or raise :class:`FolderBusy` at once (never waits)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._key = str(self.path.resolve())
        held = _HELD.get(self._key)
        if held is not None:
            held[1] += 1
            return
        fd = self._take()
        _HELD[self._key] = [fd, 1]
        recover_folder(self.target)

    def release(self) -> None:
        """Drop one level of the lock; the last one deletes the lock file."""
        held = _HELD.get(self._key)
        if held is None:
            return
        held[1] -= 1
        if held[1] > 0:
            return
        del _HELD[self._key]
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)  # before closing: nobody can lock this inode after it
        os.close(held[0])

    def _busy(self, pid: int | None) -> FolderBusy:
        who = f"pid {pid}" if pid is not None else "a process whose pid is not written yet"
        return FolderBusy(
            f"{self.target} is being written by another whsim run ({who}; lock "
            f"{self.path}); wait for it to finish or choose another --out"
        )

    def _take(self) -> int:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return self._take_exclusive()
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                pid = _read_pid(fd)
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise self._busy(pid) from None
                raise
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # its holder unlinked it between our open and flock: again
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            os.fsync(fd)
            return fd

    def _take_exclusive(self) -> int:  # pragma: no cover - not POSIX
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                try:
                    with open(self.path, "rb") as fh:
                        pid = _parse_pid(fh.read())
                except FileNotFoundError:
                    continue
                if pid is not None and _alive(pid):
                    raise self._busy(pid) from None
                stale = self.path.with_name(f"{self.path.name}.stale-{os.getpid()}")
                with contextlib.suppress(FileNotFoundError):
                    os.replace(self.path, stale)
                    os.unlink(stale)
                continue
            os.write(fd, f"{os.getpid()}\n".encode())
            os.fsync(fd)
            return fd


def _parse_pid(data: bytes) -> int | None:
    try:
        return int(data.split()[0])
    except (IndexError, ValueError):
        return None


def _read_pid(fd: int) -> int | None:
    try:
        return _parse_pid(os.pread(fd, 64, 0))
    except OSError:
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
