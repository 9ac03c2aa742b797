"""Repair a damaged run directory: keep its last consistent prefix, quarantine the rest.

A killed process never damages what it wrote (every file is atomic), but a disk fault or a
hand edit can: a truncated part, a part copied in from elsewhere, a checkpoint ahead of the
records. ``repair_run(run_dir)`` (``wingbo runs repair DIR``)

1. moves every part that cannot be read, or whose rows do not belong to the run (another
   run id, the wrong columns, an evaluation that an earlier part records with other values),
   into ``DIR/quarantine/<UTC time>/``;
2. keeps the longest prefix of evaluations ``0 .. k-1`` that is complete in what remains;
   parts with rows beyond it are quarantined too (a part that straddles the cut is
   rewritten with its rows below ``k``, the original quarantined);
3. quarantines the optimiser checkpoint when anything else was moved, or when it belongs to
   another run or to other evaluations than the records hold (its run id or told digest
   differ; see ``records.checkpoint``): without it the runner rebuilds the optimiser by
   replaying the kept records (it asks again and checks the same points come back), so the
   resumed run makes exactly the asks of an uninterrupted one and re-evaluates the lost
   evaluations;
4. marks the run ``repaired`` in ``run.json`` (with what was done, under ``repairs``).

Nothing is deleted: the quarantine keeps every file that was moved.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from wingbo._util.atomic_files import atomic_write_bytes
from wingbo._util.provenance import utc_now_iso
from wingbo.errors import RecordsError
from wingbo.records.lock import run_dir_lock
from wingbo.records.checkpoint import checkpoint_problem, load_checkpoint
from wingbo.records.quarantine import QUARANTINE_DIR, move_to_quarantine, quarantine_folder
from wingbo.records.reader import (CHECKPOINT_FILE, PARTS_DIR, is_run_dir, part_files, read_metadata, read_run,
                                   read_schema)
from wingbo.records.recorder import RunRecorder

__all__ = ["repair_run", "RepairReport", "QUARANTINE_DIR"]

QUARANTINE_DIR = "quarantine"


@dataclass
class RepairReport:
    """What ``repair_run`` did. kept: evaluations kept (``0 .. kept-1``); before: distinct
    evaluations readable before the repair; quarantined: files moved (names relative to the run
    directory) with the reason for each; quarantine: the folder they went to (None if none)."""

    run_dir: Path
    kept: int
    before: int
    quarantined: list[tuple[str, str]] = field(default_factory=list)
    quarantine: Path | None = None

    @property
    def changed(self) -> bool:
        return bool(self.quarantined)

    def describe(self) -> str:
        if not self.changed:
            return f"{self.run_dir}: nothing to repair ({self.kept} consistent evaluations)"
        moved = "; ".join(f"{name} ({why})" for name, why in self.quarantined)
        return (f"{self.run_dir}: kept evaluations 0..{self.kept - 1} ({self.kept} of {self.before} readable); "
                f"moved to {self.quarantine}: {moved}")


def repair_run(run_dir: str | os.PathLike) -> RepairReport:
    """Repair ``run_dir`` in place (see the module docstring); ``RecordsError`` if it is not a run
    or its metadata or schema cannot be read (those are not guessed)."""
    run_dir = Path(run_dir)
    if not is_run_dir(run_dir):
        raise RecordsError(f"{run_dir}: not a wingbo run directory (no run.json)")
    meta = read_metadata(run_dir)
    schema = read_schema(run_dir)
    if schema is None:
        raise RecordsError(f"{run_dir}: no schema.json; the records cannot be checked (not repairable here)")
    quarantine = quarantine_folder(run_dir)
    report = RepairReport(run_dir, 0, 0)

    def move(path: Path, why: str) -> None:
        move_to_quarantine(run_dir, path, quarantine)
        report.quarantined.append((str(path.relative_to(run_dir)), why))
        report.quarantine = quarantine

    with run_dir_lock(run_dir):
        tables: dict[Path, pa.Table] = {}
        seen: dict[int, tuple[tuple[float, ...], str]] = {}  # eval_index -> (point and objective, part)
        for path in part_files(run_dir):
            try:
                table = pq.read_table(path)
            except (pa.ArrowException, OSError) as exc:
                move(path, f"unreadable: {type(exc).__name__}")
                continue
            why = _foreign(table, schema.names, meta.get("run_id")) or _disagrees(table, seen, path.name)
            if why:
                move(path, why)
                continue
            tables[path] = table
        ids: set[int] = set()
        for table in tables.values():
            ids.update(int(i) for i in table.column("eval_index").to_pylist())
        report.before = len(ids)
        k = 0
        while k in ids:
            k += 1
        report.kept = k
        for path, table in tables.items():
            idx = np.asarray(table.column("eval_index").to_pylist(), dtype=np.int64)
            if (idx < k).all():
                continue
            keep = table.filter(pa.array(idx < k))
            move(path, f"beyond the consistent prefix (evaluations >= {k})")
            if keep.num_rows:
                lo, hi = int(np.min(idx[idx < k])), int(np.max(idx[idx < k]))
                buf = pa.BufferOutputStream()
                pq.write_table(keep, buf)
                atomic_write_bytes(run_dir / PARTS_DIR / f"{lo:08d}-{hi:08d}.parquet", buf.getvalue().to_pybytes())
        ckpt = run_dir / CHECKPOINT_FILE
        if ckpt.exists() and report.changed:
            move(ckpt, "the optimiser state is rebuilt from the kept records")
        elif ckpt.exists():
            why = _checkpoint_foreign(ckpt, run_dir, meta.get("run_id"), schema)
            if why:
                move(ckpt, why + "; the optimiser state is rebuilt from the records")
        if report.changed:
            recorder = RunRecorder(run_dir, schema, run_id=meta["run_id"], method=meta.get("method", ""),
                                   seed=int(meta.get("seed", 0)))
            repairs = list(meta.get("repairs") or [])
            repairs.append({"time": utc_now_iso(), "kept": k, "before": report.before,
                            "quarantine": str(quarantine.relative_to(run_dir)),
                            "moved": [{"file": f, "reason": r} for f, r in report.quarantined]})
            recorder.update_metadata(status="repaired", n_evaluations=k, repairs=repairs, stop_reason=None)
    return report


def _checkpoint_foreign(ckpt: Path, run_dir: Path, run_id: str | None, schema) -> str | None:
    """Why the checkpoint cannot be used with the run's records (None when it can)."""
    try:
        state = load_checkpoint(ckpt)
    except Exception as exc:  # noqa: BLE001 - any unreadable checkpoint is set aside
        return f"unreadable: {type(exc).__name__}"
    if state is None:
        return None
    df = read_run(run_dir)
    n = int(state.get("n_told", 0))
    return checkpoint_problem(state, run_id, df[df["eval_index"] < n] if len(df) else df, schema.dim,
                              schema.constraint_names)


