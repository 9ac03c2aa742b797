"""Reading run directories: metadata, schema, parts -> one DataFrame; outcomes for ``tell``.

A run directory holds (see ``docs/records_and_runner.md``)::

    run.json         run metadata: config, seed, budget, problem and optimiser description,
                     package versions, start time, status, stop reason (written atomically)
    schema.json      the declared columns (name, dtype, nullable, role, description)
    parts/           append-only parquet parts, one per completed evaluation (or chunk of a
                     batch), named ``<first eval_index>-<last eval_index>.parquet``
    checkpoint.pt    the optimiser's state for an exact resume (written by the runner)

Readers ignore hidden and temporary files, so a killed writer never leaves a half-written
part behind that a reader would see.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import torch
from torch import Tensor

from wingbo.errors import RecordsError, first_line
from wingbo.problems.base import Outcome
from wingbo.records.schema import RecordSchema

__all__ = ["repair_hint", "RUN_FILE", "SCHEMA_FILE", "PARTS_DIR", "CHECKPOINT_FILE", "is_run_dir", "read_metadata", "read_schema",
           "part_files", "is_part_name", "run_identity", "foreign_rows", "read_table", "read_run", "outcome_from_frame"]

RUN_FILE = "run.json"
SCHEMA_FILE = "schema.json"
PARTS_DIR = "parts"
CHECKPOINT_FILE = "checkpoint.pt"


def repair_hint(run_dir: str | os.PathLike) -> str:
    """What to do about a damaged run directory (the end of every such error message)."""
    return (f"to keep its consistent records and resume from there, run: wingbo runs repair {run_dir} "
            "(wingbo.records.repair_run; damaged files are moved to its quarantine/ folder, nothing is deleted)")


def is_run_dir(path: str | os.PathLike) -> bool:
    return (Path(path) / RUN_FILE).is_file()


def read_metadata(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The run metadata (``run.json``)."""
    path = Path(run_dir) / RUN_FILE
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise RecordsError(f"{run_dir}: not a wingbo run directory (no {RUN_FILE})") from None
    except json.JSONDecodeError as exc:
        raise RecordsError(f"{path}: unreadable run metadata ({exc})") from None


def read_schema(run_dir: str | os.PathLike) -> RecordSchema | None:
    path = Path(run_dir) / SCHEMA_FILE
    if not path.is_file():
        return None
    try:
        return RecordSchema.from_json(json.loads(path.read_text()))
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise RecordsError(f"{path}: unreadable record schema ({exc})") from None


#: the name of a part the recorder writes: ``<first eval_index>-<last eval_index>.parquet``
PART_NAME = re.compile(r"^\d{8}-\d{8}\.parquet$")


def is_part_name(name: str) -> bool:
    """Whether ``name`` is a name the recorder gives its parts (others are strays: a copy made by
    hand, a file from elsewhere; they are read if their rows are the run's, and quarantined when the
    parts are merged)."""
    return bool(PART_NAME.match(name))


def run_identity(run_dir: str | os.PathLike) -> str | None:
    """The run id stored in ``run.json`` (None when there is no readable metadata or no id)."""
    try:
        meta = read_metadata(run_dir)
    except RecordsError:
        return None
    rid = meta.get("run_id")
    return str(rid) if rid is not None else None


def foreign_rows(table: pa.Table, run_id: str | None) -> str | None:
    """The first run id in ``table``'s ``run_id`` column that is not ``run_id`` (None when every row
    is the run's, or when there is nothing to compare)."""
    if run_id is None or "run_id" not in table.column_names or table.num_rows == 0:
        return None
    ids = set(pc.unique(table.column("run_id")).to_pylist())
    others = sorted(str(i) for i in ids if i != run_id)
    return others[0] if others else None


def part_files(run_dir: Path) -> list[Path]:
    """Finished parts, the recorder's in name order, then any stray ``.parquet`` file (so that a
    row the recorder wrote wins over a copy); hidden/temporary files (``.*``) are ignored."""
    parts = Path(run_dir) / PARTS_DIR
    if not parts.is_dir():
        return []
    return sorted((p for p in parts.iterdir() if p.is_file() and p.suffix == ".parquet" and not p.name.startswith(".")),
                  key=lambda p: (not is_part_name(p.name), p.name))


def read_table(run_dir: Path, run_id: str | None = None) -> pa.Table | None:
    """Every part of ``run_dir`` as one arrow table (None when there is none). A part whose rows
    carry another run id than ``run_id`` (default: the one in ``run.json``) is refused
    (``RecordsError`` with the repair hint): a file copied in from another run never mixes
    with the run's own rows."""
    run_id = run_identity(run_dir) if run_id is None else run_id
    tables = []
    for p in part_files(run_dir):
        try:
            table = pq.read_table(p)
        except (pa.ArrowException, OSError) as exc:
            raise RecordsError(f"{p}: unreadable record part ({first_line(exc)}); {repair_hint(run_dir)}") from None
        other = foreign_rows(table, run_id)
        if other is not None:
            raise RecordsError(f"{p}: rows of another run ({other}), not of this one ({run_id}); "
                               f"{repair_hint(run_dir)}")
        tables.append(table)
    if not tables:
        return None
    return pa.concat_tables(tables, promote_options="default")


