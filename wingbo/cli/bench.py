"""``wingbo bench``: evaluator throughput, memory, gradient cost and accuracy."""

from __future__ import annotations

import argparse

from wingbo.cli.common import device_from_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmark the evaluator (speed, memory, gradients, accuracy)",
                       description="Throughput (designs/s) and peak memory for batches of 1, 64, 1024 and 16384 "
                                   "designs at the default resolution, in float64 and float32, against the plain "
                                   "midpoint scheme measured in the same run; the cost of autograd gradients; and the "
                                   "accuracy of the default resolution over 256 Sobol designs of the whole box.")
    p.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    p.add_argument("--quick", action="store_true", help="fewer repeats and no 16384 batch")
    p.add_argument("--json", metavar="FILE", help="also write the numbers to this JSON file")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from wingbo.jobs.bench import run_benchmark, save_report

    device = str(device_from_args(args.device))
    report = run_benchmark(device=device, quick=args.quick)
    if args.json:
        save_report(report, args.json)
        print(f"\nwrote {args.json}")
    return 0