def _disagrees(table: pa.Table, seen: dict[int, tuple[tuple[float, ...], str]], name: str) -> str | None:
    """Why a part's rows contradict rows of an earlier part (the same eval_index, another point or
    objective); records the part's rows in ``seen`` when they do not."""
    cols = [c for c in table.column_names if c.startswith("u") and c[1:].isdigit()] + ["objective"]
    ids = table.column("eval_index").to_pylist()
    vals = np.column_stack([np.asarray(table.column(c).to_pylist(), dtype=np.float64) for c in cols
                            if c in table.column_names]) if ids else np.empty((0, 0))
    rows = {int(i): tuple(np.where(np.isnan(v), np.inf, v).tolist()) for i, v in zip(ids, vals)}
    for i, v in rows.items():
        if i in seen and seen[i][0] != v:
            return f"evaluation {i} differs from its row in {seen[i][1]}"
    for i, v in rows.items():
        seen.setdefault(i, (v, name))
    return None


def _foreign(table: pa.Table, names: tuple[str, ...], run_id: str | None) -> str | None:
    """Why a readable part does not belong to the run (None when it does)."""
    missing = [c for c in ("eval_index", "run_id", "u0") if c not in table.column_names]
    if missing:
        return f"not a record part (no column {missing[0]})"
    extra = [c for c in table.column_names if c not in names]
    if extra:
        return f"columns the run's schema does not declare ({extra[0]}, ...)"
    ids = set(table.column("run_id").to_pylist())
    if run_id is not None and ids != {run_id}:
        return f"rows of another run ({sorted(map(str, ids))[0]})"
    return None
