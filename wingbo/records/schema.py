"""The declared columns of a run's records (``RecordSchema``), validated on every write.

Column vocabulary (``RecordSchema.for_problem``):

* bookkeeping: ``run_id, method, seed, eval_index, iteration, batch_position, batch_size,
  phase``;
* the design in the problem's display units (``problem.design_columns``; for the hover
  problem ``r0_mm, L_mm, C_R_mm, f_hz, phi_m_deg, theta_root_deg, theta_tip_deg, c_theta``)
  and in the unit cube (``u0 .. u{d-1}``, same order; the same naming as datasets);
* generic outcomes: ``objective, penalized_objective, slack_<constraint>, feasible, failed,
  message``; a multi-objective problem adds ``objective_<name>`` for each of its objectives
  (``objective`` is then the first of them);
* the problem's extras (``Outcome.extras``, described by ``problem.column_descriptions``; for
  the hover problem the output columns of ``wingbo evaluate``: ``p_star_w_per_g, lift_g,
  power_w, reynolds, slack_re, ...``); extras whose name equals a generic column
  (``feasible``, ``slack_lift``, ``penalized_objective`` for the hover problem) are recorded
  once, as the generic column;
* gradients (only in runs whose optimiser asks for them): ``grad_objective_u<j>``,
  ``grad_slack_<constraint>_u<j>`` (and ``grad_objective_<name>_u<j>`` per objective of a
  multi-objective problem);
* timings: ``eval_seconds, ask_seconds, timestamp``; and ``ask_info`` (JSON).
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, replace
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
import pyarrow as pa
import torch

from wingbo.errors import RecordsError, RecordValidationError
from wingbo.problems.base import Outcome, Problem

__all__ = ["Column", "RecordSchema", "SCHEMA_VERSION"]

SCHEMA_VERSION = 1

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
    ``allow_nan``); description: one line for the documentation and ``schema.json``.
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
    objective_names: tuple[str, ...] = ()  # a multi-objective problem's objectives; () for one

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
        objs = tuple(getattr(problem, "objective_names", ("objective",)))
        cols: list[Column] = list(_META_HEAD)
        cols += [_c(n, "float64", "design variable in display units", role="design") for n in design]
        cols += [_c(f"u{j}", "float64", f"unit-cube coordinate of {design[j] if j < len(design) else j}",
                    role="unit", lower=0.0, upper=1.0, allow_nan=False) for j in range(d)]
        cols += [
            _c("objective", "float64", "the problem's objective (minimised; NaN where failed)"
               + ("; its first objective" if len(objs) > 1 else ""), role="outcome"),
        ]
        cols += [_c(f"objective_{n}", "float64", f"objective {n!r} (minimised; NaN where failed)"
                    + (f": {problem.column_descriptions[n]}" if n in problem.column_descriptions else ""),
                    role="outcome") for n in (objs if len(objs) > 1 else ())]
        cols += [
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
            cols += [_c(f"grad_objective_{n}_u{j}", "float64", f"d objective_{n} / d u{j}", nullable=True,
                        role="gradient") for n in (objs if len(objs) > 1 else ()) for j in range(d)]
            cols += [_c(f"grad_slack_{n}_u{j}", "float64", f"d slack_{n} / d u{j}", nullable=True, role="gradient")
                     for n in cons for j in range(d)]
        cols += list(_TAIL)
        schema = cls(tuple(cols), extras_declared=False, dim=d, constraint_names=cons, design_names=design,
                     gradients=gradients, objective_names=objs if len(objs) > 1 else ())
        if extras is None:
            extras = getattr(problem, "extra_columns", None)
        if extras is not None:
            schema = schema.with_extras(extras, problem.column_descriptions)
        return schema

    def with_extras(self, extras: Mapping[str, str], descriptions: Mapping[str, str] | None = None) -> "RecordSchema":
        """Declare the extra outputs ``{name: dtype}`` (nullable; inserted before the gradients);
        ``descriptions``: one line per name (the problem's ``column_descriptions``)."""
        if self.extras_declared:
            raise RecordsError("the extras of this schema are already declared")
        generic = set(self.names)
        shadowed = tuple(n for n in extras if n in generic)
        descriptions = descriptions or {}
        new = [Column(n, str(t), nullable=True, role="extra",
                      description=descriptions.get(n, "problem output (Outcome.extras)"))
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
                **({"objective_names": list(self.objective_names)} if self.objective_names else {}),
                "columns": [c.to_json() for c in self.columns]}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "RecordSchema":
        return cls(tuple(Column.from_json(c) for c in d["columns"]), extras_declared=bool(d["extras_declared"]),
                   shadowed=tuple(d.get("shadowed", ())), dim=int(d["dim"]),
                   constraint_names=tuple(d["constraint_names"]), design_names=tuple(d["design_names"]),
                   gradients=bool(d.get("gradients", False)), version=int(d.get("version", SCHEMA_VERSION)),
                   objective_names=tuple(d.get("objective_names", ())))

    def same_layout(self, other: "RecordSchema") -> bool:
        """Whether two schemas describe the same problem layout (ignores the extras)."""
        return (self.dim, self.constraint_names, self.design_names, self.gradients, self.objective_names) == (
            other.dim, other.constraint_names, other.design_names, other.gradients, other.objective_names)


