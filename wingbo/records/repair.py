"""Repair a damaged run directory: keep its last consistent prefix, quarantine the rest.

A killed process never damages what it wrote (every file is atomic), but a disk fault or a
hand edit can: a truncated part, a part copied in from elsewhere, a checkpoint ahead of the
records. ``repair_run(run_dir)`` (``wingbo runs repair DIR``)

1. moves every part that cannot be read, or whose rows do not belong to the run (another
   run id, the wrong columns), into ``DIR/quarantine/<UTC time>/``;
2. keeps the longest prefix of evaluations ``0 .. k-1`` that is complete in what remains;
   parts with rows beyond it are quarantined too (a part that straddles the cut is
   rewritten with its rows below ``k``, the original quarantined);
3. quarantines the optimiser checkpoint: without it the runner rebuilds the optimiser by
   replaying the kept records (it asks again and checks the same points come back), so the
   resumed run makes exactly the asks of an uninterrupted one and re-evaluates the lost
   evaluations;
4. marks the run ``repaired`` in ``run.json`` (with what was done, under ``repairs``).

Nothing is deleted: the quarantine keeps every file that was moved.
"""

from __future__ import annotations

import datetime as _dt
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from wingbo._util.atomic_files import atomic_write_bytes
from wingbo._util.provenance import utc_now_iso
from wingbo.errors import RecordsError
from wingbo.records.lock import run_dir_lock
from wingbo.records.reader import CHECKPOINT_FILE, PARTS_DIR, is_run_dir, part_files, read_metadata, read_schema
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
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    quarantine = run_dir / QUARANTINE_DIR / stamp
    report = RepairReport(run_dir, 0, 0)

    def move(path: Path, why: str) -> None:
        quarantine.mkdir(parents=True, exist_ok=True)
        rel = path.relative_to(run_dir)
        target = quarantine / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(path), str(target))
        report.quarantined.append((str(rel), why))
        report.quarantine = quarantine

    with run_dir_lock(run_dir):
        tables: dict[Path, pa.Table] = {}
        for path in part_files(run_dir):
            try:
                table = pq.read_table(path)
            except (pa.ArrowException, OSError) as exc:
                move(path, f"unreadable: {type(exc).__name__}")
                continue
            why = _foreign(table, schema.names, meta.get("run_id"))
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
        if report.changed:
            recorder = RunRecorder(run_dir, schema, run_id=meta["run_id"], method=meta.get("method", ""),
                                   seed=int(meta.get("seed", 0)))
            repairs = list(meta.get("repairs") or [])
            repairs.append({"time": utc_now_iso(), "kept": k, "before": report.before,
                            "quarantine": str(quarantine.relative_to(run_dir)),
                            "moved": [{"file": f, "reason": r} for f, r in report.quarantined]})
            recorder.update_metadata(status="repaired", n_evaluations=k, repairs=repairs, stop_reason=None)
    return report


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
