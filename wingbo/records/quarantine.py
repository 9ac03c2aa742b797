"""The quarantine of a run directory: where files that do not belong to the run go.

Nothing in a run directory is deleted unless its content is safely elsewhere: a damaged or
foreign part, a foreign optimiser checkpoint, a stray file in ``parts/`` is *moved* to
``DIR/quarantine/<UTC time>/<its path in DIR>``, where it can be inspected or restored by hand.
"""

from __future__ import annotations

import datetime as _dt
import os
import shutil
from pathlib import Path

__all__ = ["QUARANTINE_DIR", "quarantine_folder", "move_to_quarantine"]

QUARANTINE_DIR = "quarantine"


def quarantine_folder(run_dir: str | os.PathLike) -> Path:
    """A new folder ``run_dir/quarantine/<UTC time>`` (not created yet; a suffix keeps two in one
    second apart)."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    base = Path(run_dir) / QUARANTINE_DIR / stamp
    path, k = base, 2
    while path.exists():
        path, k = base.with_name(f"{stamp}-{k}"), k + 1
    return path


def move_to_quarantine(run_dir: str | os.PathLike, path: str | os.PathLike, folder: str | os.PathLike) -> Path:
    """Move ``path`` (inside ``run_dir``) to ``folder`` under its path relative to ``run_dir``;
    returns the new path."""
    run_dir, path = Path(run_dir), Path(path)
    target = Path(folder) / path.relative_to(run_dir)
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(path), str(target))
    return target
