"""``wingbo runs``: one line per run directory (method, seed, evaluations, best design, stop reason;
the hypervolume and its log10 regret for multi-objective runs)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import pandas as pd

from wingbo.cli.common import CommandError, one_line_errors
from wingbo.errors import RecordsError
from wingbo.records import is_run_dir, repair_run, summarize_run

__all__ = ["register", "runs_table"]


_EPILOG = """
examples:
  wingbo runs runs/                         # one line per run directory under runs/
  wingbo runs runs/bo-s0-* --format csv
  wingbo runs repair runs/bo-s0-20261216     # quarantine damaged parts, keep the consistent records

A run that cannot be read is reported on its own line (on stderr) and the others are listed;
the exit status is 0 unless --strict. A run with a gap in its eval_index (a lost part) is
flagged in its status and by a warning line. "repair" keeps the longest complete prefix of a run's
evaluations, moves every damaged or inconsistent file (and the optimiser checkpoint) into
DIR/quarantine/, and marks the run repaired; rerunning its wingbo optimize (or compare)
command then resumes it exactly, re-evaluating the lost evaluations. Nothing is deleted.
"""


def register(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("runs", help="summarise run directories (method, seed, evaluations, best design, ...); "
                                    "'runs repair DIR' mends a damaged one",
                       description="Print one line per run: method, seed, evaluations, feasible fraction, best "
                                   "feasible objective (P* for the hover problem) and its design, time per iteration, "
                                   "status and stop reason; for multi-objective runs the hypervolume of the feasible "
                                   "front and its log10 regret against the exact front's (where it is known). "
                                   "'wingbo runs repair DIR ...' repairs damaged runs.",
                       epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("dirs", nargs="+", metavar="DIR",
                   help="run directories, or folders that contain run directories; or 'repair' followed by run "
                        "directories (a folder literally named repair: write ./repair)")
    r.add_argument("--format", choices=("table", "csv", "json"), default="table", help="output format (default table)")
    r.add_argument("--strict", action="store_true", help="exit with status 2 when a run cannot be read or has a gap in its evaluations")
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


def runs_table(dirs: list[str | Path]) -> tuple[pd.DataFrame, list[tuple[Path, str]]]:
    """(one row per readable run (see ``records.summarize_run``, design columns flattened;
    ``hypervolume`` and ``log_hypervolume_regret`` NaN for one-objective runs),
    [(run directory, problem) for every run that cannot be read])."""
    rows, bad = [], []
    for p in _find_runs([str(d) for d in dirs]):
        try:
            s = summarize_run(p)
        except RecordsError as exc:
            bad.append((p, str(exc)))
            continue
        rows.append({"run": p.name, "method": s["method"], "seed": s["seed"], "evaluations": s["evaluations"],
                     "budget": s["budget"], "feasible_fraction": s["feasible_fraction"], "best": s["best_objective"],
                     "best_eval_index": s["best_eval_index"], "hypervolume": s["hypervolume"],
                     "log_hypervolume_regret": s["log_hypervolume_regret"], **s["design"],
                     "seconds_per_iteration": s["seconds_per_iteration"], "status": s["status"],
                     "stop_reason": s["stop_reason"], "run_dir": str(p), "problem": s["problem"],
                     "missing": _ranges(s["missing"])})
    return pd.DataFrame(rows), bad


def _ranges(gaps: list[tuple[int, int]]) -> str:
    """``[(3, 4), (9, 9)]`` -> ``"3-4, 9"`` ('' for none)."""
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in gaps)


def _repair(dirs: list[str]) -> int:
    if not dirs:
        raise CommandError("repair: give the run directories to repair")
    for d in dirs:
        report = repair_run(d)
        print(report.describe())
        if report.changed:
            print(f"  to resume it: rerun its wingbo optimize command, e.g. wingbo optimize --run-dir {d}")
    return 0


def _runs(args: argparse.Namespace) -> int:
    if args.dirs[0] == "repair":
        return _repair(args.dirs[1:])
    table, bad = runs_table(args.dirs)
    for p, why in bad:
        print(f"wingbo runs: unreadable run {p}: {why}", file=sys.stderr)
    gappy = table[table["missing"] != ""] if len(table) else table
    for _, row in gappy.iterrows():
        print(f"wingbo runs: warning: {row['run_dir']}: evaluation(s) {row['missing']} missing (a gap in eval_index); "
              f"to keep its consistent records and resume: wingbo runs repair {row['run_dir']}", file=sys.stderr)
    status = 2 if ((bad or len(gappy)) and args.strict) else 0
    if not len(table):
        return status
    if args.format == "csv":
        print(table.to_csv(index=False), end="")
        return status
    if args.format == "json":
        print(table.to_json(orient="records", indent=2))
        return status
    hover = set(table["problem"].dropna()) == {"hover"}
    show = table.drop(columns=["run_dir", "problem", "best_eval_index"]).copy()
    if table["hypervolume"].isna().all():  # one-objective runs only
        show = show.drop(columns=["hypervolume", "log_hypervolume_regret"])
    show["evaluations"] = [f"{n}/{b}" for n, b in zip(table["evaluations"], table["budget"])]
    show = show.drop(columns=["budget"])
    show["feasible_fraction"] = [f"{100 * v:.0f}%" if math.isfinite(v) else "-" for v in table["feasible_fraction"]]
    # None (not stopped by a rule) may arrive as NaN once pandas has built the column
    show["stop_reason"] = [r.split(":")[0] if isinstance(r, str) and r else "-" for r in table["stop_reason"]]
    show["status"] = [f"{st} (gap: {m})" if m else st for st, m in zip(table["status"], table["missing"])]
    show = show.drop(columns=["missing"])
    show = show.rename(columns={"evaluations": "evals", "feasible_fraction": "feasible",
                                "best": "best P* [W/g]" if hover else "best objective",
                                "seconds_per_iteration": "s/iter", "stop_reason": "stopped by",
                                "hypervolume": "HV", "log_hypervolume_regret": "log10 HV regret"})
    with pd.option_context("display.max_columns", None, "display.width", 250):
        print(show.to_string(index=False, na_rep="-", float_format=lambda v: f"{v:.5g}"))
    return status
