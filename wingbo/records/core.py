"""Run records: an append-only parquet journal with a declared schema (one row per evaluation).

A run directory holds (see the README, "Records and runs")::

    run.json         run metadata: config, seed, budget, problem and optimiser description,
                     package versions, start time, status (written atomically)
    schema.json      the declared columns (name, dtype, nullable, role, description)
    parts/           append-only parquet parts, one per completed evaluation (or chunk of a
                     batch), named ``<first eval_index>-<last eval_index>.parquet``
    checkpoint.pt    the optimiser's state for an exact resume (written by the runner)

Every write is atomic: a part is written to a hidden temporary file in ``parts/``, flushed
to disk and renamed into place with ``os.replace``; readers ignore hidden and temporary
files, so a killed process never leaves a half-written part behind that a reader would see.
Parts are validated against the declared schema before they are written
(``RecordValidationError`` names the row, the column and the value).

``read_run(run_dir)`` returns all samples as one ``pandas.DataFrame`` ordered by
``eval_index`` (duplicates dropped defensively, e.g. after an interrupted compaction).

Column vocabulary (``RecordSchema.for_problem``):

* bookkeeping: ``run_id, method, seed, eval_index, iteration, batch_position, batch_size,
  phase``;
* the design in the problem's display units (``problem.design_columns``; for the hover
  problem ``r0_mm, L_mm, C_R_mm, f_hz, phi_m_deg, theta_root_deg, theta_tip_deg, c_theta``)
  and in the unit cube (``u0 .. u{d-1}``, same order);
* generic outcomes: ``objective, penalized_objective, slack_<constraint>, feasible, failed,
  message``;
* the problem's extras (``Outcome.extras``; for the hover problem the ``OUTPUT_COLUMNS`` of
  ``wingbo evaluate``: ``p_star_w_per_g, lift_g, power_w, reynolds, slack_re, ...``);
  extras whose name equals a generic column (``feasible``, ``slack_lift``,
  ``penalized_objective`` for the hover problem) are recorded once, as the generic column;
* gradients (only in runs whose optimiser asks for them): ``grad_objective_u<j>``,
  ``grad_slack_<constraint>_u<j>``;
* timings: ``eval_seconds, ask_seconds, timestamp``; and ``ask_info`` (JSON).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from torch import Tensor

from wingbo._util.atomic_files import atomic_write_bytes, fsync_dir
from wingbo.errors import RecordsError, RecordValidationError
from wingbo.problems.base import Outcome, Problem

__all__ = [
    "Column",
    "RecordSchema",
    "RecordValidationError",
    "RecordsError",
    "RunRecorder",
    "read_run",
    "read_metadata",
    "read_schema",
    "is_run_dir",
    "summarize_run",
    "outcome_from_frame",
    "package_version",
    "package_versions",
    "utc_now_iso",
    "RUN_PACKAGES",
    "write_json_atomic",
    "atomic_write_bytes",
    "SCHEMA_VERSION",
    "RUN_FILE",
    "SCHEMA_FILE",
    "PARTS_DIR",
    "CHECKPOINT_FILE",
]

SCHEMA_VERSION = 1
RUN_FILE = "run.json"
SCHEMA_FILE = "schema.json"
PARTS_DIR = "parts"
CHECKPOINT_FILE = "checkpoint.pt"


# ---------------------------------------------------------------------------------------- dtypes
_ARROW_TYPES: dict[str, pa.DataType] = {
    "string": pa.string(),
    "int64": pa.int64(),
    "float64": pa.float64(),
    "bool": pa.bool_(),
    "timestamp": pa.timestamp("us", tz="UTC"),
}


def _pandas_dtype(dtype: str, nullable: bool) -> Any:
    """The pandas dtype ``read_run`` gives a column (nullable ints/bools use pandas' masked types)."""
    if dtype == "int64":
        return "Int64" if nullable else "int64"
    if dtype == "bool":
        return "boolean" if nullable else "bool"
    if dtype == "float64":
        return "float64"
    if dtype == "timestamp":
        return "datetime64[us, UTC]"
    return "str"


def _is_null(v: Any) -> bool:
    return v is None or v is pd.NA or v is pd.NaT


def _check_value(dtype: str, v: Any) -> str | None:
    """Why ``v`` is not a valid ``dtype`` value (None when it is)."""
    if dtype == "string":
        return None if isinstance(v, str) else f"expected a string, got {type(v).__name__}"
    if dtype == "int64":
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            return f"expected an integer, got {type(v).__name__}"
        return None if -(2**63) <= int(v) < 2**63 else "integer out of int64 range"
    if dtype == "float64":
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
            return f"expected a number, got {type(v).__name__}"
        return None
    if dtype == "bool":
        return None if isinstance(v, (bool, np.bool_)) else f"expected a bool, got {type(v).__name__}"
    if dtype == "timestamp":
        if isinstance(v, _dt.datetime) and v.tzinfo is not None:
            return None
        return f"expected a timezone-aware datetime, got {v!r}"
    return f"unknown dtype {dtype!r}"


@dataclass(frozen=True)
class Column:
    """One declared column.

    name: column name; dtype: one of ``string, int64, float64, bool, timestamp`` (UTC, us);
    nullable: whether a value may be missing (null); role: what the column is (``meta``,
    ``design``, ``unit``, ``outcome``, ``slack``, ``extra``, ``gradient``, ``timing``);
    lower/upper: optional inclusive range checked on write (NaN allowed only where
    ``allow_nan``); description: one line for the README and ``schema.json``.
    """

    name: str
    dtype: str
    nullable: bool = False
    role: str = "meta"
    description: str = ""
    lower: float | None = None
    upper: float | None = None
    allow_nan: bool = True

    def __post_init__(self) -> None:
        if self.dtype not in _ARROW_TYPES:
            raise ValueError(f"column {self.name!r}: unknown dtype {self.dtype!r}; use one of {sorted(_ARROW_TYPES)}")

    @property
    def arrow_type(self) -> pa.DataType:
        return _ARROW_TYPES[self.dtype]

    @property
    def pandas_dtype(self) -> Any:
        return _pandas_dtype(self.dtype, self.nullable)

    def problem(self, v: Any) -> str | None:
        """Why ``v`` is not acceptable in this column (None when it is)."""
        if _is_null(v):
            return None if self.nullable else "missing value in a non-nullable column"
        why = _check_value(self.dtype, v)
        if why or self.dtype not in ("int64", "float64"):
            return why
        x = float(v)
        if math.isnan(x):
            return None if self.allow_nan else "NaN not allowed"
        if self.lower is not None and not x >= self.lower:
            return f"must be >= {self.lower:g}"
        if self.upper is not None and not x <= self.upper:
            return f"must be <= {self.upper:g}"
        return None

    def to_json(self) -> dict[str, Any]:
        d = {"name": self.name, "dtype": self.dtype, "nullable": self.nullable, "role": self.role,
             "description": self.description}
        for k in ("lower", "upper"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        if not self.allow_nan:
            d["allow_nan"] = False
        return d

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "Column":
        return cls(**{k: d[k] for k in ("name", "dtype", "nullable", "role", "description", "lower", "upper",
                                        "allow_nan") if k in d})


def _c(name: str, dtype: str, description: str, **kw: Any) -> Column:
    return Column(name, dtype, description=description, **kw)


_META_HEAD = (
    _c("run_id", "string", "identifier of the run (one per run directory)"),
    _c("method", "string", "optimiser name (bo, bo-grad, cand, sobol, random, reference, ...)"),
    _c("seed", "int64", "the optimiser's seed"),
    _c("eval_index", "int64", "0-based index of the evaluation in the run (the row's key)", lower=0, allow_nan=False),
    _c("iteration", "int64", "0-based index of the ask that proposed the point", lower=0, allow_nan=False),
    _c("batch_position", "int64", "position of the point in its ask (0 .. batch_size - 1)", lower=0, allow_nan=False),
    _c("batch_size", "int64", "number of points that ask proposed (the last batch is truncated to the budget)",
       lower=1, allow_nan=False),
    _c("phase", "string", "proposal phase from the optimiser's last_ask_info (e.g. 'init'; '' if none)"),
)
_TAIL = (
    _c("eval_seconds", "float64", "wall time of the evaluation call that produced the row, divided by the number "
       "of points in that call [s]", role="timing", lower=0.0),
    _c("ask_seconds", "float64", "wall time of the ask that proposed the row's batch (same for the whole batch) [s]",
       role="timing", lower=0.0),
    _c("timestamp", "timestamp", "UTC time the row was recorded", role="timing"),
    _c("ask_info", "string", "the optimiser's last_ask_info for the batch, as JSON"),
)


@dataclass(frozen=True)
class RecordSchema:
    """The declared columns of a run's records.

    ``columns`` are in display order. ``extras_declared`` is False while the problem's extra
    outputs are not known yet (problems that do not declare ``extra_columns``): they are then
    declared once, from the first ``Outcome`` that carries extras, and fixed from then on.
    ``shadowed`` lists extras whose name equals a generic column (recorded only once).
    """

    columns: tuple[Column, ...]
    extras_declared: bool = True
    shadowed: tuple[str, ...] = ()
    dim: int = 0
    constraint_names: tuple[str, ...] = ()
    design_names: tuple[str, ...] = ()
    gradients: bool = False
    version: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        names = [c.name for c in self.columns]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"duplicate column name(s) {dup} in the record schema")
        object.__setattr__(self, "_by_name", {c.name: c for c in self.columns})

    # ------------------------------------------------------------------ construction
    @classmethod
    def for_problem(cls, problem: Problem, *, gradients: bool = False,
                    extras: Mapping[str, str] | None = None) -> "RecordSchema":
        """The schema of a run on ``problem``.

        Args:
            problem: gives ``dim``, ``constraint_names`` and the design columns
                (``problem.design_columns``, display units).
            gradients: add gradient columns (runs whose optimiser wants gradients).
            extras: ``{name: dtype}`` of the problem's extra outputs; default the problem's
                ``extra_columns`` attribute if it has one, else declared from the first
                ``Outcome`` with extras.
        """
        d = problem.dim
        design = tuple(problem.design_columns(torch.full((1, d), 0.5, dtype=torch.float64)).keys())
        cons = tuple(problem.constraint_names)
        cols: list[Column] = list(_META_HEAD)
        cols += [_c(n, "float64", "design variable in display units", role="design") for n in design]
        cols += [_c(f"u{j}", "float64", f"unit-cube coordinate of {design[j] if j < len(design) else j}",
                    role="unit", lower=0.0, upper=1.0, allow_nan=False) for j in range(d)]
        cols += [
            _c("objective", "float64", "the problem's objective (minimised; NaN where failed)", role="outcome"),
            _c("penalized_objective", "float64", "the problem's penalised objective (NaN where it defines none)",
               role="outcome"),
        ]
        cols += [_c(f"slack_{n}", "float64", f"slack of constraint {n!r} (>= 0 feasible; NaN where failed)",
                    role="slack") for n in cons]
        cols += [
            _c("feasible", "bool", "not failed, finite objective and every slack >= 0", role="outcome"),
            _c("failed", "bool", "the evaluation failed (outcomes NaN)", role="outcome"),
            _c("message", "string", "the evaluation's message ('' when fine)", role="outcome"),
        ]
        if gradients:
            cols += [_c(f"grad_objective_u{j}", "float64", f"d objective / d u{j}", nullable=True, role="gradient")
                     for j in range(d)]
            cols += [_c(f"grad_slack_{n}_u{j}", "float64", f"d slack_{n} / d u{j}", nullable=True, role="gradient")
                     for n in cons for j in range(d)]
        cols += list(_TAIL)
        schema = cls(tuple(cols), extras_declared=False, dim=d, constraint_names=cons, design_names=design,
                     gradients=gradients)
        if extras is None:
            extras = getattr(problem, "extra_columns", None)
        if extras is not None:
            schema = schema.with_extras(extras)
        return schema

    def with_extras(self, extras: Mapping[str, str]) -> "RecordSchema":
        """Declare the extra outputs ``{name: dtype}`` (nullable; inserted before the gradients)."""
        if self.extras_declared:
            raise RecordsError("the extras of this schema are already declared")
        generic = set(self.names)
        shadowed = tuple(n for n in extras if n in generic)
        from wingbo.problems.hover import OUTPUT_COLUMNS  # the shared vocabulary of output names (descriptions only)

        new = [Column(n, str(t), nullable=True, role="extra",
                      description=OUTPUT_COLUMNS.get(n, "problem output (Outcome.extras)"))
               for n, t in extras.items() if n not in generic]
        cols = list(self.columns)
        at = next((i for i, c in enumerate(cols) if c.role in ("gradient", "timing")), len(cols))
        return replace(self, columns=tuple(cols[:at] + new + cols[at:]), extras_declared=True, shadowed=shadowed)

    @staticmethod
    def extras_dtypes(outcome: Outcome) -> dict[str, str]:
        """``{name: dtype}`` of an Outcome's extras (bool, int64 or float64)."""
        out = {}
        for k, v in outcome.extras.items():
            t = torch.as_tensor(v)
            if t.dtype == torch.bool:
                out[k] = "bool"
            elif not t.is_floating_point() and not t.is_complex():
                out[k] = "int64"
            elif t.is_floating_point():
                out[k] = "float64"
            else:
                raise RecordValidationError(f"extra output {k!r} has unsupported dtype {t.dtype}")
        return out

    # ------------------------------------------------------------------ access
    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns)

    def __getitem__(self, name: str) -> Column:
        return self._by_name[name]  # type: ignore[attr-defined]

    def __contains__(self, name: object) -> bool:
        return name in self._by_name  # type: ignore[attr-defined]

    def role(self, role: str) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns if c.role == role)

    @property
    def arrow_schema(self) -> pa.Schema:
        return pa.schema([pa.field(c.name, c.arrow_type, nullable=c.nullable) for c in self.columns])

    @property
    def pandas_dtypes(self) -> dict[str, Any]:
        return {c.name: c.pandas_dtype for c in self.columns}

    # ------------------------------------------------------------------ validation
    def validate(self, columns: Mapping[str, Sequence[Any]]) -> int:
        """Check columnar rows ``{name: values}`` against the schema; return the row count.

        Raises ``RecordValidationError`` naming the first bad row, column and value: unknown
        or missing columns, unequal lengths, wrong types, nulls in non-nullable columns,
        values out of range (unit-cube coordinates, indices, timings), a failed row marked
        feasible, or a repeated ``eval_index``.
        """
        unknown = [k for k in columns if k not in self]
        if unknown:
            raise RecordValidationError(f"unknown column(s) {unknown}; the schema declares {list(self.names)}")
        missing = [c.name for c in self.columns if c.name not in columns and not c.nullable]
        if missing:
            raise RecordValidationError(f"missing column(s) {missing}")
        lengths = {k: len(v) for k, v in columns.items()}
        if len(set(lengths.values())) > 1:
            raise RecordValidationError(f"columns have different lengths: {lengths}")
        n = next(iter(lengths.values()), 0)
        ids = list(columns.get("eval_index", [None] * n))

        def where(i: int) -> str:
            e = ids[i] if i < len(ids) else None
            return f"row {i}" + (f" (eval_index {e})" if isinstance(e, (int, np.integer)) else "")

        for c in self.columns:
            if c.name not in columns:
                continue
            for i, v in enumerate(columns[c.name]):
                why = c.problem(v)
                if why:
                    raise RecordValidationError(
                        f"bad record {where(i)}: column {c.name!r} ({c.dtype}{', nullable' if c.nullable else ''}) "
                        f"got {v!r}: {why}")
        if "failed" in columns and "feasible" in columns:
            for i, (f, ok) in enumerate(zip(columns["failed"], columns["feasible"])):
                if f and ok:
                    raise RecordValidationError(f"bad record {where(i)}: a failed row cannot be feasible")
        if len(set(ids)) != len(ids):
            raise RecordValidationError(f"repeated eval_index in one write: {ids}")
        return n

    def to_table(self, columns: Mapping[str, Sequence[Any]]) -> pa.Table:
        """Validate and build an arrow table with every declared column (missing nullable ones null)."""
        n = self.validate(columns)
        arrays = []
        for c in self.columns:
            vals = columns.get(c.name, [None] * n)
            vals = [None if _is_null(v) else v for v in vals]
            if c.dtype == "float64":
                vals = [None if v is None else float(v) for v in vals]
            elif c.dtype == "int64":
                vals = [None if v is None else int(v) for v in vals]
            elif c.dtype == "bool":
                vals = [None if v is None else bool(v) for v in vals]
            arrays.append(pa.array(vals, type=c.arrow_type))
        return pa.Table.from_arrays(arrays, schema=self.arrow_schema)

    def to_pandas(self, table: pa.Table) -> pd.DataFrame:
        """An arrow table of parts -> DataFrame with every declared column in the declared dtypes."""
        return self.conform(table.to_pandas())

    def conform(self, df: pd.DataFrame, columns: Sequence[str] | None = None) -> pd.DataFrame:
        """Every declared column (or only ``columns``), in order and in the declared pandas
        dtype (missing ones null); with ``columns=None`` columns the schema does not declare
        (from an older schema) are kept at the end."""
        out = {}
        wanted = self.columns if columns is None else tuple(self[c] for c in columns)
        for c in wanted:
            if c.name in df.columns:
                s = df[c.name]
            else:
                s = pd.Series([None] * len(df), index=df.index, dtype="object")
            out[c.name] = s.astype(c.pandas_dtype) if str(s.dtype) != str(c.pandas_dtype) else s
        if columns is None:
            for k in df.columns:
                if k not in self:
                    out[k] = df[k]
        return pd.DataFrame(out, index=df.index)

    @property
    def outcome_columns(self) -> tuple[str, ...]:
        """The columns ``outcome_from_frame`` reads (plus ``batch_position``)."""
        return tuple(c.name for c in self.columns if c.role in ("outcome", "slack", "extra", "gradient")) + (
            "batch_position",)

    # ------------------------------------------------------------------ serialisation
    def to_json(self) -> dict[str, Any]:
        return {"version": self.version, "dim": self.dim, "constraint_names": list(self.constraint_names),
                "design_names": list(self.design_names), "gradients": self.gradients,
                "extras_declared": self.extras_declared, "shadowed": list(self.shadowed),
                "columns": [c.to_json() for c in self.columns]}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "RecordSchema":
        return cls(tuple(Column.from_json(c) for c in d["columns"]), extras_declared=bool(d["extras_declared"]),
                   shadowed=tuple(d.get("shadowed", ())), dim=int(d["dim"]),
                   constraint_names=tuple(d["constraint_names"]), design_names=tuple(d["design_names"]),
                   gradients=bool(d.get("gradients", False)), version=int(d.get("version", SCHEMA_VERSION)))

    def same_layout(self, other: "RecordSchema") -> bool:
        """Whether two schemas describe the same problem layout (ignores the extras)."""
        return (self.dim, self.constraint_names, self.design_names, self.gradients) == (
            other.dim, other.constraint_names, other.design_names, other.gradients)


