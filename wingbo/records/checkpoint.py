"""The optimiser checkpoint of a run directory (``checkpoint.pt``) and the checks that tie it to its run.

A checkpoint holds the optimiser's state after an ask or a tell, the pending points, the run id
of the run that wrote it and a digest of the told evaluations it was built from (SHA-256 of their
eval_index, unit-cube point, objective, slacks and failure flag, in eval_index order). Before a
resume uses it, ``check_checkpoint`` compares both with the run: a checkpoint copied from another
run, or one that no longer matches the records (records edited or replaced), is refused with the
repair hint; ``wingbo runs repair`` then quarantines it and the runner rebuilds the optimiser from
the records.

The digest grows with every tell (``ToldDigest.update``) and is recomputed from the records in one
pass on resume (``ToldDigest.of_frame``), so keeping it costs O(batch) per iteration.
"""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd
import torch

from wingbo._util.atomic_files import atomic_write_bytes
from wingbo.errors import RecordsError
from wingbo.records.reader import repair_hint

__all__ = ["CHECKPOINT_VERSION", "ToldDigest", "save_checkpoint", "load_checkpoint", "check_checkpoint",
           "checkpoint_problem"]

#: 2: the run id and the told digest are stored (a version-1 checkpoint has neither and is not checked)
CHECKPOINT_VERSION = 2


def _canon(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    return np.where(np.isnan(a), np.nan, a)  # one NaN bit pattern


class ToldDigest:
    """A running SHA-256 of told evaluations, in eval_index order."""

    def __init__(self) -> None:
        self._h = hashlib.sha256(b"wingbo-told-v1")
        self.n = 0

    def update(self, eval_index: np.ndarray, u: np.ndarray, objective: np.ndarray, slacks: np.ndarray,
               failed: np.ndarray) -> None:
        """Add ``k`` told evaluations: eval_index ``k``, u ``k x d``, objective ``k``, slacks ``k x m``,
        failed ``k`` (bool)."""
        k = len(eval_index)
        if k == 0:
            return
        block = np.concatenate([np.asarray(eval_index, dtype=np.float64).reshape(k, 1),
                                np.asarray(u, dtype=np.float64).reshape(k, -1),
                                np.asarray(objective, dtype=np.float64).reshape(k, 1),
                                np.asarray(slacks, dtype=np.float64).reshape(k, -1),
                                np.asarray(failed, dtype=np.float64).reshape(k, 1)], axis=1)
        self._h.update(_canon(block).tobytes())
        self.n += k

    def update_frame(self, rows: pd.DataFrame, dim: int, constraint_names: tuple[str, ...]) -> None:
        """Add the rows of a records frame (``read_run`` columns), sorted by eval_index."""
        rows = rows.sort_values("eval_index", kind="stable")
        f = lambda cols: rows[list(cols)].to_numpy(dtype=np.float64, na_value=np.nan)  # noqa: E731
        self.update(rows["eval_index"].to_numpy(dtype=np.int64), f(f"u{j}" for j in range(dim)),
                    f(["objective"]), f(f"slack_{c}" for c in constraint_names),
                    rows["failed"].to_numpy(dtype=bool))

    @classmethod
    def of_frame(cls, rows: pd.DataFrame, dim: int, constraint_names: tuple[str, ...]) -> "ToldDigest":
        d = cls()
        if len(rows):
            d.update_frame(rows, dim, constraint_names)
        return d

    def hexdigest(self) -> str:
        return self._h.hexdigest()


def save_checkpoint(path: str | os.PathLike, state: Mapping[str, Any], *, run_id: str, digest: ToldDigest,
                    fsync: bool = True) -> None:
    """Write ``state`` (the runner's: optimizer_name, n_told, iteration, pending, optimizer) with the
    run id and the told digest, atomically."""
    buf = io.BytesIO()
    torch.save({"version": CHECKPOINT_VERSION, **state, "run_id": str(run_id), "told_digest": digest.hexdigest(),
                "told_count": digest.n}, buf)
    atomic_write_bytes(path, buf.getvalue(), fsync=fsync)


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any] | None:
    """The checkpoint's content (None when there is none)."""
    path = Path(path)
    if not path.is_file():
        return None
    # our own file (a pickle, like any torch checkpoint): only resume run directories you trust
    return torch.load(path, map_location="cpu", weights_only=False)


def checkpoint_problem(ckpt: Mapping[str, Any], run_id: str | None, told: pd.DataFrame, dim: int,
                       constraint_names: tuple[str, ...]) -> str | None:
    """Why ``ckpt`` does not belong to the run whose id is ``run_id`` and whose records hold ``told``
    (the rows with eval_index below the checkpoint's ``n_told``); None when it does (or when it
    predates these checks)."""
    stored = ckpt.get("run_id")
    if stored is not None and run_id is not None and str(stored) != str(run_id):
        return f"the optimiser checkpoint belongs to another run ({stored}), not to this one ({run_id})"
    want = ckpt.get("told_digest")
    if want is not None:
        got = ToldDigest.of_frame(told, dim, constraint_names)
        if got.hexdigest() != want:
            return (f"the optimiser checkpoint was built from other evaluations than the {len(told)} told ones "
                    "the records hold (their digest differs)")
    return None


def check_checkpoint(path: str | os.PathLike, ckpt: Mapping[str, Any], run_id: str | None, told: pd.DataFrame,
                     dim: int, constraint_names: tuple[str, ...], run_dir: str | os.PathLike) -> None:
    """``RecordsError`` with the repair hint when ``checkpoint_problem`` finds one."""
    why = checkpoint_problem(ckpt, run_id, told, dim, constraint_names)
    if why is not None:
        raise RecordsError(f"{path}: {why}; {repair_hint(run_dir)}")
