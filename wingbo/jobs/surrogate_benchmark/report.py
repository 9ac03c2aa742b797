"""The benchmark's report: a table of every cell, a Markdown summary and log-log learning curves.

``collect(out)`` reads ``out/cells/*.json`` into one row per cell; ``markdown_report`` gives
the learning-curve table (median / 95th-percentile relative error of lift, power and P* on the
box test set, feasibility accuracy on both test sets, fit time and prediction throughput),
the gradient-enhanced-vs-plain comparison at equal designs and at equal compute (a design
with autograd gradients costs about three plain evaluations: forward plus backward), and the
cells not run; ``plot_learning_curves`` draws the curves (``wingbo.plots`` style: Agg
canvas, no pyplot).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Sequence

import pandas as pd

from wingbo._util.atomic_files import atomic_write_text

__all__ = ["collect", "markdown_report", "plot_learning_curves", "write_report", "GRADIENT_PAIRS",
           "GRADIENT_COST"]

#: (gradient-enhanced model, its plain counterpart)
GRADIENT_PAIRS = (("mlp-sobolev", "mlp"), ("gp-grad", "gp"), ("smt-genn", "mlp"))
#: cost of one design with gradients in plain evaluations (forward + backward ~ 3 forward passes)
GRADIENT_COST = 3.0
_QUANTITIES = ("lift", "power", "p_star")


def collect(out: str | Path) -> pd.DataFrame:
    """One row per cell file: model, n, seed, fit time, throughput and every metric
    (``box_lift_median_rel``, ``boundary_feasibility_accuracy``, ...)."""
    rows = []
    for path in sorted((Path(out) / "cells").glob("*.json")):
        rec = json.loads(path.read_text())
        row = {"model": rec["model"], "n": rec["n"], "seed": rec["seed"], "fit_seconds": rec["fit_seconds"],
               "predict_designs_per_s": rec["predict_designs_per_s"], "uses_gradients": rec["uses_gradients"],
               "epochs": (rec.get("card", {}).get("fit_info") or {}).get("epochs")}
        for split, m in rec["metrics"].items():
            for q in _QUANTITIES:
                for k, v in m[q].items():
                    row[f"{split}_{q}_{k}"] = v
            row[f"{split}_feasibility_accuracy"] = m["feasibility_accuracy"]
            row[f"{split}_n"] = m["n"]
        rows.append(row)
    return pd.DataFrame(rows)


def _mean_over_seeds(df: pd.DataFrame) -> pd.DataFrame:
    num = df.drop(columns=["seed"]).groupby(["model", "n"], as_index=False).mean(numeric_only=True)
    num["seeds"] = df.groupby(["model", "n"]).size().values
    return num.sort_values(["model", "n"])


def _pct(v: float) -> str:
    return "" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.3g}"


def markdown_report(df: pd.DataFrame, skipped: Sequence[tuple[str, int, str]] = (), title: str = "") -> str:
    """The Markdown summary of ``collect``'s frame (means over seeds); ``skipped``: (model, n,
    reason) of the cells not run."""
    lines = [f"# {title or 'Surrogate benchmark'}", ""]
    if df.empty:
        return "\n".join(lines + ["No cells yet.", ""])
    m = _mean_over_seeds(df)
    has_b = "boundary_lift_median_rel" in m
    lines += ["Relative errors in % (lift relative to max(|true|, 0.1 g), power to max(true, 1 mW), P* likewise); "
              "box: the box test set; boundary: designs with |slack_lift| within the band; feasibility accuracy in %; "
              "fit in s; predict in designs/s (float64, no autograd). Means over seeds.", "",
              "| model | n | seeds | lift med | lift p95 | power med | power p95 | P* med | P* p95 | P* R² | feas. acc. box"
              + (" | lift med bnd | feas. acc. bnd" if has_b else "") + " | fit s | predict /s |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---:"
              + (" | ---: | ---:" if has_b else "") + " | ---: | ---: |"]
    for _, r in m.iterrows():
        cells = [r["model"], f"{int(r['n']):,}", str(int(r["seeds"])), _pct(r["box_lift_median_rel"]),
                 _pct(r["box_lift_p95_rel"]), _pct(r["box_power_median_rel"]), _pct(r["box_power_p95_rel"]),
                 _pct(r["box_p_star_median_rel"]), _pct(r["box_p_star_p95_rel"]), f"{r['box_p_star_r2']:.6f}",
                 _pct(r["box_feasibility_accuracy"])]
        if has_b:
            cells += [_pct(r["boundary_lift_median_rel"]), _pct(r["boundary_feasibility_accuracy"])]
        cells += [f"{r['fit_seconds']:.3g}", f"{r['predict_designs_per_s']:,.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Gradient-enhanced vs plain", "",
              f"Equal designs: both at n. Equal compute: the gradient-enhanced model at n against the plain one at "
              f"{GRADIENT_COST:g} n (the nearest size run), since a design with autograd gradients costs about "
              f"{GRADIENT_COST:g} plain evaluations. Box test set, median / p95 relative error in %.", "",
              "| gradient-enhanced | n | lift med / p95 | power med / p95 | plain | n | lift med / p95 | power med / p95 |",
              "| --- | ---: | --- | --- | --- | ---: | --- | --- |"]
    by = {(r["model"], int(r["n"])): r for _, r in m.iterrows()}
    sizes = sorted({int(n) for n in m["n"]})
    for ge, plain in GRADIENT_PAIRS:
        for n in sorted(n for (mm, n) in by if mm == ge):
            for target in dict.fromkeys((n, min(sizes, key=lambda s: abs(math.log(s / (GRADIENT_COST * n)))))):
                if (plain, target) not in by:
                    continue
                a, b = by[(ge, n)], by[(plain, target)]
                f = lambda r, q: f"{_pct(r[f'box_{q}_median_rel'])} / {_pct(r[f'box_{q}_p95_rel'])}"  # noqa: E731
                lines.append(f"| {ge} | {n:,} | {f(a, 'lift')} | {f(a, 'power')} | {plain} | {target:,} | "
                             f"{f(b, 'lift')} | {f(b, 'power')} |")
    if skipped:
        lines += ["", "## Not run", ""]
        reasons: dict[tuple[str, str], list[int]] = {}
        for model, n, why in skipped:
            reasons.setdefault((model, why), []).append(n)
        for (model, why), ns in reasons.items():
            lines.append(f"- {model}: n = {', '.join(f'{n:,}' for n in sorted(set(ns)))}: {why}")
    return "\n".join(lines) + "\n"


def plot_learning_curves(df: pd.DataFrame, split: str = "box", stat: str = "median_rel"):
    """Log-log learning curves: ``stat`` of the relative error of lift, power and P* against
    n_train, one line per model (means over seeds), plus fit time. Returns a ``Figure``."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from wingbo.plots import PAGE_WIDTH_IN, STYLE

    m = _mean_over_seeds(df)
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(PAGE_WIDTH_IN, 5.5), layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(2, 2).ravel()
        models = list(dict.fromkeys(m["model"]))
        colors = {mod: f"C{i % 10}" for i, mod in enumerate(models)}
        for ax, q, label in zip(axes, _QUANTITIES, ("lift", "power", "P*")):
            col = f"{split}_{q}_{stat}"
            for mod in models:
                r = m[m["model"] == mod]
                if col in r and r[col].notna().any():
                    ax.loglog(r["n"], 100 * r[col], marker="o", ms=3, color=colors[mod],
                              linestyle="--" if r["uses_gradients"].any() else "-", label=mod)
            ax.set_xlabel("training designs n")
            ax.set_ylabel(f"{label}: {stat.replace('_rel', '')} rel. error [%]")
            ax.set_title(f"{label} ({split} test set)")
        ax = axes[3]
        for mod in models:
            r = m[m["model"] == mod]
            ax.loglog(r["n"], r["fit_seconds"], marker="o", ms=3, color=colors[mod],
                      linestyle="--" if r["uses_gradients"].any() else "-", label=mod)
        ax.set_xlabel("training designs n")
        ax.set_ylabel("fit time [s]")
        ax.set_title("fit time")
        axes[0].legend(fontsize=6, ncol=2)
    return fig


def write_report(out: str | Path, skipped: Sequence[tuple[str, int, str]] = (), title: str = "") -> Path:
    """``out/results.csv``, ``out/report.md`` and the figures ``out/learning_curves_*.png/.svg``."""
    from wingbo.plots import save_figure

    out = Path(out)
    df = collect(out)
    df.to_csv(out / "results.csv", index=False)
    atomic_write_text(out / "report.md", markdown_report(df, skipped, title))
    if not df.empty:
        for split in ("box", "boundary"):
            if f"{split}_lift_median_rel" in df:
                for stat in ("median_rel", "p95_rel"):
                    save_figure(plot_learning_curves(df, split, stat), out / f"learning_curves_{split}_{stat}")
    return out / "report.md"
