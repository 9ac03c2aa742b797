"""Dataset throughput: the local backend against Ray with 1 and 2 workers, same N, same
chunks; then the 10^6-design local run (inputs and outputs, no histories).

    python experiments/bench_dataset.py                      # N = 131072, then 10^6 locally
    python experiments/bench_dataset.py --n 65536 --full 0   # skip the 10^6 run
    python experiments/bench_dataset.py --json bench_dataset.json

Prints a table of designs/s (wall clock, including Parquet writing) and the ratio to the
local backend, with the load average before and after each run. On a shared machine the
wall-clock numbers move with what else runs (and, with the kernel's autogroup scheduling,
Ray's worker processes, in a session of their own, get a CPU share apart from this
process's), so the script also prints designs per CPU-second (local: this process; Ray:
summed over the tasks), which hardly moves. The Ray cluster (num_cpus = 2) is started
once, and its worker processes warmed up, before the timed Ray runs; its start-up time is
reported apart. Datasets are written to a temporary folder and deleted.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import torch

from wingbo.jobs.dataset import DatasetConfig, make_dataset
from wingbo._util.malloc_tuning import tune_malloc


def _load() -> str:
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def _local(config: DatasetConfig, out: Path, threads: int | None) -> dict:
    before = _load()
    s = make_dataset(config, out, backend="local", progress=False, threads=threads)
    shutil.rmtree(out)
    return {"backend": "local", "threads": threads or torch.get_num_threads(), "workers": None,
            "seconds": s.seconds, "rate": s.rate, "cpu_seconds": s.cpu_seconds,
            "designs_per_cpu_s": config.n / s.cpu_seconds if s.cpu_seconds > 0 else None,
            "load_before": before, "load_after": _load()}


def _ray(config: DatasetConfig, out: Path, workers: int) -> dict:
    before = _load()
    s = make_dataset(config, out, backend="ray", workers=workers, progress=False)
    shutil.rmtree(out)
    return {"backend": "ray", "threads": 1, "workers": workers, "seconds": s.seconds, "rate": s.rate,
            "cpu_seconds": s.cpu_seconds, "designs_per_cpu_s": config.n / s.cpu_seconds if s.cpu_seconds > 0 else None,
            "load_before": before, "load_after": _load()}


def main(argv: list[str] | None = None) -> int:
    tune_malloc()  # as the wingbo command (and every Ray chunk task) does
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=131072, help="designs per comparison run (default 131072)")
    ap.add_argument("--chunk-size", type=int, default=16384, help="rows per chunk / task (default 16384)")
    ap.add_argument("--batch-size", type=int, default=4096, help="evaluator batch (default 4096)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads of the local runs (default 1, the dataset job's default)")
    ap.add_argument("--also-threads", type=int, default=None, metavar="T",
                    help="also time the local backend with T torch threads (e.g. 2 = torch's default here)")
    ap.add_argument("--full", type=int, default=1_000_000, help="designs of the final local run (0: skip)")
    ap.add_argument("--no-ray", action="store_true", help="local runs only")
    ap.add_argument("--json", metavar="FILE", help="also write the numbers here")
    args = ap.parse_args(argv)

    config = DatasetConfig(n=args.n, chunk_size=args.chunk_size, batch_size=args.batch_size, seed=0)
    tmp = Path(tempfile.mkdtemp(prefix="wingbo-bench-dataset-"))
    rows: list[dict] = []
    report: dict = {"n": args.n, "chunk_size": args.chunk_size, "batch_size": args.batch_size,
                    "cpus": os.cpu_count(), "torch_threads_default": torch.get_num_threads(),
                    "torch": torch.__version__, "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
    try:
        # warm-up (imports, first-call costs) outside the timings
        make_dataset(DatasetConfig(n=512, chunk_size=256, batch_size=256), tmp / "warm", progress=False)
        shutil.rmtree(tmp / "warm")
        rows.append(_local(config, tmp / "local", args.threads))
        if args.also_threads:
            rows.append(_local(config, tmp / "local_t", args.also_threads))
        if not args.no_ray:
            import ray

            t = time.perf_counter()
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
            make_dataset(DatasetConfig(n=512, chunk_size=256, batch_size=256), tmp / "warm", backend="ray",
                         workers=2, progress=False)  # starts and warms both worker processes
            shutil.rmtree(tmp / "warm")
            report["ray_startup_s"] = time.perf_counter() - t
            try:
                rows.append(_ray(config, tmp / "ray1", 1))
                rows.append(_ray(config, tmp / "ray2", 2))
            finally:
                ray.shutdown()
        base = rows[0]["rate"]
        print(f"\ndataset throughput, N = {args.n}, chunk {args.chunk_size}, batch {args.batch_size}, float64, "
              f"no histories; {os.cpu_count()} CPUs; {report['date']}")
        print(f"{'backend':<8}{'workers':>8}{'threads':>8}{'seconds':>10}{'designs/s':>12}{'vs local':>10}"
              f"{'designs/CPU-s':>15}  load avg before -> after")
        for r in rows:
            r["ratio_to_local"] = r["rate"] / base
            cpu = f"{r['designs_per_cpu_s']:.0f}" if r["designs_per_cpu_s"] else "-"
            print(f"{r['backend']:<8}{r['workers'] or '-':>8}{r['threads']:>8}{r['seconds']:>10.1f}"
                  f"{r['rate']:>12.0f}{r['ratio_to_local']:>10.2f}{cpu:>15}  {r['load_before']} -> {r['load_after']}")
        if "ray_startup_s" in report:
            print(f"(Ray: local cluster start + worker warm-up {report['ray_startup_s']:.1f} s, not in the timings)")
        report["runs"] = rows

        if args.full:
            full = DatasetConfig(n=args.full, batch_size=args.batch_size, seed=0)  # default chunk 65536
            r = _local(full, tmp / "full", args.threads)
            r["n"] = args.full
            r["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            report["full"] = r
            print(f"\nlocal, {args.full} designs (chunk {full.chunk_size}, threads {r['threads']}): "
                  f"{r['seconds']:.1f} s = {r['seconds'] / 60:.2f} min, {r['rate']:.0f} designs/s "
                  f"({r['designs_per_cpu_s']:.0f} per CPU-s); peak RSS {r['peak_rss_mb']:.0f} MB; "
                  f"load avg {r['load_before']} -> {r['load_after']}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
