"""``wingbo speed``: evaluator throughput, memory, gradient cost and accuracy (``wingbo bench`` is an
alias that names ``wingbo speed`` on stderr, then runs it)."""

from __future__ import annotations

import argparse
import sys

from wingbo.cli.common import check_output_file, device_from_args

#: the old name of the command, still accepted
ALIAS = "bench"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("speed", aliases=[ALIAS],
                       help="measure the evaluator (speed, memory, gradients, accuracy); 'bench' is an alias",
                       description="Throughput (designs/s) and peak memory for batches of 1, 64, 1024 and 16384 "
                                   "designs at the default resolution, in float64 and float32, against the plain "
                                   "midpoint scheme measured in the same run; the cost of autograd gradients; and the "
                                   "accuracy of the default resolution over 256 Sobol designs of the whole box.")
    p.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    p.add_argument("--quick", action="store_true", help="fewer repeats and no 16384 batch")
    p.add_argument("--json", metavar="FILE", help="also write the numbers to this JSON file (checked before the run)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.command == ALIAS:
        print("wingbo bench: note: the command is now 'wingbo speed' (same options); running it", file=sys.stderr)
    check_output_file(args.json, "--json")
    from wingbo.jobs.speed import run_speed, save_report

    device = str(device_from_args(args.device))
    report = run_speed(device=device, quick=args.quick, progress=not args.no_progress)
    if args.json:
        save_report(report, args.json)
        print(f"\nwrote {args.json}")
    return 0
