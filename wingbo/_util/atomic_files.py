"""Atomic, crash-safe file writes: the one helper behind run records, dataset parts and
``wingbo evaluate`` output tables.

``atomic_write(path, write)`` calls ``write(tmp)`` on a hidden temporary file in the same
folder (``.<name>.<pid>-<random>.tmp``), optionally fsyncs it, renames it over ``path``
(``os.replace``, atomic on POSIX and Windows) and fsyncs the folder so that the rename itself
survives a power cut. A failure or a kill at any point leaves either the old file or the new
one, never a partial file; the temporary file is removed on an exception. A write stopped by a
full disk, a quota or the file-size limit raises ``wingbo.errors.StorageFullError`` naming the file.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Callable

from wingbo.errors import storage_full

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_text", "fsync_dir", "make_writable_dir"]


def fsync_dir(path: str | os.PathLike) -> None:
    """fsync a folder (makes renames and new entries durable; a no-op off POSIX)."""
    if os.name != "posix":  # pragma: no cover
        return
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: str | os.PathLike, write: Callable[[Path], None], fsync: bool = True) -> None:
    """``write(tmp)`` to a temporary file beside ``path``, then rename it into place.

    fsync: flush the file and the folder to disk (False only where durability does not matter,
    e.g. tests).
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    tmp = parent / f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp"
    try:
        write(tmp)
        if fsync:
            _fsync_file(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        full = storage_full(exc, path)
        if full is not None and full is not exc:
            raise full from None
        raise
    if fsync:
        fsync_dir(parent)


def atomic_write_bytes(path: str | os.PathLike, data: bytes, fsync: bool = True) -> None:
    """Write ``data`` to ``path`` atomically (see ``atomic_write``)."""
    atomic_write(path, lambda tmp: tmp.write_bytes(data), fsync=fsync)


def atomic_write_text(path: str | os.PathLike, text: str, fsync: bool = True) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (see ``atomic_write``)."""
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"), fsync=fsync)


def make_writable_dir(path: str | os.PathLike, error: type[Exception], what: str = "folder") -> Path:
    """Create the folder ``path`` (and its parents) and check that it is writable; ``error``
    (a wingbo error class) naming the path and the problem otherwise (a read-only file system, no
    permission), before anything is written into it."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise error(f"{path}: exists and is not a folder") from None
    except OSError as exc:
        raise error(f"{path}: cannot create the {what} ({exc.strerror or exc}); check the permissions of its "
                    f"parent or choose another {what}") from None
    if not os.access(path, os.W_OK):
        raise error(f"{path}: the {what} is not writable (a read-only file system or no permission); nothing was "
                    f"changed; choose another {what}")
    return path
