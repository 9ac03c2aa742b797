"""``wingbo runs``: one line per run directory (method, seed, evaluations, best design, stop reason)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import pandas as pd

from wingbo.cli.common import CommandError, one_line_errors
from wingbo.errors import RecordsError
from wingbo.records import is_run_dir, summarize_run

__all__ = ["register", "runs_table"]


def register(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("runs", help="summarise run directories (method, seed, evaluations, best design, ...)",
                       description="Print one line per run: method, seed, evaluations, feasible fraction, best "
                                   "feasible objective (P* for the hover problem) and its design, time per iteration.")
    r.add_argument("dirs", nargs="+", metavar="DIR", help="run directories, or folders that contain run directories")
    r.add_argument("--format", choices=("table", "csv", "json"), default="table", help="output format (default table)")
    r.set_defaults(func=_runs)
    one_line_errors(r, "runs")


def _find_runs(dirs: list[str]) -> list[Path]:
    found: list[Path] = []
    for d in dirs:
        p = Path(d)
        if not p.exists():
            raise CommandError(f"{p}: no such directory")
        if is_run_dir(p):
            found.append(p)
            continue
        children = sorted(c for c in p.iterdir() if c.is_dir() and is_run_dir(c)) if p.is_dir() else []
        if not children:
            raise CommandError(f"{p}: not a wingbo run directory and holds none")
        found += children
    return found


def runs_table(dirs: list[str | Path]) -> pd.DataFrame:
    """One row per run (see ``records.summarize_run``), design columns flattened."""
    rows = []
    for p in _find_runs([str(d) for d in dirs]):
        try:
            s = summarize_run(p)
        except RecordsError as exc:
            raise CommandError(str(exc)) from None
        row = {"run": p.name, "method": s["method"], "seed": s["seed"], "evaluations": s["evaluations"],
               "budget": s["budget"], "feasible_fraction": s["feasible_fraction"], "best": s["best_objective"],
               "best_eval_index": s["best_eval_index"], **s["design"],
               "seconds_per_iteration": s["seconds_per_iteration"], "status": s["status"], "run_dir": str(p),
               "problem": s["problem"]}
        rows.append(row)
    return pd.DataFrame(rows)


def _runs(args: argparse.Namespace) -> int:
    table = runs_table(args.dirs)
    if args.format == "csv":
        print(table.to_csv(index=False), end="")
        return 0
    if args.format == "json":
        print(table.to_json(orient="records", indent=2))
        return 0
    hover = set(table["problem"].dropna()) == {"hover"}
    show = table.drop(columns=["run_dir", "problem", "best_eval_index"]).copy()
    show["evaluations"] = [f"{n}/{b}" for n, b in zip(table["evaluations"], table["budget"])]
    show = show.drop(columns=["budget"])
    show["feasible_fraction"] = [f"{100 * v:.0f}%" if math.isfinite(v) else "-" for v in table["feasible_fraction"]]
    show = show.rename(columns={"evaluations": "evals", "feasible_fraction": "feasible",
                                "best": "best P* [W/g]" if hover else "best objective",
                                "seconds_per_iteration": "s/iter"})
    with pd.option_context("display.max_columns", None, "display.width", 250):
        print(show.to_string(index=False, na_rep="-", float_format=lambda v: f"{v:.5g}"))
    return 0
