"""``wingbo study NAME``: the design studies (mass-sweep, twist, sensitivity, robustness), each a
resumable grid of points ending in a markdown report and figures."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from wingbo.cli.common import CommandError, grid_exit_status

__all__ = ["register"]

NAMES = ("mass-sweep", "twist", "sensitivity", "robustness")

_EPILOG = """
studies:
  mass-sweep   minimum P* and the optimal wing for body masses 2..100 g (bo-grad, confirmed by the
               reference optimiser); P*, f, L, C_R, Re against mass; a power law P* ~ m^k with its
               95 % interval; the active bounds and constraints per mass
  twist        the twisted and the flat wing (theta_tip = theta_root) at every mass: power saved [%]
  sensitivity  Sobol first-order and total indices (SALib; intervals from independently scrambled
               samples; box and the optimum's neighbourhood; cross-checked by an independent sample of
               twice the size, and by FAST), gradient elasticities, the paper's one-at-a-time study
  robustness   P* and the lift margin under +- tolerances (Monte Carlo), and the robust optimum with
               P(lift < m g) <= alpha (chance constraint on common random numbers)

layout: OUT/runs/<point>-seed<k>/point.json (one directory per point), OUT/report.md, OUT/*.csv,
OUT/*.png/.svg, OUT/study.json. Rerunning the same command skips the finished points and resumes the
others (after Ctrl-C or a kill).

examples:
  wingbo study mass-sweep --workers 2                       # 20 masses, 2 g .. 100 g
  wingbo study mass-sweep --masses 5,10,20 --budget 40
  wingbo study twist --masses 10,30,60 --workers 2
  wingbo study sensitivity --n-base 4096 --replicates 8 --workers 2
  wingbo study robustness --tolerance f_hz=0.2 --tolerance phi_m_deg=2 --alpha 0.05,0.01
  wingbo study mass-sweep --config my_sweep.toml --report-only --out data/runs/study-mass-sweep
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="design studies: power against mass, twist, sensitivity, robustness",
                       description="Run a design study as a resumable grid of points (local worker processes or "
                                   "Ray), then write its report (markdown tables) and figures.",
                       epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", choices=NAMES, metavar="NAME", help="the study: " + ", ".join(NAMES))
    p.add_argument("--config", "-c", metavar="FILE", help="study config (TOML; keys as in docs/studies.md)")
    p.add_argument("--out", "-o", metavar="DIR", help="results folder (default data/runs/study-NAME)")
    s = p.add_argument_group("settings (each replaces the config's)")
    s.add_argument("--masses", metavar="G,G", help="mass-sweep, twist: body masses [g], comma-separated")
    s.add_argument("--budget", type=int, metavar="N",
                   help="mass-sweep, twist: the optimiser's evaluations per mass at most (it stops at convergence)")
    s.add_argument("--method", metavar="NAME", help="mass-sweep, twist: the optimiser (default bo-grad)")
    s.add_argument("--n-base", type=int, metavar="N", help="sensitivity: Saltelli's N per replicate (a power of 2)")
    s.add_argument("--replicates", type=int, metavar="R",
                   help="sensitivity: independently scrambled Saltelli samples (1: one sample, bootstrap interval)")
    s.add_argument("--n-fast", type=int, metavar="N", help="sensitivity: FAST's N per variable")
    s.add_argument("--radius", type=float, metavar="R",
                   help="sensitivity: the optimum's neighbourhood, +- R of each variable's box span")
    s.add_argument("--tolerance", action="append", metavar="VAR=T",
                   help="robustness: +- tolerance of a variable in display units (repeatable; replaces the "
                        "default set)")
    s.add_argument("--alpha", metavar="A,A", help="robustness: allowed P(lift < m g) of the robust optima")
    s.add_argument("--n-samples", type=int, metavar="N", help="robustness: Monte Carlo samples")
    s.add_argument("--mass-g", type=float, metavar="G", help="sensitivity, robustness: body mass [g]")
    s.add_argument("--space", choices=("table1", "scaling-law"), help="the box (default: the study's)")
    s.add_argument("--seed", type=int, metavar="K", help="the seed of every point")
    r = p.add_argument_group("execution")
    r.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local = worker processes on this machine (default); ray = one Ray task per point")
    r.add_argument("--address", metavar="ADDRESS", help="Ray cluster to connect to (default: start a local one)")
    r.add_argument("--workers", type=int, metavar="W", help="points at a time (default 1 locally; all CPUs on Ray)")
    r.add_argument("--report-only", action="store_true", help="run nothing; rewrite the report from the points")
    r.add_argument("--no-progress", action="store_true", help="no progress lines")
    p.set_defaults(func=_study)


def _numbers(text: str, flag: str) -> list[float]:
    try:
        return [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise CommandError(f"{flag} takes comma-separated numbers, got {text!r}") from None


def _config(args: argparse.Namespace, base: dict | None = None):
    from wingbo.jobs.studies import STUDIES
    from wingbo.jobs.studies.config import config_from_doc, load_study_config

    cls = STUDIES[args.name].config_cls
    if base is not None:
        config = config_from_doc(cls, base, "config.json")
    else:
        config = load_study_config(cls, args.config) if args.config else cls()
    doc = config.to_dict()
    given = {k for k in ("masses", "budget", "method", "n_base", "replicates", "n_fast", "radius", "tolerance", "alpha",
                         "n_samples", "mass_g", "space", "seed") if getattr(args, k) is not None}
    allowed = {"mass-sweep": {"masses", "budget", "method", "space", "seed"},
               "sensitivity": {"n_base", "replicates", "n_fast", "radius", "mass_g", "space", "seed"},
               "robustness": {"tolerance", "alpha", "n_samples", "mass_g", "space", "seed"}}
    allowed["twist"] = allowed["mass-sweep"]
    bad = sorted(given - allowed[args.name])
    if bad:
        raise CommandError(f"{', '.join('--' + b.replace('_', '-') for b in bad)} do(es) not apply to the "
                           f"{args.name} study")
    if not given:
        return config
    if args.masses is not None:
        doc["masses_g"] = _numbers(args.masses, "--masses")
    if args.alpha is not None:
        doc["alphas"] = _numbers(args.alpha, "--alpha")
    if args.tolerance is not None:
        tol = {}
        for item in args.tolerance:
            name, sep, value = item.partition("=")
            try:
                tol[name.strip()] = float(value)
            except ValueError:
                raise CommandError(f"--tolerance takes VAR=T (e.g. f_hz=0.1), got {item!r}") from None
            if not sep:
                raise CommandError(f"--tolerance takes VAR=T (e.g. f_hz=0.1), got {item!r}")
        doc["tolerances"] = tol
    for k in ("budget", "method", "n_base", "replicates", "n_fast", "radius", "n_samples", "seed"):
        if getattr(args, k) is not None:
            doc[k] = getattr(args, k)
    for k in ("mass_g", "space"):
        if getattr(args, k) is not None:
            doc["problem"] = {**doc["problem"], k: getattr(args, k)}
    return config_from_doc(cls, doc, "command line")


def _study(args: argparse.Namespace) -> int:
    out = Path(args.out) if args.out else Path("data") / "runs" / f"study-{args.name}"
    if args.report_only and not args.config and (out / "config.json").is_file():
        # the settings the folder was run with, unless the command line gives others
        args.config = None
        config = _config(args, base=json.loads((out / "config.json").read_text()))
    else:
        config = _config(args)
    if args.report_only:
        from wingbo.jobs.studies import study_report

        files = study_report(config, out)
        print(f"wrote {', '.join(sorted(files))} in {out}")
        return 0
    from wingbo.jobs.studies import run_study

    result = run_study(config, out, backend=args.backend, address=args.address, workers=args.workers,
                       progress=not args.no_progress, log=lambda s: print(s, file=sys.stderr, flush=True))
    report = out / "report.md"
    if report.is_file():
        print(report.read_text(), end="")
    else:
        print(json.dumps({"status": result.status}))
    return grid_exit_status(result)
