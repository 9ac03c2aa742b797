"""Summaries, tables and figures of an optimiser comparison, from its run records.

``summarize_runs`` (one row per run), ``summarize`` (one row per method),
``convergence_frames``, ``write_outputs`` (summary.md/.csv, runs.csv, comparison.json and the
figures). Everything is read back from the parquet records, so ``wingbo compare --report-only``
redraws a report without running anything.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from wingbo._util.atomic_files import atomic_write_text
from wingbo._util.data import DATA_DIR
from wingbo._util.jsonio import jsonable
from wingbo.jobs.compare.config import CompareConfig, run_dir_for
from wingbo.errors import ConfigError
from wingbo._util.provenance import package_versions, utc_now_iso
from wingbo.records import best_so_far, is_run_dir, read_metadata, read_run, read_schema

__all__ = ["summarize", "summarize_runs", "convergence_frames", "load_reference", "write_outputs",
           "summary_markdown", "REACH_TOLERANCES", "DEFAULT_REFERENCE_PATH", "END_ITERATIONS"]

REACH_TOLERANCES: tuple[float, ...] = (1e-2, 5e-3, 1e-3)
#: where ``experiments/find_reference_optimum.py`` writes the model's true optimum
DEFAULT_REFERENCE_PATH = DATA_DIR / "reference_optimum.json"
#: asks at the end of a run whose median is "time per iteration at the end of the budget"
END_ITERATIONS = 10



# ============================================================================ reference
def load_reference(config: CompareConfig) -> tuple[float | None, str]:
    """(P*_ref or None, a note saying where it comes from or why regret is omitted)."""
    ref = config.reference
    if ref is None or (isinstance(ref, str) and ref.lower() in ("none", "off", "")):
        return None, "no reference optimum (reference = none): regret panels and columns are omitted"
    if isinstance(ref, (int, float)):
        return float(ref), f"reference optimum P*_ref = {float(ref):.8g} W/g (from the config)"
    auto = isinstance(ref, str) and ref.lower() == "auto"
    path = Path(ref)
    if auto:
        path = DEFAULT_REFERENCE_PATH
    if auto and not config.problem.is_default:
        return None, ("regret omitted: wingbo/data/reference_optimum.json (the model's true optimum) is for the default "
                      "problem (Table 1 box, 30 g, Re_max 13000, default resolution, float64) and this comparison "
                      "uses another; set reference = <P*_ref in W/g> in the config to get regret")
    if not path.is_file():
        if auto:
            return None, ("regret omitted: no wingbo/data/reference_optimum.json (write it with "
                          "experiments/find_reference_optimum.py)")
        raise ConfigError(f"reference file {path} does not exist")
    try:
        doc = json.loads(path.read_text())
        value = _reference_value(doc)
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path}: cannot read the reference optimum ({exc})") from None
    return value, f"reference optimum P*_ref = {value:.8g} W/g from {'wingbo/data/' + path.name if auto else path}"


def _reference_value(doc: Mapping[str, Any]) -> float:
    for key in ("p_star_w_per_g", "p_star_ref", "objective", "p_star"):
        if key in doc and isinstance(doc[key], (int, float)) and math.isfinite(doc[key]):
            return float(doc[key])
    raise KeyError("no p_star_w_per_g / p_star_ref key")


# ============================================================================ summaries
def _run_frames(config: CompareConfig, out: Path) -> dict[tuple[str, int], pd.DataFrame]:
    """The records of every run, cut at the comparison's budget (a run extended beyond it, e.g.
    by hand with ``wingbo optimize --budget``, is compared on its first ``budget`` samples)."""
    frames = {}
    for spec, seed in config.runs:
        d = run_dir_for(out, spec.label, seed)
        if is_run_dir(d):
            df = read_run(d)
            df = df[df["eval_index"] < config.budget].reset_index(drop=True)
            if len(df):
                frames[(spec.label, seed)] = df
    return frames


def summarize_runs(config: CompareConfig, out_dir: str | os.PathLike, reference: float | None) -> pd.DataFrame:
    """One row per (method, seed) run on disk: evaluations, status, feasible fraction, best
    feasible P* and its design, regret, evaluations to reach each tolerance of P*_ref, and
    timings (median ask time at the end of the run and overall, mean time per iteration)."""
    out = Path(out_dir)
    rows = []
    for spec, seed in config.runs:
        d = run_dir_for(out, spec.label, seed)
        row: dict[str, Any] = {"label": spec.label, "method": spec.method, "seed": seed, "run_dir": str(d)}
        if not is_run_dir(d):
            rows.append({**row, "status": "missing", "evaluations": 0})
            continue
        meta = read_metadata(d)
        df = read_run(d)
        df = df[df["eval_index"] < config.budget].reset_index(drop=True)  # compared on the budget
        n = len(df)
        row.update(status=meta.get("status"), evaluations=n,
                   feasible_fraction=float(df["feasible"].mean()) if n else math.nan,
                   failed=int(df["failed"].sum()) if n else 0)
        best = best_so_far(df)
        b = float(best[-1]) if n and math.isfinite(best[-1]) else math.nan
        row["best_objective"] = b
        if math.isfinite(b):
            i = int(np.argmax(best == b))
            row["best_eval_index"] = int(df["eval_index"].iloc[i])
            schema = read_schema(d)
            for c in (schema.design_names if schema is not None else ()):
                row[c] = float(df[c].iloc[i])
        if reference is not None:
            row["regret"] = b - reference if math.isfinite(b) else math.nan
            row["relative_regret"] = b / reference - 1.0 if math.isfinite(b) else math.nan
            for tol in REACH_TOLERANCES:
                hit = np.nonzero(best <= reference * (1.0 + tol))[0]
                row[f"evals_to_{_tol_name(tol)}"] = float(hit[0] + 1) if hit.size else math.inf
        if n:
            per_iter = df.groupby("iteration").agg(ask=("ask_seconds", "first"), ev=("eval_seconds", "sum"))
            asks = per_iter["ask"].to_numpy(dtype=float)
            row["ask_seconds_end"] = float(np.median(asks[-END_ITERATIONS:]))
            row["ask_seconds_mean"] = float(np.mean(asks))
            row["eval_seconds_mean"] = float(df["eval_seconds"].mean())
            row["seconds_per_iteration"] = float((per_iter["ask"] + per_iter["ev"]).mean())
            row["compute_seconds"] = float((per_iter["ask"] + per_iter["ev"]).sum())
        rows.append(row)
    return pd.DataFrame(rows)


def _tol_name(tol: float) -> str:
    return f"{tol * 100:g}pct".replace(".", "p")


def _q(values: np.ndarray, q: float) -> float:
    """Quantile over the finite values (NaN if none)."""
    v = values[np.isfinite(values)]
    return float(np.quantile(v, q)) if v.size else math.nan


def _q_best(values: np.ndarray, q: float) -> float:
    """Quantile of per-seed best values, a seed without a feasible point counting as +inf, by
    the nearest-rank rule, exactly as the convergence figure draws its median and band."""
    v = np.where(np.isnan(values), np.inf, values)
    return float(np.quantile(v, q, method="nearest")) if v.size else math.nan


def summarize(config: CompareConfig, per_run: pd.DataFrame, reference: float | None) -> pd.DataFrame:
    """One row per method, from ``summarize_runs``'s table.

    Columns: label, method, runs, completed, evaluations (median per run), feasible_fraction
    (mean over runs), best_median / best_q25 / best_q75 (best feasible P* over seeds [W/g],
    nearest-rank quantiles with a run without a feasible point counted as +inf, as the
    convergence figure draws them), best_min, runs_without_feasible; with a reference: regret_median [W/g],
    relative_regret_median, and for each tolerance ``evals_to_<tol>_median`` (median over
    seeds, a run that never got there counted as infinitely many: inf = not reached by the
    median seed) and ``reached_<tol>`` (how many seeds got there); timings:
    ask_seconds_end (median over seeds of each run's median ask time over its last 10
    iterations), ask_seconds_mean (median over seeds of each run's mean ask time over all its
    iterations), seconds_per_iteration (median over seeds of the mean ask + evaluation time
    per iteration).
    """
    rows = []
    for spec in config.methods:
        g = per_run[per_run["label"] == spec.label]
        present = g[g["status"] != "missing"]
        row: dict[str, Any] = {"label": spec.label, "method": spec.method, "runs": len(present),
                               "completed": int((present["status"] == "completed").sum())}
        col = lambda c: present[c].to_numpy(dtype=float) if c in present else np.full(len(present), np.nan)  # noqa: E731
        row["evaluations"] = float(np.median(col("evaluations"))) if len(present) else 0.0
        ff = col("feasible_fraction")
        row["feasible_fraction"] = float(np.nanmean(ff)) if np.isfinite(ff).any() else math.nan
        best = col("best_objective")
        row.update(best_median=_q_best(best, 0.5), best_q25=_q_best(best, 0.25), best_q75=_q_best(best, 0.75),
                   best_min=float(np.nanmin(best)) if np.isfinite(best).any() else math.nan,
                   runs_without_feasible=int((~np.isfinite(best)).sum()))
        if reference is not None:
            # a run without a feasible point has infinite regret (counts against the median)
            reg = np.where(np.isfinite(best), best - reference, np.inf)
            row["regret_median"] = float(np.median(reg)) if reg.size else math.nan
            row["relative_regret_median"] = row["regret_median"] / reference if reg.size else math.nan
            for tol in REACH_TOLERANCES:
                name = _tol_name(tol)
                e = col(f"evals_to_{name}")
                e = np.where(np.isnan(e), np.inf, e)
                row[f"evals_to_{name}_median"] = float(np.median(e)) if e.size else math.nan
                row[f"reached_{name}"] = int(np.isfinite(e).sum())
        for c in ("ask_seconds_end", "ask_seconds_mean", "seconds_per_iteration"):
            v = col(c)
            row[c] = _q(v, 0.5)
        rows.append(row)
    return pd.DataFrame(rows)


def convergence_frames(config: CompareConfig, out_dir: str | os.PathLike) -> dict[str, pd.DataFrame]:
    """``{label: long DataFrame (eval_index = evaluations so far, 1-based; seed;
    best_feasible_objective, inf before the first feasible point)}`` for ``plots.plot_convergence``."""
    frames = _run_frames(config, Path(out_dir))
    out: dict[str, pd.DataFrame] = {}
    for spec in config.methods:
        parts = []
        for seed in config.seeds:
            df = frames.get((spec.label, seed))
            if df is None:
                continue
            best = best_so_far(df)
            # inf (not NaN) before the first feasible point: a seed without one still counts in the median
            parts.append(pd.DataFrame({"eval_index": df["eval_index"].to_numpy() + 1, "seed": seed,
                                       "best_feasible_objective": best}))
        if parts:
            out[spec.label] = pd.concat(parts, ignore_index=True)
    return out


# ============================================================================ outputs
def _fmt(v: Any, digits: int = 5, inf: str = "not reached") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, float) and math.isinf(v):
        return inf
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.{digits}g}"


def _fmt_s(v: float) -> str:
    if v is None or not math.isfinite(v):
        return "–"
    return f"{v:.3f}" if v < 10 else f"{v:.1f}"


def summary_markdown(config: CompareConfig, summary: pd.DataFrame, reference: float | None, note: str,
                     invocation: Mapping[str, Any] | None = None) -> str:
    """The Markdown report: settings, the per-method table, the notes."""
    p = config.problem
    res = "default resolution" if (p.n_span is None and p.n_time is None) else f"n_span {p.n_span}, n_time {p.n_time}"
    lines = [f"# Optimiser comparison `{config.name}`", "",
             f"{len(config.methods)} methods x {len(config.seeds)} seeds ({', '.join(map(str, config.seeds))}), "
             f"budget {config.budget} evaluations per run (initial design included), batch size "
             f"{config.batch_size}; problem: {p.space} box, m = {p.mass_g:g} g, Re_max = {p.re_max:g}, "
             f"{p.scheme} scheme, {res}, {p.dtype}.", ""]
    lines += [f"{note}.", ""] if not note.endswith(".") else [note, ""]
    head = ["method", "runs", "evals/run", "feasible", "best P* median [IQR] [W/g]", "best P* min [W/g]"]
    if reference is not None:
        head += ["regret median"] + [f"evals to {t * 100:g} %" for t in REACH_TOLERANCES]
    head += ["ask s (end)", "ask s (mean)", "s/iter"]
    lines += ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
    for _, r in summary.iterrows():
        label = r["label"] if r["label"] == r["method"] else f"{r['label']} ({r['method']})"
        runs = f"{int(r['completed'])}/{len(config.seeds)}" + ("" if r["runs"] == r["completed"] else
                                                               f" (+{int(r['runs'] - r['completed'])} unfinished)")
        best = (f"{_fmt(r['best_median'])} [{_fmt(r['best_q25'])}, {_fmt(r['best_q75'], inf='none')}]"
                if math.isfinite(r["best_median"]) else "no feasible point (median seed)")
        if r["runs_without_feasible"]:
            best += f" ({int(r['runs_without_feasible'])} of {int(r['runs'])} runs without a feasible point)"
        cells = [label, runs, _fmt(r["evaluations"]), f"{100 * r['feasible_fraction']:.1f} %"
                 if math.isfinite(r["feasible_fraction"]) else "–", best, _fmt(r["best_min"])]
        if reference is not None:
            rr = r["relative_regret_median"]
            cells.append("∞ (no feasible point)" if math.isinf(rr) else f"{100 * rr:.3g} %" if math.isfinite(rr)
                         else "–")
            for tol in REACH_TOLERANCES:
                name = _tol_name(tol)
                m, k = r[f"evals_to_{name}_median"], int(r[f"reached_{name}"])
                cells.append(f"{_fmt(m)} ({k}/{int(r['runs'])})")
        cells += [_fmt_s(r["ask_seconds_end"]), _fmt_s(r["ask_seconds_mean"]), _fmt_s(r["seconds_per_iteration"])]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Columns: *runs* completed runs of the seeds; *evals/run* median evaluations per run; *feasible* "
              "mean fraction of feasible samples; *best P\\** best feasible P* of a run, median and inter-quartile "
              "range over seeds (nearest rank, a run without a feasible point counting as worst, as in "
              "convergence.png), and the minimum over seeds."]
    if reference is not None:
        lines += [f"*regret* (best P* / P*_ref − 1), median over seeds, with P*_ref = {reference:.8g} W/g; "
                  "*evals to x %*: evaluations until the best feasible P* is within x % of P*_ref, median over seeds "
                  "(a seed that never got there counts as infinitely many; 'not reached': the median seed did not "
                  "get there), with the number of seeds that did in brackets."]
    lines += [f"*ask s (end)* median over seeds of the median proposal time of the last {END_ITERATIONS} "
              "iterations [s]; *ask s (mean)* mean proposal time over all iterations (initial design included), "
              "median over seeds [s]; *s/iter* mean wall time per iteration (ask + evaluations) [s]. Timings are "
              "wall-clock on the machine that ran the runs (noisy on shared cores)."]
    if invocation:
        lines += ["", f"Last invocation: {invocation.get('started')} – {invocation.get('finished')}, backend "
                      f"{invocation.get('backend')}, {invocation.get('seconds', 0):.1f} s wall, status "
                      f"{invocation.get('status')}, host {invocation.get('host')}."]
    return "\n".join(lines) + "\n"


def _records(df: pd.DataFrame) -> list[dict[str, Any]]:
    return [jsonable({k: (None if (v is pd.NA) else v) for k, v in r.items()}) for r in df.to_dict("records")]


def write_outputs(config: CompareConfig, out_dir: str | os.PathLike, per_run: pd.DataFrame, summary: pd.DataFrame,
                  reference: float | None, note: str, fsync: bool = True,
                  invocation: Mapping[str, Any] | None = None) -> dict[str, Path]:
    """Write summary.md/.csv, runs.csv, comparison.json and the figures; returns ``{name: path}``."""
    from matplotlib.ticker import MaxNLocator

    from wingbo.plots import plot_convergence, plot_feasible_fraction, plot_time_per_iteration, save_figure

    out = Path(out_dir)
    files: dict[str, Path] = {}

    def text(name: str, s: str) -> None:
        atomic_write_text(out / name, s, fsync=fsync)
        files[name] = out / name

    text("summary.md", summary_markdown(config, summary, reference, note, invocation))
    text("summary.csv", summary.to_csv(index=False))
    text("runs.csv", per_run.to_csv(index=False))
    doc = {"format": "wingbo-comparison", "format_version": 1, "config": config.to_dict(),
           "reference": {"p_star_ref": reference, "note": note}, "methods": _records(summary),
           "runs": _records(per_run), "invocation": jsonable(dict(invocation or {})), "updated": utc_now_iso(),
           "versions": package_versions()}
    old = out / "comparison.json"
    if old.is_file():
        try:
            doc["invocations"] = json.loads(old.read_text()).get("invocations", [])
        except (ValueError, OSError):
            doc["invocations"] = []
    else:
        doc["invocations"] = []
    if invocation:
        doc["invocations"].append(jsonable({k: v for k, v in invocation.items() if k != "runs"}))
    text("comparison.json", json.dumps(doc, indent=2, allow_nan=False) + "\n")

    frames = {k: v for k, v in convergence_frames(config, out).items()
              if np.isfinite(v["best_feasible_objective"].to_numpy(dtype=float)).any()}
    if not frames:  # nothing feasible yet: no convergence curve to draw (plot_convergence needs one)
        for name in ("convergence.png", "convergence.svg"):
            (out / name).unlink(missing_ok=True)
    if _run_frames(config, out):
        if frames:
            title = f"Comparison '{config.name}': {len(config.seeds)} seeds, batch size {config.batch_size}"
            fig = plot_convergence(frames, reference=reference, title=title)
            for ax in fig.axes:  # evaluations are counts
                ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            for p in save_figure(fig, out / "convergence"):
                files[Path(p).name] = Path(p)
        fig = plot_feasible_fraction(per_run, [m.label for m in config.methods])
        for p in save_figure(fig, out / "feasible_fraction"):
            files[Path(p).name] = Path(p)
        fig = plot_time_per_iteration(_ask_time_series(config, out))
        if fig is not None:
            for p in save_figure(fig, out / "time_per_iteration"):
                files[Path(p).name] = Path(p)
    return files


def _ask_time_series(config: CompareConfig, out_dir: Path) -> dict[str, list[pd.Series]]:
    """``{label: [per seed: ask seconds indexed by evaluations at the ask's last point]}``."""
    frames = _run_frames(config, Path(out_dir))
    out: dict[str, list[pd.Series]] = {}
    for spec in config.methods:
        series = []
        for seed in config.seeds:
            df = frames.get((spec.label, seed))
            if df is None:
                continue
            it = df.groupby("iteration").agg(n=("eval_index", "max"), ask=("ask_seconds", "first"))
            series.append(pd.Series(it["ask"].to_numpy(dtype=float), index=it["n"].to_numpy() + 1))
        out[spec.label] = series  # every label, so that each method keeps its colour
    return out