def read_run(run_dir: str | os.PathLike) -> pd.DataFrame:
    """All samples of a run, one row per evaluation, ordered by ``eval_index``.

    Columns: see the module docstring and docs/records_and_runner.md; the hover
    problem's outputs carry the names of ``wingbo evaluate`` (``p_star_w_per_g``,
    ``lift_g``, ``feasible``, ...). Rows are de-duplicated on ``eval_index`` (first part
    wins). An empty run gives an empty frame with the declared columns.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RecordsError(f"{run_dir}: no such run directory")
    schema = read_schema(run_dir)
    table = read_table(run_dir)
    if schema is None:
        if table is None:
            if not is_run_dir(run_dir):
                raise RecordsError(f"{run_dir}: not a wingbo run directory (no {RUN_FILE})")
            return pd.DataFrame()
        df = table.to_pandas()
    elif table is None:
        df = pd.DataFrame({c.name: pd.Series([], dtype=c.pandas_dtype) for c in schema.columns})
    else:
        df = schema.to_pandas(table)
    if "eval_index" in df.columns and len(df):
        df = df.sort_values("eval_index", kind="stable")
        _check_duplicates(df, run_dir)
        df = df.drop_duplicates("eval_index", keep="first")
    return df.reset_index(drop=True)


def _check_duplicates(df: pd.DataFrame, run_dir: Path) -> None:
    """Rows recorded twice (a merge interrupted between its write and its clean-up, a part copied
    by hand) must agree on the point and its objective; otherwise ``RecordsError``."""
    dup = df["eval_index"].duplicated(keep=False)
    if not dup.any():
        return
    cols = [c for c in df.columns if c.startswith("u") and c[1:].isdigit()] + ["objective"]
    rows = df.loc[dup, ["eval_index", *[c for c in cols if c in df.columns]]]
    vals = rows.drop(columns="eval_index").to_numpy(dtype=np.float64, na_value=np.nan)
    first = rows.groupby("eval_index", sort=False).transform("first").to_numpy(dtype=np.float64, na_value=np.nan)
    differ = ~((vals == first) | (np.isnan(vals) & np.isnan(first))).all(axis=1)
    if differ.any():
        i = int(rows["eval_index"].to_numpy()[np.flatnonzero(differ)[0]])
        raise RecordsError(f"{run_dir}: evaluation {i} is recorded twice with different values; "
                           f"{repair_hint(run_dir)}")


def outcome_from_frame(rows: pd.DataFrame, schema: RecordSchema) -> Outcome:
    """Rebuild the ``Outcome`` of recorded rows (in the frame's order) for ``Optimizer.tell``.

    The runner tells every batch through this function, both in a fresh run and after a
    resume, so that an optimiser sees bit-identical outcomes either way. ``penalized`` is
    None when every value is NaN; an extra is included when it is a float (NaN where
    missing) or when a bool/int extra has no missing values; gradients are included when
    the run records them (NaN where missing).
    """
    n = len(rows)
    def f64(name: str) -> Tensor:
        return torch.from_numpy(np.array(rows[name].to_numpy(dtype=np.float64, na_value=np.nan), copy=True))

    objective = f64("objective")
    slacks = (torch.stack([f64(f"slack_{c}") for c in schema.constraint_names], -1) if schema.constraint_names
              else torch.empty(n, 0, dtype=torch.float64))
    failed = torch.from_numpy(np.array(rows["failed"].to_numpy(dtype=bool), copy=True))
    messages = tuple(str(m) for m in rows["message"].tolist())
    pen = f64("penalized_objective")
    penalized = None if n and bool(torch.isnan(pen).all()) else pen
    extras: dict[str, Tensor] = {}
    for c in schema.columns:
        if c.role != "extra":
            continue
        s = rows[c.name]
        if c.dtype == "float64":
            extras[c.name] = f64(c.name)
        elif not s.isna().any():
            extras[c.name] = torch.from_numpy(np.array(s.to_numpy(dtype=bool if c.dtype == "bool" else np.int64),
                                                       copy=True))
    objectives = objectives_grad = None
    if schema.objective_names:
        objectives = torch.stack([f64(f"objective_{c}") for c in schema.objective_names], -1)
    obj_grad = slack_grad = None
    if schema.gradients:
        d, m = schema.dim, len(schema.constraint_names)
        obj_grad = torch.stack([f64(f"grad_objective_u{j}") for j in range(d)], -1)
        if schema.objective_names:
            objectives_grad = torch.stack([torch.stack([f64(f"grad_objective_{c}_u{j}") for j in range(d)], -1)
                                           for c in schema.objective_names], 1)
        if m:
            slack_grad = torch.stack([torch.stack([f64(f"grad_slack_{c}_u{j}") for j in range(d)], -1)
                                      for c in schema.constraint_names], 1)
        else:
            slack_grad = torch.empty(n, 0, d, dtype=torch.float64)
    return Outcome(objective, slacks, failed, messages, penalized, extras, obj_grad, slack_grad, objectives,
                   objectives_grad)


