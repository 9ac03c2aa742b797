"""``wingbo compare``: methods x seeds x budget from a TOML config, one run directory per run,
then the convergence figure and the summary tables; resumable; local or Ray backend."""

from __future__ import annotations

import argparse
from pathlib import Path

from wingbo.cli.common import CommandError, grid_exit_status

__all__ = ["register"]

_EPILOG = """
layout: OUT/runs/<method>-seed<k>/ (one run directory per method and seed, read with
wingbo.read_run), OUT/summary.md, summary.csv, runs.csv, comparison.json, convergence.png/.svg,
feasible_fraction.png/.svg, time_per_iteration.png/.svg.
Rerunning the same command skips finished runs and resumes unfinished ones (no lost or
duplicated samples); a larger budget in the config extends the runs.

examples:
  wingbo compare                                                  # the default comparison
  wingbo compare --config experiments/configs/compare_tiny.toml --out /tmp/tiny
  wingbo compare --workers 2                                      # 2 runs at a time, 2 local processes
  wingbo compare --backend ray --workers 2                        # a local Ray cluster, 2 runs at a time
  wingbo compare --backend ray --address auto --out /shared/compare   # an existing cluster (shared storage)
  wingbo compare --report-only --out results/compare-default      # redraw the report from the records
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="compare optimisers: methods x seeds x budget, convergence figure, tables",
                       description="Run every method of a comparison config with every seed (each run recorded "
                                   "through the runner in its own run directory), then write the convergence "
                                   "figure (best feasible P* vs evaluations, median and IQR over seeds, regret to "
                                   "the reference optimum) and summary tables. Resumable.",
                       epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", "-c", metavar="FILE", default=None,
                   help="comparison config (TOML); default: the built-in default comparison "
                        "(experiments/configs/compare_default.toml)")
    p.add_argument("--out", "-o", metavar="DIR", default=None,
                   help="results folder (default results/compare-<config name>)")
    r = p.add_argument_group("execution")
    r.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local = worker processes on this machine (default, Ray not imported); "
                        "ray = one Ray task per (method, seed) run")
    r.add_argument("--address", metavar="ADDRESS",
                   help="Ray cluster to connect to (e.g. auto, ray://host:10001); default: start a local one. "
                        "On several nodes OUT must be on shared storage")
    r.add_argument("--workers", type=int, default=None, metavar="W",
                   help="runs at a time: local, worker processes (default 1); ray, tasks in flight (and the "
                        "CPUs of a local cluster; default all CPUs)")
    r.add_argument("--report-only", action="store_true",
                   help="run nothing; rewrite the tables and figures from the records in OUT")
    r.add_argument("--no-progress", action="store_true", help="no progress bars (a line per finished run is still printed)")
    p.set_defaults(func=_compare)


def _compare(args: argparse.Namespace) -> int:
    from wingbo.jobs.compare import CompareConfig, load_config, load_reference, summarize, summarize_runs, write_outputs

    # the built-in default equals experiments/configs/compare_default.toml (tested)
    config = load_config(args.config) if args.config else CompareConfig()
    out = Path(args.out) if args.out else Path("results") / f"compare-{config.name}"
    if args.report_only:
        if not (out / "runs").is_dir():
            raise CommandError(f"{out}: no runs/ folder (nothing to report)")
        reference, note = load_reference(config)
        per_run = summarize_runs(config, out, reference)
        summary = summarize(config, per_run, reference)
        files = write_outputs(config, out, per_run, summary, reference, note)
        print(f"wrote {', '.join(sorted(files))} in {out}")
        return 0
    from wingbo.jobs.compare import run_comparison

    import sys

    result = run_comparison(config, out, backend=args.backend, address=args.address, workers=args.workers,
                            progress=not args.no_progress, log=lambda s: print(s, file=sys.stderr, flush=True))
    print((out / "summary.md").read_text(), end="")
    return grid_exit_status(result)
