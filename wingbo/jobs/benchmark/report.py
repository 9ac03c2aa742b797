"""The benchmark's numbers, from the run records: regret tables, data profiles, the leaderboard.

Regret. For a run on a problem with reference optimum f* (``wingbo.problems.suites.ReferenceOptimum``),
the *normalised regret* after n evaluations is ``r(n) = (best feasible objective in the first n
evaluations - f*) / s`` with ``s = |f*|`` (the relative regret of ``wingbo compare``; the
file's ``regret_scale`` where f* = 0: SCBO's Ackley, s = 1), and ``inf`` before the first
feasible point. A run "solves" the problem to tolerance tau after ``t = min{n : r(n) <= tau}``
evaluations (inf if never within the budget).

Data profile (Moré & Wild 2009, SIAM J. Optim. 20(1)): for a method and a tolerance tau,
``d(n) = |{(problem, seed) : t <= n}| / |{(problem, seed)}|``, over every problem with a
reference optimum and every seed of the config (a missing or unfinished run counts as not
solved). Moré & Wild's test is ``f(x0) - f(x) >= (1 - tau)(f(x0) - f_L)``, relative to the
start point's gap; the methods here share no start point (each has its own initial design),
so the gap is replaced by the reference scale ``s``: the same regret as the tables. Their
x-axis is in simplex gradients (n / (d + 1)); ours is evaluations (``data_profile.csv`` has both).

Several objectives. On a multi-objective problem with a known maximum hypervolume HV*
(``wingbo.jobs.benchmark.hypervolume``) the normalised regret is the hypervolume regret
``(HV* - HV(n)) / HV*`` of the feasible points of the first n evaluations, so the tables, the
data profiles and the leaderboard treat both kinds alike; the per-run table adds the final
hypervolume and the log hypervolume regret ``log10(HV* - HV)``, the problem table their medians.

Everything is computed from the parquet records, so ``--report-only`` redraws a report.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from wingbo._util.atomic_files import atomic_write_text
from wingbo._util.jsonio import jsonable
from wingbo._util.provenance import package_versions, utc_now_iso
from wingbo.jobs.benchmark.config import BenchmarkConfig, run_key
from wingbo.jobs.benchmark.hypervolume import HypervolumeReference, hypervolume_curve, hypervolume_reference
from wingbo.jobs.grid.config import run_dir_for
from wingbo.optim.pareto import log_hypervolume_regret
from wingbo.problems.published import published_curves
from wingbo.records import best_so_far, is_run_dir, read_metadata, read_run

__all__ = ["regret_curve", "run_regret_curve", "evals_to", "regret_at", "quantile_inf", "references", "run_frames",
           "summarize_benchmark_runs", "summarize_problems", "data_profile", "leaderboard", "report_markdown",
           "write_benchmark_outputs", "tol_name"]


# ============================================================================ the math
def regret_curve(best: np.ndarray, value: float, scale: float) -> np.ndarray:
    """Normalised regret after each evaluation: ``(best - value) / scale``, inf where ``best`` is inf."""
    best = np.asarray(best, dtype=float)
    return np.where(np.isfinite(best), (best - value) / scale, np.inf)


def evals_to(curve: np.ndarray, tol: float) -> float:
    """Evaluations until the regret is ``<= tol`` (1-based), inf if never."""
    hit = np.nonzero(np.asarray(curve) <= tol)[0]
    return float(hit[0] + 1) if hit.size else math.inf


def regret_at(curve: np.ndarray, n: int) -> float:
    """The regret after ``n`` evaluations (NaN when the run has fewer)."""
    return float(curve[n - 1]) if 0 < n <= len(curve) else math.nan


def quantile_inf(values: Sequence[float], q: float) -> float:
    """Nearest-rank quantile with NaN counted as +inf (a run without a feasible point is worst);
    NaN for no values."""
    v = np.asarray(values, dtype=float)
    if not v.size:
        return math.nan
    return float(np.quantile(np.where(np.isnan(v), np.inf, v), q, method="nearest"))


def tol_name(tol: float) -> str:
    """``0.01`` -> ``1pct``, ``0.001`` -> ``0p1pct``."""
    return f"{tol * 100:g}pct".replace(".", "p")


# ============================================================================ records -> tables
def references(config: BenchmarkConfig) -> dict[str, Any]:
    """``{problem: ReferenceOptimum, HypervolumeReference (several objectives) or None}``."""
    from wingbo.problems.registry import reference_optimum

    refs: dict[str, Any] = {}
    for p in config.problems:
        problem = config.build_problem(p)
        refs[p] = hypervolume_reference(p, problem) if problem.n_objectives > 1 else reference_optimum(p)
    return refs


def run_regret_curve(df: pd.DataFrame, ref: Any) -> np.ndarray:
    """A run's normalised regret after each evaluation: the best feasible objective's against a
    ``ReferenceOptimum``, the hypervolume regret against a ``HypervolumeReference``."""
    if isinstance(ref, HypervolumeReference):
        return np.asarray(ref.normalised_regret(hypervolume_curve(df, ref)), dtype=float)
    return regret_curve(best_so_far(df), ref.value, ref.scale)


def run_frames(config: BenchmarkConfig, out_dir: str | os.PathLike) -> dict[tuple[str, str, int], pd.DataFrame]:
    """The records of every run on disk, cut at the budget: ``{(problem, label, seed): DataFrame}``."""
    frames = {}
    for problem, spec, seed in config.runs:
        d = run_dir_for(out_dir, run_key(problem, spec.label), seed)
        if is_run_dir(d):
            df = read_run(d)
            df = df[df["eval_index"] < config.budget].reset_index(drop=True)
            if len(df):
                frames[(problem, spec.label, seed)] = df
    return frames


def summarize_benchmark_runs(config: BenchmarkConfig, out_dir: str | os.PathLike,
                             refs: Mapping[str, Any] | None = None,
                             frames: Mapping[tuple[str, str, int], pd.DataFrame] | None = None) -> pd.DataFrame:
    """One row per (problem, method, seed): status, evaluations, feasible fraction, best feasible
    objective, normalised regret at the end and at each checkpoint, evaluations to each tolerance,
    and timings (mean ask, mean evaluation, mean time per iteration, the run's compute time =
    asks + evaluations, all in seconds)."""
    refs = references(config) if refs is None else refs
    frames = run_frames(config, out_dir) if frames is None else frames
    rows = []
    for problem, spec, seed in config.runs:
        d = run_dir_for(out_dir, run_key(problem, spec.label), seed)
        row: dict[str, Any] = {"problem": problem, "label": spec.label, "method": spec.method, "seed": seed,
                               "run_dir": str(d)}
        df = frames.get((problem, spec.label, seed))
        status = read_metadata(d).get("status") if is_run_dir(d) else ("missing" if df is None else "unknown")
        if df is None:
            rows.append({**row, "status": status, "evaluations": 0})
            continue
        n = len(df)
        best = best_so_far(df)
        ref = refs.get(problem)
        row.update(status=status, evaluations=n,
                   feasible_fraction=float(df["feasible"].mean()), failed=int(df["failed"].sum()),
                   best_objective=float(best[-1]) if math.isfinite(best[-1]) else math.nan)
        if isinstance(ref, HypervolumeReference):
            hv = hypervolume_curve(df, ref)
            row.update(best_objective=math.nan, hypervolume=float(hv[-1]),
                       log_hv_regret=log_hypervolume_regret(float(hv[-1]), ref.value))
        if ref is not None:
            curve = run_regret_curve(df, ref)
            row["regret"] = float(curve[-1])
            for c in config.table_checkpoints:
                row[f"regret_at_{c}"] = regret_at(curve, c)
            for tol in config.tolerances:
                row[f"evals_to_{tol_name(tol)}"] = evals_to(curve, tol)
        per_iter = df.groupby("iteration").agg(ask=("ask_seconds", "first"), ev=("eval_seconds", "sum"))
        row["ask_seconds_mean"] = float(per_iter["ask"].mean())
        row["eval_seconds_mean"] = float(df["eval_seconds"].mean())
        row["seconds_per_iteration"] = float((per_iter["ask"] + per_iter["ev"]).mean())
        row["compute_seconds"] = float((per_iter["ask"] + per_iter["ev"]).sum())
        rows.append(row)
    return pd.DataFrame(rows)


def _col(g: pd.DataFrame, c: str) -> np.ndarray:
    return g[c].to_numpy(dtype=float) if c in g else np.full(len(g), np.nan)


def summarize_problems(config: BenchmarkConfig, per_run: pd.DataFrame) -> pd.DataFrame:
    """One row per (problem, method): runs and completed runs; median [q25, q75] of the final
    regret and the median regret at each checkpoint (nearest rank, no feasible point = worst);
    per tolerance the median evaluations to it and how many seeds got there; the mean feasible
    fraction; the median time per iteration and the median and total compute time per run."""
    rows = []
    for problem in config.problems:
        for spec in config.methods:
            g = per_run[(per_run["problem"] == problem) & (per_run["label"] == spec.label)]
            present = g[g["evaluations"] > 0]
            row: dict[str, Any] = {"problem": problem, "label": spec.label, "method": spec.method,
                                   "runs": len(present), "completed": int((present["status"] == "completed").sum())}
            if "regret" in present:
                reg = _col(present, "regret")
                row.update(regret_median=quantile_inf(reg, 0.5), regret_q25=quantile_inf(reg, 0.25),
                           regret_q75=quantile_inf(reg, 0.75))
                for c in config.table_checkpoints:
                    v = _col(present, f"regret_at_{c}")  # NaN: the run is shorter than c; inf: no feasible point
                    row[f"regret_at_{c}_median"] = quantile_inf(v[~np.isnan(v)], 0.5)
                for tol in config.tolerances:
                    e = _col(present, f"evals_to_{tol_name(tol)}")
                    e = np.where(np.isnan(e), np.inf, e)
                    row[f"evals_to_{tol_name(tol)}_median"] = float(np.median(e)) if e.size else math.nan
                    row[f"reached_{tol_name(tol)}"] = int(np.isfinite(e).sum())
            if "log_hv_regret" in present:
                # nearest rank, as the regret's: the same seed's hypervolume and log regret
                row["hypervolume_median"] = -quantile_inf(-_col(present, "hypervolume"), 0.5)
                row["log_hv_regret_median"] = quantile_inf(_col(present, "log_hv_regret"), 0.5)
            ff = _col(present, "feasible_fraction")
            row["feasible_fraction"] = float(np.nanmean(ff)) if np.isfinite(ff).any() else math.nan
            for c in ("seconds_per_iteration", "compute_seconds"):
                v = _col(present, c)
                row[f"{c}_median"] = float(np.nanmedian(v)) if np.isfinite(v).any() else math.nan
            cs = _col(present, "compute_seconds")
            row["compute_seconds_total"] = float(np.nansum(cs)) if cs.size else 0.0
            rows.append(row)
    return pd.DataFrame(rows)


def data_profile(config: BenchmarkConfig, per_run: pd.DataFrame, refs: Mapping[str, Any]) -> pd.DataFrame:
    """The data profiles: long table ``tau, label, evaluations (0 .. budget), fraction`` (and
    ``simplex_gradients`` = evaluations / (d + 1) averaged over the problems, Moré & Wild's unit).

    The pairs are every (problem with a reference, seed) of the config; the fraction at n is
    the share of pairs whose run reached the tolerance within n evaluations."""
    from wingbo.problems.registry import suite_problem

    problems = [p for p in config.problems if refs.get(p) is not None]
    n_pairs = len(problems) * len(config.seeds)
    grid = np.arange(0, config.budget + 1)
    mean_dim = float(np.mean([suite_problem(p).dim for p in problems])) if problems else math.nan
    rows = []
    for tol in config.tolerances:
        col = f"evals_to_{tol_name(tol)}"
        for spec in config.methods:
            times = []
            for p in problems:
                for s in config.seeds:
                    r = per_run[(per_run["problem"] == p) & (per_run["label"] == spec.label) & (per_run["seed"] == s)]
                    t = float(r[col].iloc[0]) if len(r) and col in r and not pd.isna(r[col].iloc[0]) else math.inf
                    times.append(t)
            t = np.asarray(times, dtype=float)
            frac = [(float((t <= n).sum()) / n_pairs) if n_pairs else math.nan for n in grid]
            rows += [{"tau": tol, "label": spec.label, "evaluations": int(n), "simplex_gradients": n / (mean_dim + 1),
                      "fraction": f} for n, f in zip(grid, frac)]
    return pd.DataFrame(rows, columns=["tau", "label", "evaluations", "simplex_gradients", "fraction"])


def leaderboard(config: BenchmarkConfig, per_problem: pd.DataFrame, profile: pd.DataFrame) -> pd.DataFrame:
    """One row per method: the share of (problem, seed) pairs solved to each tolerance within the
    budget (the data profile's end), its area (mean over evaluations 1 .. budget: earlier is
    better), the mean over problems of the method's rank by median final regret (1 = best; ties
    share the mean rank), the mean feasible fraction, the median time per iteration and the total
    compute time of its runs. Sorted by solved share at each tolerance (tightest first), then rank."""
    rows = []
    ranks: dict[str, list[float]] = {m.label: [] for m in config.methods}
    if "regret_median" in per_problem:
        for problem in config.problems:
            g = per_problem[per_problem["problem"] == problem]
            vals = _col(g, "regret_median")
            if not len(g) or np.isnan(vals).all():  # no reference, or no run yet
                continue
            r = pd.Series(np.where(np.isnan(vals), np.inf, vals), index=g["label"].to_list()).rank(method="average")
            for label, v in r.items():
                ranks[label].append(float(v))
    for spec in config.methods:
        g = per_problem[per_problem["label"] == spec.label]
        row: dict[str, Any] = {"label": spec.label, "method": spec.method}
        for tol in config.tolerances:
            p = profile[(profile["tau"] == tol) & (profile["label"] == spec.label)]
            row[f"solved_{tol_name(tol)}"] = float(p["fraction"].iloc[-1]) if len(p) else math.nan
            row[f"profile_area_{tol_name(tol)}"] = float(p["fraction"].iloc[1:].mean()) if len(p) > 1 else math.nan
        row["mean_rank"] = float(np.mean(ranks[spec.label])) if ranks[spec.label] else math.nan
        ff = _col(g, "feasible_fraction")
        row["feasible_fraction"] = float(np.nanmean(ff)) if np.isfinite(ff).any() else math.nan
        spi = _col(g, "seconds_per_iteration_median")
        row["seconds_per_iteration_median"] = float(np.nanmedian(spi)) if np.isfinite(spi).any() else math.nan
        row["compute_seconds_total"] = float(np.nansum(_col(g, "compute_seconds_total")))
        rows.append(row)
    board = pd.DataFrame(rows)
    keys = [f"solved_{tol_name(t)}" for t in sorted(config.tolerances)] + \
           [f"profile_area_{tol_name(t)}" for t in sorted(config.tolerances)]
    board["_rank"] = board["mean_rank"].fillna(np.inf)
    board = board.sort_values(keys + ["_rank"], ascending=[False] * len(keys) + [True], kind="stable")
    return board.drop(columns="_rank").reset_index(drop=True)


# ============================================================================ Markdown
def _fmt_regret(v: float) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if math.isinf(v):
        return "∞"
    if v < 0:
        return f"{100 * v:.2g} % (below f*)"
    return f"{100 * v:.3g} %"  # always in %: a column that mixed % and plain fractions misled readers


def _fmt_evals(m: float, k: int, n: int) -> str:
    if not n or m is None or math.isnan(m):
        return "–"
    return f"{'–' if math.isinf(m) else f'{m:g}'} ({k}/{n})"


def _fmt_s(v: float) -> str:
    if v is None or not math.isfinite(v):
        return "–"
    return f"{v:.3f}" if v < 10 else f"{v:.1f}"


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    return (["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
            + ["| " + " | ".join(r) + " |" for r in rows])


def leaderboard_markdown(config: BenchmarkConfig, board: pd.DataFrame) -> list[str]:
    head = (["method"] + [f"solved {t * 100:g} %" for t in config.tolerances]
            + [f"profile area {t * 100:g} %" for t in config.tolerances]
            + ["mean rank", "feasible", "s/iter", "compute s (all runs)"])
    rows = []
    for _, r in board.iterrows():
        cells = [r["label"] if r["label"] == r["method"] else f"{r['label']} ({r['method']})"]
        cells += [f"{100 * r[f'solved_{tol_name(t)}']:.0f} %" if math.isfinite(r[f"solved_{tol_name(t)}"]) else "–"
                  for t in config.tolerances]
        cells += [f"{r[f'profile_area_{tol_name(t)}']:.3f}" if math.isfinite(r[f"profile_area_{tol_name(t)}"])
                  else "–" for t in config.tolerances]
        cells += [f"{r['mean_rank']:.2f}" if math.isfinite(r["mean_rank"]) else "–",
                  f"{100 * r['feasible_fraction']:.1f} %" if math.isfinite(r["feasible_fraction"]) else "–",
                  _fmt_s(r["seconds_per_iteration_median"]), _fmt_s(r["compute_seconds_total"])]
        rows.append(cells)
    return _table(head, rows)


def problem_markdown(config: BenchmarkConfig, problem: str, per_problem: pd.DataFrame, ref: Any) -> list[str]:
    g = per_problem[per_problem["problem"] == problem]
    lines = [f"### {problem}", ""]
    if ref is None:
        lines += ["No reference optimum for this problem: regret columns omitted.", ""]
    elif isinstance(ref, HypervolumeReference):
        point = ", ".join(f"{v:g}" for v in ref.reference_point)
        lines += [f"HV* = {ref.value:.10g} at the reference point ({point}) of ({', '.join(ref.objective_names)}), "
                  f"minimised (`{ref.command}`); regret = (HV* − HV) / HV*", ""]
    else:
        lines += [f"f* = {ref.value:.10g} (scale {ref.scale:.6g}; `{ref.command}`)", ""]
    head = ["method", "runs"]
    if ref is not None:
        head += [f"regret @{c}" for c in config.table_checkpoints]
        head += [f"evals to {t * 100:g} %" for t in config.tolerances]
    mo = isinstance(ref, HypervolumeReference)
    if mo:
        head += ["HV / HV*", "log10 HV regret"]
    head += ["feasible", "s/iter", "compute s/run"]
    rows = []
    n = len(config.seeds)
    for _, r in g.iterrows():
        cells = [r["label"] if r["label"] == r["method"] else f"{r['label']} ({r['method']})",
                 f"{int(r['completed'])}/{n}"]
        if ref is not None:
            cells += [_fmt_regret(r.get(f"regret_at_{c}_median", math.nan)) for c in config.table_checkpoints]
            cells += [_fmt_evals(r[f"evals_to_{tol_name(t)}_median"], int(r[f"reached_{tol_name(t)}"]),
                                 int(r["runs"])) if f"evals_to_{tol_name(t)}_median" in r else "–"
                      for t in config.tolerances]
        if mo:
            hv, lr = r.get("hypervolume_median", math.nan), r.get("log_hv_regret_median", math.nan)
            cells += [f"{100 * hv / ref.value:.2f} %" if math.isfinite(hv) else "–",
                      f"{lr:.3f}" if math.isfinite(lr) else ("−∞" if lr == -math.inf else "–")]
        cells += [f"{100 * r['feasible_fraction']:.1f} %" if math.isfinite(r["feasible_fraction"]) else "–",
                  _fmt_s(r["seconds_per_iteration_median"]), _fmt_s(r["compute_seconds_median"])]
        rows.append(cells)
    published = _published_rows(config, problem, ref, len(head)) if ref is not None and not mo else []
    lines += _table(head, rows + [r for r, _ in published]) + [""]
    for (row, curve) in published:
        lines += [f"{row[0]}: {curve.method}. Source: {curve.source}. Settings: {curve.settings}. Caveats: "
                  f"{curve.caveats}.", ""]
    return lines


def _published_rows(config: BenchmarkConfig, problem: str, ref: Any, width: int) -> list[tuple[list[str], Any]]:
    """One table row per published curve of ``problem`` (``wingbo.problems.published``): its
    regret at the checkpoints (– past its run's end), evaluations to each tolerance within its
    run, the rest blank; with the curve, for the note below the table."""
    out = []
    for curve in published_curves(problem):
        regret = regret_curve(curve.curve(), ref.value, ref.scale)
        cells = [f"*{curve.label}*, published", "1 run"]
        cells += [_fmt_regret(float(ref.normalised_regret(curve.best_at(c)))) for c in config.table_checkpoints]
        cells += ["–" if math.isinf(e := evals_to(regret, t)) else f"{e:g}" for t in config.tolerances]
        out.append((cells + ["–"] * (width - len(cells)), curve))
    return out


def report_markdown(config: BenchmarkConfig, per_problem: pd.DataFrame, board: pd.DataFrame,
                    refs: Mapping[str, Any], invocation: Mapping[str, Any] | None = None) -> str:
    """The whole report: settings, the leaderboard, one table per problem, the notes."""
    lines = [f"# Benchmark `{config.name}`", "",
             f"{len(config.problems)} problems x {len(config.methods)} methods x {len(config.seeds)} seeds "
             f"({', '.join(map(str, config.seeds))}), budget {config.budget} evaluations per run (initial design "
             f"included), batch size {config.batch_size}; tolerances "
             f"{', '.join(f'{t:g}' for t in config.tolerances)} of the normalised regret.", ""]
    if config.hover:
        lines += [f"Hover problems with {config.hover} (the stored reference optima are for the default "
                  "resolution: regret is only indicative).", ""]
    lines += ["## Leaderboard", ""] + leaderboard_markdown(config, board) + [""]
    lines += ["*solved x %*: share of (problem, seed) pairs whose normalised regret reached x % within the budget "
              "(the data profile's end, `data_profile.png`); *profile area*: the data profile's mean over "
              "evaluations 1 .. budget (1 = solved at once); *mean rank*: over problems, by median final regret "
              "(1 = best); *feasible*: mean share of feasible samples; *s/iter*: median over problems of the median "
              "wall time per iteration (ask + evaluations) [s]; *compute s*: asks + evaluations summed over all "
              "runs of the method [s] (records' timings, on the machine and load of the run).", ""]
    lines += ["## Problems", ""]
    for p in config.problems:
        lines += problem_markdown(config, p, per_problem, refs.get(p))
    lines += ["Columns: *regret @n* median over seeds of the normalised regret (best feasible objective − f*) / "
              "scale after n evaluations (∞: the median seed had no feasible point; 'below f*': better than the "
              "stored reference); *evals to x %* median evaluations until the regret is within x % (– : the median "
              "seed did not get there), seeds that did in brackets; *compute s/run* median over seeds of asks + "
              "evaluations [s]. Figures: `<problem>/convergence.png` (median and IQR of the regret vs "
              "evaluations, log scale), `data_profile.png`.", ""]
    if any(isinstance(r, HypervolumeReference) for r in refs.values()):
        lines += ["Several objectives: the regret is the hypervolume regret (HV* − HV) / HV* of the feasible points "
                  "so far (HV: the volume they dominate inside the reference point's box); *HV / HV\\** and *log10 HV "
                  "regret* (log10(HV* − HV)) are medians over seeds at the end of the budget; a negative regret is "
                  "a front beyond the stored one (a stored front's hypervolume is a lower bound).", ""]
    if invocation:
        lines += [f"Last invocation: {invocation.get('started')} – {invocation.get('finished')}, backend "
                  f"{invocation.get('backend')}, workers {invocation.get('workers')}, "
                  f"{invocation.get('seconds', 0):.1f} s wall, status {invocation.get('status')}, host "
                  f"{invocation.get('host')}.", ""]
    return "\n".join(lines)


# ============================================================================ writing
def _reference_doc(ref: Any) -> dict[str, Any] | None:
    if ref is None:
        return None
    doc = {"value": ref.value, "scale": ref.scale, "command": ref.command}
    if isinstance(ref, HypervolumeReference):
        doc.update(kind="max_hypervolume", objectives=list(ref.objective_names),
                   reference_point=list(ref.reference_point))
    return doc


def _records(df: pd.DataFrame) -> list[dict[str, Any]]:
    return [jsonable({k: (None if v is pd.NA else v) for k, v in r.items()}) for r in df.to_dict("records")]


def write_benchmark_outputs(config: BenchmarkConfig, out_dir: str | os.PathLike, fsync: bool = True,
                            invocation: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Compute every table from the records in ``out_dir`` and write report.md, leaderboard.md,
    summary.csv, runs.csv, data_profile.csv, benchmark.json and the figures. Returns
    ``{"files": {name: path}, "per_run", "per_problem", "profile", "leaderboard"}``."""
    from wingbo.jobs.benchmark.figures import plot_data_profile, plot_regret
    from wingbo.plots import save_figure

    out = Path(out_dir)
    refs = references(config)
    frames = run_frames(config, out)
    per_run = summarize_benchmark_runs(config, out, refs, frames)
    per_problem = summarize_problems(config, per_run)
    profile = data_profile(config, per_run, refs)
    board = leaderboard(config, per_problem, profile)
    files: dict[str, Path] = {}

    def text(name: str, s: str) -> None:
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / name, s, fsync=fsync)
        files[name] = out / name

    text("report.md", report_markdown(config, per_problem, board, refs, invocation))
    text("leaderboard.md", "\n".join([f"# Leaderboard `{config.name}`", ""] + leaderboard_markdown(config, board))
         + "\n")
    text("summary.csv", per_problem.to_csv(index=False))
    text("runs.csv", per_run.to_csv(index=False))
    text("data_profile.csv", profile.to_csv(index=False))
    text("leaderboard.csv", board.to_csv(index=False))
    doc: dict[str, Any] = {"format": "wingbo-benchmark", "format_version": 1, "config": config.to_dict(),
                           "references": {p: _reference_doc(r) for p, r in refs.items()},
                           "leaderboard": _records(board), "problems": _records(per_problem), "runs": _records(per_run),
                           "invocation": jsonable(dict(invocation or {})), "updated": utc_now_iso(),
                           "versions": package_versions()}
    old = out / "benchmark.json"
    try:
        doc["invocations"] = json.loads(old.read_text()).get("invocations", []) if old.is_file() else []
    except (ValueError, OSError):
        doc["invocations"] = []
    if invocation:
        doc["invocations"].append(jsonable({k: v for k, v in invocation.items() if k != "runs"}))
    text("benchmark.json", json.dumps(doc, indent=2, allow_nan=False) + "\n")

    for problem in config.problems:
        ref = refs.get(problem)
        curves: dict[str, np.ndarray] = {}
        for spec in config.methods:
            cols = []
            for seed in config.seeds:
                df = frames.get((problem, spec.label, seed))
                if df is None or ref is None:
                    continue
                c = run_regret_curve(df, ref)
                cols.append(np.concatenate([c, np.full(config.budget - len(c), np.nan)]))
            if cols:
                curves[spec.label] = np.stack(cols, axis=1)
        if curves:
            (out / problem).mkdir(parents=True, exist_ok=True)
            published = {f"{c.label}, published": regret_curve(c.curve()[: config.budget], ref.value, ref.scale)
                         for c in published_curves(problem)}  # to the suite's budget, like the runs
            kind = "hypervolume regret" if isinstance(ref, HypervolumeReference) else "regret"
            fig = plot_regret(curves, title=f"{problem}: normalised {kind}, {len(config.seeds)} seeds",
                              published=published)
            for p in save_figure(fig, out / problem / "convergence"):
                files[f"{problem}/{Path(p).name}"] = Path(p)
    if len(profile) and profile["fraction"].notna().any():
        fig = plot_data_profile(profile, [m.label for m in config.methods])
        for p in save_figure(fig, out / "data_profile"):
            files[Path(p).name] = Path(p)
    return {"files": files, "per_run": per_run, "per_problem": per_problem, "profile": profile, "leaderboard": board}
