"""Writing a file whole, atomically (DESIGN.md invariant 4): the one writer every room uses.

A file is written under a temporary name in its own folder (:func:`temporary_name`: hidden, with
the writer's process id, so ``lvdc.archive.build`` can tell a dead writer's leftover), fsynced, then
renamed over ``path`` (:func:`commit_file`), so an interrupted run leaves the old file or none,
never half a file. The temporary file is created with mode ``0o666`` and the umask, like any file
a user's program makes (``tempfile.mkstemp`` would make it ``0o600``).

- :func:`atomic_file` yields an open file to write (``"wb"`` or ``"w"``);
- :func:`atomic_path` yields the temporary path, for writers that open the file themselves
  (pyarrow, pandas, matplotlib);
- :func:`atomic_write_bytes` and :func:`atomic_write_text` write a whole value at once;
- streaming writers that outlive one block (``RecordingWriter``, the archive's Parquet writers)
  use :func:`open_temporary` or :func:`temporary_name`, then :func:`commit_file`.

On failure the temporary file is removed, and an :class:`OSError` becomes
:class:`~lvdc.errors.ArchiveError` naming ``path`` (one clear line in the CLI). Parent folders
are not made here: the caller decides whether a missing folder is an error.

This module sits at the bottom of the arrows: it imports only :mod:`lvdc.errors`.
"""

from __future__ import annotations

import os
import secrets
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Iterator

from lvdc.errors import ArchiveError

__all__ = ["TEMPORARY_SUFFIX", "temporary_name", "open_temporary", "commit_file", "atomic_file", "atomic_path",
           "atomic_write_bytes", "atomic_write_text", "sync_at_end", "start_sync"]

#: How every temporary file lvdc writes ends: ``.<name>.<pid>.<random>.lvdc-tmp``.
TEMPORARY_SUFFIX = ".lvdc-tmp"


def temporary_name(path: str | Path) -> Path:
    """A temporary name beside ``path`` that lvdc owns: hidden, with this process's id, unique."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{TEMPORARY_SUFFIX}")


def open_temporary(path: str | Path, mode: str = "wb", *, encoding: str | None = None,
                   newline: str | None = None) -> tuple[Path, IO]:
    """Create a new temporary file for ``path`` (:func:`temporary_name`) and open it: ``(tmp, file)``.
    ``os.open`` with ``0o666``: the file follows the umask, like every other file lvdc writes."""
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', found {mode!r}")
    tmp = temporary_name(path)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    if mode == "w":
        return tmp, os.fdopen(fd, "w", encoding=encoding or "utf-8", newline=newline)
    return tmp, os.fdopen(fd, "wb")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def commit_file(tmp: str | Path, path: str | Path) -> Path:
    """Make a finished (closed) temporary file ``path``: fsync (so a crash cannot leave a renamed but
    empty file), then rename, which replaces atomically in the same folder. Inside a folder under
    :func:`sync_at_end` the fsync is left to that folder's one sync."""
    if not _deferred(Path(path)):
        _fsync(Path(tmp))
    os.replace(tmp, path)
    return Path(path)


# folders under sync_at_end, as text ending in a separator (a set: threads read it, the owner adds)
_SYNC_LATER: set[str] = set()


def _deferred(path: Path) -> bool:
    """Whether ``path`` is inside a folder under :func:`sync_at_end`: a prefix test on the
    normalised text (``root in path.parents`` built every parent, a tenth of a small pass's cost)."""
    if not _SYNC_LATER:
        return False
    text = os.path.abspath(path)
    return any(text.startswith(root) for root in tuple(_SYNC_LATER))


def _syncfs(folder: Path) -> bool:
    """Flush the file system that holds ``folder`` (Linux ``syncfs``); False where there is none."""
    try:
        import ctypes

        syncfs = ctypes.CDLL(None, use_errno=True).syncfs
    except (OSError, AttributeError):
        return False
    fd = os.open(folder, os.O_RDONLY)
    try:
        return syncfs(fd) == 0
    finally:
        os.close(fd)


