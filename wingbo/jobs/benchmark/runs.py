"""One (problem, method, seed) run of a benchmark: run, resume or skip it (every backend calls this).

A run is ``wingbo.runner.run`` on ``make_problem(problem)`` with the method's optimiser, into
``OUT/runs/<problem>/<label>-seed<k>``; its metadata's ``config`` holds the method's options,
the problem's name and its settings, so a rerun knows whether the directory holds this run.
"""

from __future__ import annotations

import os
import socket
from typing import Any, Callable, Mapping

import pandas as pd

from wingbo.jobs.benchmark.config import BenchmarkConfig, benchmark_config_from_dict, split_key
from wingbo.jobs.grid.config import run_dir_for
from wingbo.jobs.grid.runs import execute_run, skipped_result, stored_run_state

__all__ = ["BENCHMARK_TARGET", "run_config", "run_state", "run_one", "run_task"]

#: what a worker process or Ray task runs for a benchmark run (``wingbo.jobs.grid``)
BENCHMARK_TARGET = "wingbo.jobs.benchmark.runs:run_task"


def run_config(config: BenchmarkConfig, problem: str, label: str) -> dict[str, Any]:
    """The ``config`` stored in the run's metadata."""
    return {"options": dict(config.method(label).options), "problem": problem,
            "problem_args": config.problem_args(problem)}


def run_state(config: BenchmarkConfig, key: str, seed: int, out_dir: str | os.PathLike) -> str:
    """``missing`` | ``completed`` (this run, finished with at least the budget's rows) |
    ``unfinished`` (anything else; the runner resumes it or says why it cannot)."""
    problem, label = split_key(key)
    return stored_run_state(run_dir_for(out_dir, key, seed), config.method(label), seed, config.batch_size,
                            config.budget, run_config(config, problem, label))


def run_one(config: BenchmarkConfig, key: str, seed: int, out_dir: str | os.PathLike, progress: bool = False,
            evaluator: Any = None, callback: Callable[[pd.DataFrame], None] | None = None, fsync: bool = True,
            threads: int | None = 1, lock_wait: float = 30.0) -> dict[str, Any]:
    """Run, resume or skip the run ``key`` (``"<problem>/<label>"``) with ``seed``.

    Returns the same dict as ``wingbo.jobs.compare.run_one`` (label = the key). ``threads``: torch
    and BLAS threads while it runs (1 makes the floats independent of the machine)."""
    problem_name, label = split_key(key)
    spec = config.method(label)
    run_dir = run_dir_for(out_dir, key, seed)
    base = {"label": key, "problem": problem_name, "method_label": label, "seed": int(seed), "run_dir": str(run_dir),
            "host": socket.gethostname()}
    if run_state(config, key, seed, out_dir) == "completed":
        return skipped_result(base, run_dir)
    return execute_run(base, lambda: config.build_problem(problem_name), spec, seed, config.budget,
                       config.batch_size, run_dir, run_config(config, problem_name, label),
                       "rerun the same benchmark command", progress=progress, evaluator=evaluator,
                       callback=callback, fsync=fsync, threads=threads, lock_wait=lock_wait)


def run_task(config_doc: Mapping[str, Any], key: str, seed: int, out_dir: str | os.PathLike,
             **kw: Any) -> dict[str, Any]:
    """``run_one`` of the benchmark ``config_doc`` (``BenchmarkConfig.to_dict()``): the target of the
    worker processes and Ray tasks (``BENCHMARK_TARGET``)."""
    return run_one(benchmark_config_from_dict(config_doc), key, seed, out_dir, **kw)