# ---------------------------------------------------------------------------------------- files
def _silent_unlink(path: str | os.PathLike) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.ndarray, Tensor)):
        return obj.tolist()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def to_jsonable(obj: Any) -> Any:
    """A JSON round trip of ``obj`` (tuples -> lists, unknown objects -> str); for comparisons."""
    return json.loads(json.dumps(obj, default=_json_default, sort_keys=True))


def write_json_atomic(path: str | os.PathLike, obj: Any, fsync: bool = True) -> None:
    text = json.dumps(obj, default=_json_default, indent=2, sort_keys=False) + "\n"
    atomic_write_bytes(path, text.encode(), fsync=fsync)


#: the packages whose versions a run's metadata records
RUN_PACKAGES = ("wingbo", "torch", "botorch", "gpytorch", "numpy", "pandas", "pyarrow", "scipy", "tqdm")


def package_version(name: str) -> str | None:
    """The installed version of ``name`` (None where not installed)."""
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def package_versions(names: Sequence[str] = RUN_PACKAGES) -> dict[str, str | None]:
    """Versions of ``names`` (None where not installed) and of Python."""
    out: dict[str, str | None] = {name: package_version(name) for name in names}
    out["python"] = sys.version.split()[0]
    return out


def utc_now_iso() -> str:
    """The current UTC time, ISO 8601 to the second (the timestamps of metadata and cards)."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# ---------------------------------------------------------------------------------------- reading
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


def _part_files(run_dir: Path) -> list[Path]:
    """Finished parts, in name order; hidden/temporary files (``.*``) are ignored."""
    parts = run_dir / PARTS_DIR
    if not parts.is_dir():
        return []
    return sorted(p for p in parts.iterdir()
                  if p.is_file() and p.suffix == ".parquet" and not p.name.startswith("."))


def _read_table(run_dir: Path) -> pa.Table | None:
    tables = []
    for p in _part_files(run_dir):
        try:
            tables.append(pq.read_table(p))
        except (pa.ArrowException, OSError) as exc:
            raise RecordsError(f"{p}: unreadable record part ({exc}); move it away to continue") from None
    if not tables:
        return None
    return pa.concat_tables(tables, promote_options="default")


def read_run(run_dir: str | os.PathLike) -> pd.DataFrame:
    """All samples of a run, one row per evaluation, ordered by ``eval_index``.

    Columns: see the module docstring and the README ("Records and runs"); the hover
    problem's outputs carry the names of ``wingbo evaluate`` (``p_star_w_per_g``,
    ``lift_g``, ``feasible``, ...). Rows are de-duplicated on ``eval_index`` (first part
    wins). An empty run gives an empty frame with the declared columns.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RecordsError(f"{run_dir}: no such run directory")
    schema = read_schema(run_dir)
    table = _read_table(run_dir)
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
        df = df.sort_values("eval_index", kind="stable").drop_duplicates("eval_index", keep="first")
    return df.reset_index(drop=True)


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
    obj_grad = slack_grad = None
    if schema.gradients:
        d, m = schema.dim, len(schema.constraint_names)
        obj_grad = torch.stack([f64(f"grad_objective_u{j}") for j in range(d)], -1)
        if m:
            slack_grad = torch.stack([torch.stack([f64(f"grad_slack_{c}_u{j}") for j in range(d)], -1)
                                      for c in schema.constraint_names], 1)
        else:
            slack_grad = torch.empty(n, 0, d, dtype=torch.float64)
    return Outcome(objective, slacks, failed, messages, penalized, extras, obj_grad, slack_grad)