@contextmanager
def sync_at_end(folder: str | Path) -> Iterator[None]:
    """Within this block, files committed under ``folder`` (a temporary folder lvdc moves into place
    when complete, as the archive's staging folder) are not fsynced one by one; the file system is
    synced once when the block ends without error, before the folder is moved (issue 17: an fsync
    per file cost ~1 ms each, 9 files a pass). A crash before then leaves the temporary folder,
    which is lvdc's leftover, never a half-written file under a final name."""
    root = Path(os.path.abspath(folder))
    key = os.path.join(str(root), "")  # the folder's text with its separator: what _deferred tests
    _SYNC_LATER.add(key)
    try:
        yield
    finally:
        _SYNC_LATER.discard(key)
    if not _syncfs(root):  # no syncfs: each file the block wrote, then the folders
        for dirpath, _, names in os.walk(root):
            for name in names:
                _fsync(Path(dirpath) / name)


def start_sync(folder: str | Path) -> threading.Thread:
    """Begin flushing the file system that holds ``folder`` on a thread of its own and return it
    (join it when convenient): what is written so far goes to the disk while the caller works on,
    and the one sync of :func:`sync_at_end` then has only what came after. It adds no guarantee
    (that is :func:`sync_at_end`'s); an error is ignored, like the flush it anticipates. The
    archive starts it when the passes' files are written (issue 17: the final sync was 0.13-0.28 s
    with both cores idle, on a 50 M-word archive)."""
    root = Path(os.path.abspath(folder))

    def flush() -> None:
        try:
            _syncfs(root)
        except OSError:
            pass

    t = threading.Thread(target=flush, name="lvdc-sync", daemon=True)
    t.start()
    return t


def _remove(tmp: Path) -> None:
    """Remove an unfinished temporary file; if its folder cannot be reached either (an output
    under a regular file), there is nothing to remove."""
    try:
        tmp.unlink(missing_ok=True)
    except OSError:
        pass


def _cannot_write(path: Path, exc: BaseException) -> ArchiveError:
    reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
    return ArchiveError(f"cannot write {path}: {reason}")


@contextmanager
def atomic_path(path: str | Path, *, errors: tuple[type[BaseException], ...] = ()) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` to write; on success it is committed to ``path``
    (:func:`commit_file`), on any failure removed. An :class:`OSError`, or one of ``errors`` (say
    ``pyarrow.ArrowException``), becomes :class:`~lvdc.errors.ArchiveError` naming ``path``."""
    path = Path(path)
    tmp = temporary_name(path)
    try:
        yield tmp
        commit_file(tmp, path)
    except BaseException as exc:
        _remove(tmp)
        if isinstance(exc, (OSError, *errors)) and not isinstance(exc, ArchiveError):
            raise _cannot_write(path, exc) from exc
        raise


@contextmanager
def atomic_file(path: str | Path, mode: str = "wb", *, encoding: str | None = None, newline: str | None = None,
                errors: tuple[type[BaseException], ...] = ()) -> Iterator[IO]:
    """Yield a file open on a temporary name beside ``path`` (``mode`` ``"wb"``, or ``"w"``: text,
    UTF-8 unless ``encoding``); on success it is closed, fsynced and renamed to ``path``, on any
    failure removed. An :class:`OSError` (or one of ``errors``) becomes
    :class:`~lvdc.errors.ArchiveError` naming ``path``."""
    path = Path(path)
    tmp = None
    try:
        tmp, f = open_temporary(path, mode, encoding=encoding, newline=newline)
        with f:
            yield f
            f.flush()
            if not _deferred(path):
                os.fsync(f.fileno())  # before the rename: a crash cannot leave a renamed but empty file
        os.replace(tmp, path)
    except BaseException as exc:
        if tmp is not None:
            _remove(tmp)
        if isinstance(exc, (OSError, *errors)) and not isinstance(exc, ArchiveError):
            raise _cannot_write(path, exc) from exc
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_file`). Returns the path."""
    with atomic_file(path, "wb") as f:
        f.write(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str, *, encoding: str = "utf-8", newline: str | None = None) -> Path:
    """Write ``text`` to ``path`` atomically (:func:`atomic_file`). ``newline`` as for :func:`open`
    (``""``: write the line ends as they are). Returns the path."""
    with atomic_file(path, "w", encoding=encoding, newline=newline) as f:
        f.write(text)
    return Path(path)
