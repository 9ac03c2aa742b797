"""``wingbo dataset``: evaluate N sampled designs into a chunked, resumable Parquet dataset."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from wingbo.cli.common import CommandError, add_model_options, spec_from_args
from wingbo.space import TABLE1_SPACE

__all__ = ["register", "config_from_args", "parse_bounds"]

_EPILOG = f"""
layout: OUT/part-000000.parquet, part-000001.parquet, ... (one per chunk, written atomically),
OUT/dataset_card.json and OUT/README.md (schema, units, settings, package versions, timing).
Rerunning the same command resumes a killed run; other settings in the same folder are refused.
Columns: design_index, the design in display units (r0_mm ... c_theta), its unit-cube
coordinates u0 .. u7 in the sampled box, every output; optionally hist_* and gradients.

bounds: --bounds NAME=LO:HI (display units; NAME a parameter or column name:
  {', '.join(f'{n}|{c}' for n, c in zip(TABLE1_SPACE.names, TABLE1_SPACE.columns))});
  a range reaching outside the optimisation box (--space) is sampled, with a warning

examples:
  wingbo dataset --n 100000                              # data/datasets/sobol-100000-seed0/
  wingbo dataset --n 1000000 --out datasets/big --seed 3
  wingbo dataset --n 20000 --histories 64 --gradients --bounds f=5:30 phi_m_deg=30:90
  wingbo dataset --n 1000000 --backend ray --workers 2   # a local Ray cluster with 2 CPUs
  wingbo dataset --n 10000000 --backend ray --address auto --out /shared/datasets/big

read it: from wingbo.jobs.dataset import read_dataset; df = read_dataset("datasets/sobol-100000-seed0")
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dataset", help="generate a dataset of evaluated designs for learned surrogates",
                       description="Sample N designs of the box (or a sub-box) -- scrambled Sobol, Latin hypercube "
                                   "or uniform, seeded -- evaluate them in chunks and write a Parquet dataset with "
                                   "the inputs, all outputs and optionally time histories and gradients.",
                       epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=100_000, metavar="N", help="number of designs (default 100000)")
    p.add_argument("--out", "-o", metavar="DIR",
                   help="dataset folder (default data/datasets/<sampler>-<n>-seed<seed>)")
    p.add_argument("--sampler", choices=("sobol", "lhs", "uniform"), default="sobol",
                   help="sobol = scrambled Sobol (default), lhs = Latin hypercube of all N, uniform = i.i.d.")
    p.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    p.add_argument("--bounds", nargs="+", action="extend", default=[], metavar="NAME=LO:HI",
                   help="sub-box in display units, e.g. f=5:30 theta_tip_deg=20:80 (default: the whole box)")
    p.add_argument("--chunk-size", type=int, default=None, metavar="C",
                   help="rows per part / per task (default 65536; less with --histories, to keep a part "
                        "near 128 MB)")
    p.add_argument("--batch-size", type=int, default=4096, metavar="B",
                   help="rows per evaluator call inside a chunk; bounds the working memory (default 4096)")
    p.add_argument("--histories", type=int, default=None, metavar="N",
                   help="add time-history list columns with N samples per period (default: none)")
    p.add_argument("--gradients", action="store_true",
                   help="add d lift_g / d x and d power_w / d x for the 8 inputs (autograd)")
    r = p.add_argument_group("execution")
    r.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local = this process (default); ray = one task per chunk on a Ray cluster")
    r.add_argument("--address", metavar="ADDRESS",
                   help="Ray cluster to connect to (e.g. auto, ray://host:10001); default: start a local one")
    r.add_argument("--workers", type=int, default=None, metavar="W",
                   help="Ray: tasks in flight (and CPUs of a local cluster); default: all CPUs")
    r.add_argument("--threads", type=int, default=1, metavar="T",
                   help="local: torch intra-op threads (default 1: robust on shared cores; for many cores "
                        "prefer --backend ray --workers W)")
    r.add_argument("--compile", action="store_true",
                   help="run the evaluator through torch.compile: about 1.7x the designs/s after a one-off "
                        "compilation of 10-90 s (needs a C++ compiler); worth it for large N")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_model_options(p)
    p.set_defaults(func=_run)


def parse_bounds(items: list[str]) -> tuple[tuple[str, float, float], ...]:
    """``["f=5:30", ...]`` -> ``(("f", 5.0, 30.0), ...)``."""
    out = []
    for item in items:
        name, sep, rng = item.partition("=")
        lo, sep2, hi = rng.partition(":")
        if not (sep and sep2 and name.strip()):
            raise CommandError(f"--bounds {item!r}: expected NAME=LO:HI, e.g. f=5:30")
        try:
            lo_f, hi_f = float(lo), float(hi)
        except ValueError:
            raise CommandError(f"--bounds {item!r}: {lo!r} and {hi!r} must be numbers") from None
        if not (math.isfinite(lo_f) and math.isfinite(hi_f) and lo_f < hi_f):
            raise CommandError(f"--bounds {item!r}: need finite LO < HI")
        out.append((name.strip(), lo_f, hi_f))
    return tuple(out)


def config_from_args(args: argparse.Namespace):
    """The ``DatasetConfig`` of the options: the model options and ``--bounds``/``--compile``
    make its ``HoverSpec``."""
    from wingbo.jobs.dataset import DatasetConfig, default_chunk_size

    spec = spec_from_args(args, bounds=parse_bounds(args.bounds), compile=args.compile)
    chunk = default_chunk_size(args.histories, args.gradients) if args.chunk_size is None else args.chunk_size
    return DatasetConfig(n=args.n, sampler=args.sampler, seed=args.seed, chunk_size=chunk,
                         batch_size=args.batch_size, histories=args.histories, gradients=args.gradients,
                         problem=spec)


def _warn_outside_box(config) -> None:
    """One warning line where the sampled box reaches outside the optimisation box."""
    outside = config.outside_optimisation_box()
    if not outside:
        return
    what = "; ".join(f"{col} sampled in [{lo:g}, {hi:g}], the box is [{blo:g}, {bhi:g}]"
                     for col, (lo, hi), (blo, bhi) in outside)
    print(f"wingbo dataset: warning: --bounds reach outside the optimisation box ({config.problem.space}): "
          f"{what}; those designs are evaluated anyway", file=sys.stderr)


def _run(args: argparse.Namespace) -> int:
    from wingbo.jobs.dataset import default_out_dir, make_dataset

    if args.backend == "local" and (args.address or args.workers):
        raise CommandError("--address and --workers apply to --backend ray only")
    if args.backend == "ray" and args.threads != 1:
        raise CommandError("--threads applies to --backend local only (Ray tasks use one thread each)")
    config = config_from_args(args)
    _warn_outside_box(config)
    out = Path(args.out) if args.out else default_out_dir(config)
    summary = make_dataset(config, out, backend=args.backend, address=args.address, workers=args.workers,
                           progress=not args.no_progress, threads=args.threads)
    done = "already complete" if summary.chunks_computed == 0 else (
        f"{summary.chunks_computed} chunk(s) computed in {summary.seconds:.1f} s ({summary.rate:,.0f} designs/s)"
        + (f", {summary.chunks_skipped} already on disk" if summary.chunks_skipped else ""))
    print(f"{out}: {summary.rows} rows, {config.n_chunks} part(s); {done}")
    return 0
