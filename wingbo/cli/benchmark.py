"""``wingbo benchmark``: problems x methods x seeds x budget from a TOML config (or the default
suite), every sample recorded through the runner; regret tables, data profiles, a leaderboard."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wingbo.cli.common import grid_exit_status

__all__ = ["register"]

_EPILOG = """
layout: OUT/runs/<problem>/<method>-seed<k>/ (one run directory per run), OUT/report.md
(leaderboard + one table per problem), leaderboard.md/.csv, summary.csv, runs.csv,
data_profile.csv/.png/.svg, <problem>/convergence.png/.svg, benchmark.json.
Rerunning the same command skips finished runs and resumes unfinished ones.

examples:
  wingbo benchmark                                                   # the default suite (~15 min, 2 cores)
  wingbo benchmark --list                                            # problems, methods, reference optima
  wingbo benchmark --problems hover,welded-beam --methods bo,cma --seeds 3 --budget 100
  wingbo benchmark --config experiments/configs/benchmark_full.toml --workers 2
  wingbo benchmark --backend ray --workers 2
  wingbo benchmark --report-only --out results/benchmark-default    # redraw the report from the records
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("benchmark", help="benchmark optimisers on the problem suite: regret tables, data profiles, "
                                         "leaderboard",
                       description="Run every method of a benchmark config on every problem with every seed (each "
                                   "run recorded through the runner), then write per-problem regret tables and "
                                   "convergence figures, Moré-Wild data profiles and a leaderboard. Resumable. "
                                   "Without --config: the default suite (experiments/configs/benchmark_default.toml).",
                       epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", "-c", metavar="FILE", help="benchmark config (TOML); default: the default suite")
    p.add_argument("--out", "-o", metavar="DIR", help="results folder (default results/benchmark-<config name>)")
    s = p.add_argument_group("what to run (each replaces the config's)")
    s.add_argument("--problems", metavar="A,B", help="comma-separated problem names (see --list)")
    s.add_argument("--methods", metavar="A,B", help="comma-separated method names (registered optimisers)")
    s.add_argument("--seeds", type=int, metavar="N", help="seeds 0 .. N-1")
    s.add_argument("--budget", type=int, metavar="N", help="evaluations per run")
    r = p.add_argument_group("execution")
    r.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local = worker processes on this machine (default); ray = one Ray task per run")
    r.add_argument("--address", metavar="ADDRESS", help="Ray cluster to connect to (default: start a local one)")
    r.add_argument("--workers", type=int, metavar="W", help="runs at a time (default 1 locally; all CPUs on Ray)")
    r.add_argument("--report-only", action="store_true", help="run nothing; rewrite the report from the records")
    r.add_argument("--no-progress", action="store_true", help="no progress bars (a line per finished run remains)")
    r.add_argument("--list", action="store_true", help="list the problems (with reference optima) and methods; "
                                                       "run nothing")
    p.set_defaults(func=_benchmark)


def _config(args: argparse.Namespace):
    from wingbo.jobs.benchmark import BenchmarkConfig, benchmark_config_from_dict, load_benchmark_config

    config = load_benchmark_config(args.config) if args.config else BenchmarkConfig()
    if not (args.problems or args.methods or args.seeds is not None or args.budget is not None):
        return config
    doc = config.to_dict()
    if args.problems is not None:
        doc["problems"] = [s.strip() for s in args.problems.split(",") if s.strip()]
    if args.methods is not None:
        doc["methods"] = [s.strip() for s in args.methods.split(",") if s.strip()]
    if args.seeds is not None:
        doc.pop("seeds")
        doc["n_seeds"] = args.seeds
    if args.budget is not None:
        doc["budget"] = args.budget
    return benchmark_config_from_dict(doc, source="command line")


def _list() -> int:
    from wingbo.optim.registry import METHODS, missing_dependency
    from wingbo.problems.mo_suites import MO_SUITE
    from wingbo.problems.registry import problem_names, reference_optimum, suite_problem

    print("problems (--problems):")
    for name in problem_names():
        e, ref = suite_problem(name), reference_optimum(name)
        opt = f"f* = {ref.value:.8g}" if ref is not None else "no reference optimum"
        if name in MO_SUITE:  # several objectives: the reference is the largest known hypervolume
            hv = e.build().max_hypervolume
            opt = f"HV* = {hv:.8g}" if hv is not None else "no max hypervolume"
        print(f"  {name:28s} d={e.dim:<3d} m={e.n_constraints:<3d} {opt:24s} {e.description}")
    print("methods (--methods):")
    for m in METHODS:
        why = missing_dependency(m)
        print(f"  {m:12s} {'available' if why is None else 'not installed: ' + why}")
    return 0


def _benchmark(args: argparse.Namespace) -> int:
    if args.list:
        return _list()
    config = _config(args)
    out = Path(args.out) if args.out else Path("results") / f"benchmark-{config.name}"
    if args.report_only:
        from wingbo.jobs.benchmark import benchmark_report

        rep = benchmark_report(config, out)
        print(f"wrote {', '.join(sorted(rep['files']))} in {out}")
        return 0
    from wingbo.jobs.benchmark import run_benchmark

    result = run_benchmark(config, out, backend=args.backend, address=args.address, workers=args.workers,
                           progress=not args.no_progress, log=lambda s: print(s, file=sys.stderr, flush=True))
    print((out / "leaderboard.md").read_text(), end="")
    print(f"\nfull report: {out / 'report.md'}")
    return grid_exit_status(result)
