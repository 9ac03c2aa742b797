"""Running a benchmark: every (problem, method, seed) run through the runner, then the report.

    >>> from wingbo.jobs.benchmark import load_benchmark_config, run_benchmark
    >>> cfg = load_benchmark_config("experiments/configs/benchmark_tiny.toml")
    >>> result = run_benchmark(cfg, "results/benchmark-tiny", progress=False)   # doctest: +SKIP
    >>> result.leaderboard                                                       # doctest: +SKIP

Layout of ``OUT``::

    OUT/config.json                         the benchmark's settings (last call)
    OUT/runs/<problem>/<label>-seed<k>/     one run directory per run (wingbo.runner.run)
    OUT/report.md                           leaderboard + one table per problem + notes
    OUT/leaderboard.md / .csv               the leaderboard alone
    OUT/summary.csv                         one row per (problem, method)
    OUT/runs.csv                            one row per run
    OUT/data_profile.csv / .png / .svg      Moré–Wild data profiles (tau = the config's tolerances)
    OUT/<problem>/convergence.png / .svg    median and IQR of the normalised regret vs evaluations
    OUT/benchmark.json                      everything above as JSON, the references, the invocations

The machinery is the grid of runs (``wingbo.jobs.grid``), shared with ``wingbo compare``: the same worker processes (one
BLAS/OpenMP thread each) or Ray tasks, each running ``wingbo.jobs.benchmark.runs.run_task``,
the same skip/resume rule (a completed run is skipped, any other is resumed exactly by the
runner), one failed run reported without stopping the others, Ctrl-C stopping cleanly.
"""

from __future__ import annotations

import os
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from wingbo._util.atomic_files import make_writable_dir
from wingbo._util.jsonio import write_json_atomic
from wingbo._util.provenance import utc_now_iso
from wingbo.errors import ConfigError
from wingbo.jobs.benchmark.config import BenchmarkConfig, check_benchmark
from wingbo.jobs.benchmark.report import write_benchmark_outputs
from wingbo.jobs.benchmark.runs import BENCHMARK_TARGET, run_one, run_state
from wingbo.jobs.grid.driver import check_execution, run_grid

__all__ = ["BenchmarkResult", "run_benchmark", "benchmark_report"]


@dataclass
class BenchmarkResult:
    """What ``run_benchmark`` did and found: ``runs`` (one dict per run of this call), the tables
    (``per_run``, ``per_problem``, ``profile``, ``leaderboard``), the written ``files`` and the
    ``status`` (``completed``, ``incomplete`` when a run failed, ``interrupted``)."""

    out_dir: Path
    config: BenchmarkConfig
    backend: str
    runs: list[dict[str, Any]]
    per_run: pd.DataFrame
    per_problem: pd.DataFrame
    profile: pd.DataFrame
    leaderboard: pd.DataFrame
    files: dict[str, Path]
    status: str
    seconds: float

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.runs if r.get("action") == "failed"]


def run_benchmark(config: BenchmarkConfig, out_dir: str | os.PathLike, backend: str = "local",
                  address: str | None = None, workers: int | None = None, progress: bool = True,
                  fsync: bool = True, log: Callable[[str], None] | None = None,
                  isolate: bool = True) -> BenchmarkResult:
    """Run (or resume) every run of ``config`` into ``out_dir`` and write the report.

    backend, address, workers, isolate: as ``wingbo.jobs.compare.run_comparison`` (``"local"``:
    ``workers`` worker processes, or with ``isolate=False`` one run after the other in this
    process; ``"ray"``: one Ray task per run). Every method is built once on every problem
    before anything runs, so a missing package or a bad option fails at once (``ConfigError``).
    """
    out = check_execution(out_dir, backend, address, workers, isolate)
    if log is None:
        log = (lambda s: print(s, file=sys.stderr, flush=True)) if progress else (lambda s: None)
    check_benchmark(config)
    make_writable_dir(out, ConfigError, "results folder")
    make_writable_dir(out / "runs", ConfigError, "results folder")
    write_json_atomic(out / "config.json", config.to_dict(), fsync=fsync)
    t0, started = time.perf_counter(), utc_now_iso()
    header = lambda n_done, n_todo: (  # noqa: E731
        f"wingbo benchmark: {len(config.keys)} runs ({len(config.problems)} problems x {len(config.methods)} methods x "
        f"{len(config.seeds)} seeds, budget {config.budget}) in {out}; {n_done} already complete, {n_todo} to "
        f"run on the {backend} backend")
    status, done = run_grid(config, out, config.keys, lambda key, seed: run_state(config, key, seed, out),
                            BENCHMARK_TARGET, run_one, backend, address, workers, isolate, progress, fsync, log,
                            header)
    seconds = time.perf_counter() - t0
    invocation = {"started": started, "finished": utc_now_iso(), "backend": backend, "address": address,
                  "workers": workers or 1, "seconds": round(seconds, 3), "status": status,
                  "host": socket.gethostname(), "runs": done}
    rep = write_benchmark_outputs(config, out, fsync=fsync, invocation=invocation)
    log(f"wingbo benchmark: {status} in {seconds:.1f} s; report in {out / 'report.md'}")
    return BenchmarkResult(out, config, backend, done, rep["per_run"], rep["per_problem"], rep["profile"],
                           rep["leaderboard"], rep["files"], status, seconds)


def benchmark_report(config: BenchmarkConfig, out_dir: str | os.PathLike) -> dict[str, Any]:
    """Rewrite the report from the records in ``out_dir`` (runs nothing)."""
    out = Path(out_dir)
    if not (out / "runs").is_dir():
        raise ConfigError(f"{out}: no runs/ folder (nothing to report)")
    return write_benchmark_outputs(config, out)
