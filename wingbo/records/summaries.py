"""Summaries of recorded runs: the best feasible row, the best-so-far curve, one line per run.

The one home of "best feasible objective": the runner's summary, ``wingbo runs``, the
comparison's tables and figures and the convergence notebook all use these. For a
multi-objective run (the records' ``objective_<name>`` columns) the summary's measure is the
hypervolume of the feasible front (``front_hypervolume``), with the log10 hypervolume regret
where the problem's ``max_hypervolume`` is known.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
import pandas as pd
import torch

from wingbo.records.reader import read_metadata, read_run, read_schema

__all__ = ["feasible_mask", "best_feasible_row", "best_so_far", "objective_matrix", "front_hypervolume",
           "summarize_run"]


def feasible_mask(df: pd.DataFrame, objective: str = "objective") -> np.ndarray:
    """``n`` bool: rows that are feasible with a finite objective."""
    obj = df[objective].to_numpy(dtype=float) if len(df) else np.empty(0)
    return df["feasible"].to_numpy(dtype=bool) & np.isfinite(obj) if len(df) else np.zeros(0, dtype=bool)


def best_feasible_row(df: pd.DataFrame, objective: str = "objective") -> pd.Series | None:
    """The feasible row with the lowest finite ``objective`` (the first of ties), or None."""
    ok = df[feasible_mask(df, objective)]
    if not len(ok):
        return None
    return ok.loc[ok[objective].idxmin()]


def best_so_far(df: pd.DataFrame, objective: str = "objective") -> np.ndarray:
    """Best feasible objective after each row, in row order (``inf`` before the first feasible
    row): ``n`` floats."""
    if not len(df):
        return np.empty(0)
    obj = df[objective].to_numpy(dtype=float)
    return np.minimum.accumulate(np.where(feasible_mask(df, objective), obj, np.inf))


def objective_matrix(df: pd.DataFrame, objective_names: tuple[str, ...] | list[str]) -> np.ndarray:
    """``n x k``: the records' ``objective_<name>`` columns of a multi-objective run (NaN where failed)."""
    return np.stack([df[f"objective_{n}"].to_numpy(dtype=float) for n in objective_names], -1) if len(df) \
        else np.empty((0, len(objective_names)))


def front_hypervolume(df: pd.DataFrame, objective_names: tuple[str, ...] | list[str],
                      reference: tuple[float, ...] | list[float] | None,
                      max_hypervolume: float | None = None) -> tuple[float, float]:
    """(hypervolume, log10 hypervolume regret) of the feasible rows of a multi-objective run's
    records w.r.t. ``reference`` (``k`` values; ``wingbo.optim.pareto.hypervolume``); NaN for the
    hypervolume without a reference and for the regret without ``max_hypervolume``."""
    if reference is None:
        return math.nan, math.nan
    from wingbo.optim.pareto import hypervolume, log_hypervolume_regret

    Y = objective_matrix(df, objective_names)
    ok = df["feasible"].to_numpy(dtype=bool) & np.isfinite(Y).all(-1) if len(df) else np.zeros(0, dtype=bool)
    hv = hypervolume(torch.tensor(Y, dtype=torch.float64), reference, torch.tensor(ok)) if len(df) else 0.0
    regret = math.nan if max_hypervolume is None else log_hypervolume_regret(hv, float(max_hypervolume))
    return hv, regret


def missing_evaluations(df) -> list[tuple[int, int]]:
    """Gaps in a run's ``eval_index`` (a run records ``0 .. n-1``): ``[(first, last), ...]`` of
    the missing ranges below the largest recorded index (empty for a healthy run)."""
    if not len(df):
        return []
    ids = np.unique(df["eval_index"].to_numpy(dtype=np.int64))
    present = np.zeros(int(ids.max()) + 1, dtype=bool)
    present[ids[ids >= 0]] = True
    gaps, start = [], None
    for i, ok in enumerate(present.tolist()):
        if not ok and start is None:
            start = i
        elif ok and start is not None:
            gaps.append((start, i - 1))
            start = None
    return gaps


def summarize_run(run_dir: str | os.PathLike) -> dict[str, Any]:
    """One line of ``wingbo runs``: method, seed, evaluations, feasible fraction, the best
    feasible objective and its design, the mean time per iteration (ask + evaluations), and
    ``missing``: the gaps in its eval_index (``missing_evaluations``); for a multi-objective
    run ``objectives`` (names), ``hypervolume`` and ``log_hypervolume_regret``
    (``front_hypervolume``, with the reference point and maximum stored in ``run.json``), NaN
    for a one-objective run."""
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
        "seconds_per_iteration": math.nan, "stop_reason": meta.get("stop_reason"),
        "missing": missing_evaluations(df),
        "objectives": list(schema.objective_names) if schema is not None else [],
        "hypervolume": math.nan, "log_hypervolume_regret": math.nan,
    }
    if out["objectives"]:
        out["hypervolume"], out["log_hypervolume_regret"] = front_hypervolume(
            df, out["objectives"], meta.get("hypervolume_reference"), meta.get("max_hypervolume"))
    if n:
        best = best_feasible_row(df)
        if best is not None:
            out["best_objective"] = float(best["objective"])
            out["best_eval_index"] = int(best["eval_index"])
            names = schema.design_names if schema is not None else ()
            out["design"] = {k: float(best[k]) for k in names}
        per_iter = df.groupby("iteration").agg(ask=("ask_seconds", "first"), ev=("eval_seconds", "sum"))
        out["seconds_per_iteration"] = float((per_iter["ask"] + per_iter["ev"]).mean())
    return out
