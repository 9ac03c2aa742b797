"""Writing one run's records: metadata, schema and append-only parquet parts (``RunRecorder``).

Every write is atomic: a part is written to a hidden temporary file in ``parts/``, flushed
to disk and renamed into place with ``os.replace``. Parts are validated against the declared
schema before they are written (``RecordValidationError`` names the row, the column and the
value).
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import warnings
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from torch import Tensor

from wingbo._util.atomic_files import atomic_write_bytes, fsync_dir
from wingbo._util.jsonio import dumps, write_json_atomic
from wingbo._util.provenance import utc_now_iso
from wingbo.errors import RecordsError, RecordValidationError
from wingbo.problems.base import Outcome, Problem
from wingbo.records.quarantine import move_to_quarantine, quarantine_folder
from wingbo.records.reader import PARTS_DIR, RUN_FILE, SCHEMA_FILE, is_part_name, part_files, read_metadata, read_run, read_schema, read_table
from wingbo.records.schema import RecordSchema

__all__ = ["RunRecorder"]


def _silent_unlink(path: str | os.PathLike) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


class RunRecorder:
    """Writes one run's records: metadata, schema and append-only parquet parts.

    Args:
        run_dir: the run directory (created if needed).
        schema: the declared columns (``RecordSchema.for_problem``); on an existing run the
            stored schema is used and must describe the same problem layout.
        run_id: the run's id (a constant column of every row).
        method: the optimiser's name (a constant column).
        seed: the run's seed (a constant column).
        fsync: flush every part and metadata write to disk (set False only in tests).

    Use ``record(...)`` from the runner (builds rows from an ``Outcome``) or ``append``
    with columnar rows; both validate against the schema and write one part atomically.
    """

    def __init__(self, run_dir: str | os.PathLike, schema: RecordSchema, run_id: str, method: str, seed: int,
                 fsync: bool = True) -> None:
        self.run_dir = Path(run_dir)
        self.parts_dir = self.run_dir / PARTS_DIR
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        self.run_id, self.method, self.seed = str(run_id), str(method), int(seed)
        self.fsync = fsync
        stored = read_schema(self.run_dir)
        if stored is not None:
            if not stored.same_layout(schema):
                raise RecordsError(
                    f"{self.run_dir}: the stored record schema (dim {stored.dim}, constraints "
                    f"{list(stored.constraint_names)}, design {list(stored.design_names)}, gradients "
                    f"{stored.gradients}) does not match this problem's (dim {schema.dim}, constraints "
                    f"{list(schema.constraint_names)}, design {list(schema.design_names)}, gradients "
                    f"{schema.gradients})")
            schema = stored
        else:
            self._write_schema(schema)
        self.schema = schema
        self.clean_temporary()

    # ------------------------------------------------------------------ files
    def _write_schema(self, schema: RecordSchema) -> None:
        write_json_atomic(self.run_dir / SCHEMA_FILE, schema.to_json(), fsync=self.fsync)

    def clean_temporary(self) -> None:
        """Remove temporary files a killed writer left behind (they are never read)."""
        for folder in (self.parts_dir, self.run_dir):
            for p in folder.iterdir():
                if p.name.startswith(".") and p.name.endswith(".tmp") and p.is_file():
                    _silent_unlink(p)

    def write_metadata(self, meta: Mapping[str, Any]) -> None:
        write_json_atomic(self.run_dir / RUN_FILE, dict(meta), fsync=self.fsync)

    def update_metadata(self, **changes: Any) -> dict[str, Any]:
        meta = read_metadata(self.run_dir)
        meta.update(changes)
        meta["updated"] = utc_now_iso()
        self.write_metadata(meta)
        return meta

    def part_files(self) -> list[Path]:
        return part_files(self.run_dir)

    # ------------------------------------------------------------------ writing rows
    def append(self, columns: Mapping[str, Sequence[Any]]) -> tuple[Path, pa.Table]:
        """Validate columnar rows and write them as one part, atomically. Returns (path, table)."""
        table = self.schema.to_table(columns)
        if table.num_rows == 0:
            raise RecordValidationError("nothing to record (0 rows)")
        ids = table.column("eval_index").to_pylist()
        path = self.parts_dir / f"{min(ids):08d}-{max(ids):08d}.parquet"
        buf = pa.BufferOutputStream()
        pq.write_table(table, buf)
        atomic_write_bytes(path, buf.getvalue().to_pybytes(), fsync=self.fsync)
        return path, table

    def record(self, u: Tensor, outcome: Outcome, problem: Problem, *, eval_index: Sequence[int],
               iteration: int, batch_position: Sequence[int], batch_size: int, ask_seconds: float,
               eval_seconds: float, ask_info: Mapping[str, Any] | None = None) -> pa.Table:
        """Record evaluated points (one part); returns the written arrow table
        (``self.schema.to_pandas(table)`` gives the rows as ``read_run`` would).

        u: ``k x d`` unit-cube points; outcome: their ``k`` outcomes; eval_index,
        batch_position: ``k`` each; eval_seconds: per point [s]; ask_seconds: of the batch [s].
        """
        u = torch.as_tensor(u, dtype=torch.float64).reshape(-1, self.schema.dim)
        k = u.shape[0]
        if outcome.n != k:
            raise RecordValidationError(f"{k} points but {outcome.n} outcomes")
        if outcome.extras and not self.schema.extras_declared:
            self.schema = self.schema.with_extras(RecordSchema.extras_dtypes(outcome), problem.column_descriptions)
            self._write_schema(self.schema)
        info = dict(ask_info or {})
        now = _dt.datetime.now(_dt.timezone.utc)
        cols: dict[str, list[Any]] = {
            "run_id": [self.run_id] * k, "method": [self.method] * k, "seed": [self.seed] * k,
            "eval_index": [int(i) for i in eval_index], "iteration": [int(iteration)] * k,
            "batch_position": [int(i) for i in batch_position], "batch_size": [int(batch_size)] * k,
            "phase": [str(info.get("phase", ""))] * k,
        }
        for name, values in problem.design_columns(u).items():
            cols[name] = np.asarray(values, dtype=np.float64).tolist()
        arr = u.numpy()
        for j in range(self.schema.dim):
            cols[f"u{j}"] = arr[:, j].tolist()
        cols["objective"] = outcome.objective.double().tolist()
        if self.schema.objective_names:
            if outcome.n_objectives != len(self.schema.objective_names):
                raise RecordValidationError(f"{outcome.n_objectives} objective(s) but the run's schema declares "
                                            f"{list(self.schema.objective_names)}")
            for i, name in enumerate(self.schema.objective_names):
                cols[f"objective_{name}"] = outcome.objective_values[:, i].double().tolist()
        cols["penalized_objective"] = ([math.nan] * k if outcome.penalized is None
                                       else outcome.penalized.double().tolist())
        for i, name in enumerate(self.schema.constraint_names):
            cols[f"slack_{name}"] = outcome.slacks[:, i].double().tolist()
        cols["feasible"] = outcome.feasible.tolist()
        cols["failed"] = outcome.failed.bool().tolist()
        cols["message"] = [outcome.message(i) for i in range(k)]
        for name, values in outcome.extras.items():
            if name in self.schema.shadowed:
                continue
            if name not in self.schema:
                raise RecordValidationError(
                    f"extra output {name!r} is not declared in the run's schema (declared extras: "
                    f"{list(self.schema.role('extra'))})")
            cols[name] = np.asarray(torch.as_tensor(values).detach().cpu().numpy()).reshape(k).tolist()
        if self.schema.gradients:
            if outcome.objective_grad is not None:
                g = outcome.objective_grad.double().reshape(k, self.schema.dim).numpy()
                for j in range(self.schema.dim):
                    cols[f"grad_objective_u{j}"] = g[:, j].tolist()
            if outcome.objectives_grad is not None and self.schema.objective_names:
                g = outcome.objectives_grad.double().reshape(k, len(self.schema.objective_names),
                                                             self.schema.dim).numpy()
                for i, name in enumerate(self.schema.objective_names):
                    for j in range(self.schema.dim):
                        cols[f"grad_objective_{name}_u{j}"] = g[:, i, j].tolist()
            if outcome.slack_grad is not None:
                g = outcome.slack_grad.double().reshape(k, len(self.schema.constraint_names), self.schema.dim).numpy()
                for i, name in enumerate(self.schema.constraint_names):
                    for j in range(self.schema.dim):
                        cols[f"grad_slack_{name}_u{j}"] = g[:, i, j].tolist()
        cols["eval_seconds"] = [float(eval_seconds)] * k
        cols["ask_seconds"] = [float(ask_seconds)] * k
        cols["timestamp"] = [now] * k
        cols["ask_info"] = [dumps(info, sort_keys=True)] * k
        return self.append(cols)[1]

    def read(self) -> pd.DataFrame:
        return read_run(self.run_dir)

    # ------------------------------------------------------------------ compaction
    def compact(self) -> Path | None:
        """Merge all parts into one (crash-safe: the merged part is written atomically before
        the small parts are removed; a reader de-duplicates in between). Returns its path.
        A file in ``parts/`` that the recorder did not name (a hand-made copy) has its rows merged
        and is moved to the quarantine, never deleted."""
        files = self.part_files()
        if len(files) <= 1:
            return files[0] if files else None
        read_run(self.run_dir)  # refuses foreign rows and evaluations recorded twice with different values
        raw = read_table(self.run_dir)
        assert raw is not None
        arrays = []
        for c in self.schema.columns:  # stay in arrow: NaN stays NaN, nulls stay null
            col = raw.column(c.name) if c.name in raw.column_names else pa.nulls(raw.num_rows, c.arrow_type)
            arrays.append(col.cast(c.arrow_type))
        table = pa.Table.from_arrays(arrays, schema=self.schema.arrow_schema)
        ids = np.asarray(table.column("eval_index").to_pylist(), dtype=np.int64)
        order = np.argsort(ids, kind="stable")
        _, first = np.unique(ids[order], return_index=True)
        table = table.take(pa.array(order[first]))
        path = self.parts_dir / f"{int(ids.min()):08d}-{int(ids.max()):08d}.parquet"
        buf = pa.BufferOutputStream()
        pq.write_table(table, buf)
        atomic_write_bytes(path, buf.getvalue().to_pybytes(), fsync=self.fsync)
        strays = [p for p in files if p != path and not is_part_name(p.name)]
        for p in files:
            if p != path and is_part_name(p.name):
                _silent_unlink(p)  # its rows are in the merged part
        if strays:  # a file the recorder did not write: its rows are merged, the file itself is kept aside
            folder = quarantine_folder(self.run_dir)
            moved = [{"file": str(p.relative_to(self.run_dir)), "reason": "not a part the recorder wrote (its rows "
                      "are merged)", "to": str(move_to_quarantine(self.run_dir, p, folder).relative_to(self.run_dir))}
                     for p in strays]
            meta = read_metadata(self.run_dir) if (self.run_dir / RUN_FILE).is_file() else None
            if meta is not None:
                self.update_metadata(quarantined=list(meta.get("quarantined") or []) + moved)
            warnings.warn(f"{self.parts_dir}: moved {', '.join(m['file'] for m in moved)} (not written by the "
                          f"recorder; its rows are in the merged part) to {folder}", RuntimeWarning, stacklevel=2)
        if self.fsync:
            fsync_dir(self.parts_dir)
        return path