# ---------------------------------------------------------------------------------------- writing
class RunRecorder:
    """Writes one run's records: metadata, schema and append-only parquet parts.

    Args:
        run_dir: the run directory (created if needed).
        schema: the declared columns (``RecordSchema.for_problem``); on an existing run the
            stored schema is used and must describe the same problem layout.
        run_id, method, seed: constant columns of every row.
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
        return _part_files(self.run_dir)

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
            self.schema = self.schema.with_extras(RecordSchema.extras_dtypes(outcome))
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
            if outcome.slack_grad is not None:
                g = outcome.slack_grad.double().reshape(k, len(self.schema.constraint_names), self.schema.dim).numpy()
                for i, name in enumerate(self.schema.constraint_names):
                    for j in range(self.schema.dim):
                        cols[f"grad_slack_{name}_u{j}"] = g[:, i, j].tolist()
        cols["eval_seconds"] = [float(eval_seconds)] * k
        cols["ask_seconds"] = [float(ask_seconds)] * k
        cols["timestamp"] = [now] * k
        cols["ask_info"] = [json.dumps(info, default=_json_default, sort_keys=True)] * k
        return self.append(cols)[1]

    def read(self) -> pd.DataFrame:
        return read_run(self.run_dir)

    # ------------------------------------------------------------------ compaction
    def compact(self) -> Path | None:
        """Merge all parts into one (crash-safe: the merged part is written atomically before
        the small parts are removed; a reader de-duplicates in between). Returns its path."""
        files = self.part_files()
        if len(files) <= 1:
            return files[0] if files else None
        raw = _read_table(self.run_dir)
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
        for p in files:
            if p != path:
                _silent_unlink(p)
        if self.fsync:
            fsync_dir(self.parts_dir)
        return path



# ---------------------------------------------------------------------------------------- summaries
def summarize_run(run_dir: str | os.PathLike) -> dict[str, Any]:
    """One line of ``wingbo runs``: method, seed, evaluations, feasible fraction, the best
    feasible objective and its design, and the mean time per iteration (ask + evaluations)."""
    meta = read_metadata(run_dir)
    df = read_run(run_dir)
    schema = read_schema(run_dir)
    n = len(df)
    out: dict[str, Any] = {
        "run_dir": str(run_dir), "run_id": meta.get("run_id"), "method": meta.get("method"),
        "seed": meta.get("seed"), "budget": meta.get("budget"), "evaluations": n, "status": meta.get("status"),
        "problem": (meta.get("problem") or {}).get("name"),
        "feasible_fraction": float(df["feasible"].mean()) if n else math.nan,
        "failed": int(df["failed"].sum()) if n else 0,
        "best_objective": math.nan, "best_eval_index": None, "design": {},
        "seconds_per_iteration": math.nan,
    }
    if n:
        ok = df[df["feasible"] & np.isfinite(df["objective"].to_numpy(dtype=float))]
        if len(ok):
            best = ok.loc[ok["objective"].idxmin()]
            out["best_objective"] = float(best["objective"])
            out["best_eval_index"] = int(best["eval_index"])
            names = schema.design_names if schema is not None else ()
            out["design"] = {k: float(best[k]) for k in names}
        per_iter = df.groupby("iteration").agg(ask=("ask_seconds", "first"), ev=("eval_seconds", "sum"))
        out["seconds_per_iteration"] = float((per_iter["ask"] + per_iter["ev"]).mean())
    return out
