"""``wingbo reproduce``: the paper's Table 2 values and Figures 8-11, as a report and figures."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from wingbo.cli.common import CommandError
from wingbo.errors import WingboError

__all__ = ["register", "DEFAULT_OUT"]

DEFAULT_OUT = "results/reproduction"

#: the first words of the progress line that ends each stage of the report
_STAGES = ("Table 2 design", "sensitivity study", "pitch-amplitude maps", "best design", "figures written")

_EPILOG = """
writes into --out (created):
  report.md             paper values next to ours, the best design, the sensitivity table, figures
  figure8..figure11     .png and .svg (--formats): Figures 8 (b)-(f), 9, 10, 11 of the paper
  values.json           every number of the report; values.csv the main table;
  sensitivity.csv, sensitivity_sweeps.csv

examples:
  wingbo reproduce                           # full resolution into results/reproduction/
  wingbo reproduce --quick --out /tmp/repro  # coarse smoke run (seconds)
  wingbo reproduce --best-design wingbo/data/reference_optimum.json

The best design is read from wingbo/data/reference_optimum.json when it exists, else a short
built-in multi-start SLSQP search runs (about a minute).
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="reproduce the paper's Table 2 and Figures 8-11 (report + figures)",
                       description="Reproduce the paper's reported values and Figures 8-11 with the wingbo "
                                   "UBET model: a Markdown report, PNG/SVG figures and machine-readable values.",
                       epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", "-o", metavar="DIR", default=DEFAULT_OUT,
                   help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--quick", action="store_true",
                   help="coarse settings (fast scheme, 5 sweep points, 7 x 7 maps, short search): a smoke run")
    p.add_argument("--n-span", type=int, default=None, metavar="N",
                   help="span nodes of the Gauss scheme (default 12; quick 6)")
    p.add_argument("--n-time", type=int, default=None, metavar="M",
                   help="time nodes per quarter period of the Gauss scheme, even (default 40; quick 20)")
    p.add_argument("--sensitivity-points", type=int, default=None, metavar="K",
                   help="points per variable over 0.8x..1.2x (default 41; quick 5)")
    p.add_argument("--contour-points", type=int, default=None, metavar="K",
                   help="points per axis of the pitch-amplitude maps over [0, 90] deg (default 46; quick 7)")
    p.add_argument("--best-design", metavar="FILE", default=None,
                   help="JSON file with the best design (display units); default wingbo/data/reference_optimum.json "
                        "if present, else a built-in search")
    p.add_argument("--no-progress", action="store_true", help="no progress lines (the files written are still listed)")
    p.add_argument("--formats", default="png,svg", metavar="LIST",
                   help="figure formats, comma-separated: png, svg, pdf (default png,svg)")
    p.set_defaults(func=_run)


def _resolution(args: argparse.Namespace):
    from wingbo.physics import Resolution
    from wingbo.jobs.reproduce import QUICK_RESOLUTION, REPORT_RESOLUTION

    if args.n_span is None and args.n_time is None:
        return None
    base = QUICK_RESOLUTION if args.quick else REPORT_RESOLUTION
    try:
        return Resolution(n_span=args.n_span or base.n_span, n_time=args.n_time or base.n_time, n_fine=base.n_fine)
    except ValueError as exc:
        raise CommandError(str(exc)) from None


def _run(args: argparse.Namespace) -> int:
    from wingbo.jobs.reproduce import reproduce

    formats = tuple(f.strip().lower() for f in args.formats.split(",") if f.strip())
    bad = [f for f in formats if f not in ("png", "svg", "pdf")]
    if bad or not formats:
        raise CommandError(f"--formats: unknown format(s) {bad or args.formats!r}; use png, svg and/or pdf")
    for name in ("sensitivity_points", "contour_points"):
        v = getattr(args, name)
        if v is not None and v < 2:
            raise CommandError(f"--{name.replace('_', '-')} must be >= 2, got {v}")
    best = None
    if args.best_design is not None:  # read and checked before anything is computed or created
        from wingbo.jobs.reproduce.search import load_best_design_file

        try:
            best = load_best_design_file(args.best_design)
        except WingboError as exc:
            raise CommandError(f"--best-design {exc}") from None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {out} exists and is not a folder")
    resolution = _resolution(args)
    bar = None
    if args.no_progress:
        say = lambda s: None  # noqa: E731
    else:  # a bar over the report's stages (elapsed time and an estimate), with each stage's line above it
        from tqdm.auto import tqdm

        bar = tqdm(total=len(_STAGES), unit="stage", desc="wingbo reproduce", file=sys.stderr, dynamic_ncols=True,
                   leave=False)

        def say(s: str) -> None:
            bar.write(s, file=sys.stderr)
            if s.startswith(_STAGES) and not s.startswith("best design: no "):
                bar.update(1)
    t0 = time.perf_counter()
    try:
        result = reproduce(out, resolution=resolution, sensitivity_points=args.sensitivity_points,
                           contour_points=args.contour_points, best_design=best, quick=args.quick,
                           formats=formats, progress=say)
    except FileNotFoundError as exc:
        raise CommandError(str(exc)) from None
    except PermissionError as exc:
        raise CommandError(f"cannot write to {out}: {exc.strerror}") from None
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    print(f"wrote {len(result.files)} files to {out}/ in {seconds:.1f} s:")
    for name in sorted(result.files):
        print(f"  {result.files[name]}")
    return 0
