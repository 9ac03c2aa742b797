"""An exclusive advisory lock on a folder (one writer at a time): run directories and dataset folders."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Iterator

from wingbo.errors import RecordsError, RunConfigError, WingboError

__all__ = ["run_dir_lock", "folder_lock", "LOCK_FILE"]

LOCK_FILE = ".lock"


@contextlib.contextmanager
def folder_lock(folder: Path, what: str = "run directory", busy: type[WingboError] = RunConfigError,
                unwritable: type[WingboError] = RecordsError) -> Iterator[None]:
    """Hold ``folder``'s lock (the file ``folder/.lock``, ``flock``) for the block; the operating
    system releases it when the process dies, so a killed writer never leaves a stale lock.

    Raises ``busy`` ("... is in use by another process") when another process holds it and
    ``unwritable`` when the lock file cannot be created (a read-only folder)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - non-POSIX
        yield
        return
    folder = Path(folder)
    try:
        fh = open(folder / LOCK_FILE, "a+")
    except OSError as exc:
        raise unwritable(f"{folder}: cannot write in the {what} ({exc.strerror or exc}); "
                         f"check its permissions or use another {what}") from None
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise busy(f"{folder} is in use by another process (another wingbo command is writing this "
                       f"{what}); wait for it to finish, or use another {what}") from None
        yield
    finally:
        fh.close()


def run_dir_lock(run_dir: Path) -> contextlib.AbstractContextManager[None]:
    """Hold the run directory's lock for the block (``folder_lock``): ``RunConfigError`` when another
    process holds it, ``RecordsError`` when the lock file cannot be created."""
    return folder_lock(run_dir, "run directory", RunConfigError, RecordsError)
