"""An exclusive advisory lock on a run directory (one writer at a time)."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Iterator

from wingbo.errors import RecordsError, RunConfigError

__all__ = ["run_dir_lock", "LOCK_FILE"]

LOCK_FILE = ".lock"


@contextlib.contextmanager
def run_dir_lock(run_dir: Path) -> Iterator[None]:
    """Hold the run directory's lock for the block (released when the process dies).

    Raises ``RunConfigError`` when another process holds it, ``RecordsError`` when the lock
    file cannot be created (a read-only directory)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - non-POSIX
        yield
        return
    try:
        fh = open(run_dir / LOCK_FILE, "a+")
    except OSError as exc:
        raise RecordsError(f"{run_dir}: cannot write in the run directory ({exc.strerror or exc}); "
                           "check its permissions or use another run directory") from None
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RunConfigError(f"{run_dir} is in use by another process") from None
        yield
    finally:
        fh.close()
