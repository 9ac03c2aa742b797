"""One (problem, method, seed) run of a benchmark: run, resume or skip it (every backend calls this).

A run is ``wingbo.runner.run`` on ``make_problem(problem)`` with the method's optimiser, into
``OUT/runs/<problem>/<label>-seed<k>``; its metadata's ``config`` holds the method's options,
the problem's name and its settings, so a rerun knows whether the directory holds this run.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import time
from typing import Any, Callable, Mapping

import pandas as pd

from wingbo._util.threads import torch_threads
from wingbo.errors import RecordsError
from wingbo.jobs.benchmark.config import BenchmarkConfig, benchmark_config_from_dict, split_key
from wingbo.jobs.compare.config import run_dir_for
from wingbo.records import is_run_dir, read_metadata

__all__ = ["BENCHMARK_TARGET", "run_config", "run_state", "run_one", "run_task"]

#: what a worker process or Ray task runs for a benchmark run (``wingbo.jobs.compare.workers``)
BENCHMARK_TARGET = "wingbo.jobs.benchmark.runs:run_task"


def run_config(config: BenchmarkConfig, problem: str, label: str) -> dict[str, Any]:
    """The ``config`` stored in the run's metadata."""
    return {"options": dict(config.method(label).options), "problem": problem,
            "problem_args": config.problem_args(problem)}


def run_state(config: BenchmarkConfig, key: str, seed: int, out_dir: str | os.PathLike) -> str:
    """``missing`` | ``completed`` (this run, finished with at least the budget's rows) |
    ``unfinished`` (anything else; the runner resumes it or says why it cannot)."""
    problem, label = split_key(key)
    run_dir = run_dir_for(out_dir, key, seed)
    if not is_run_dir(run_dir):
        return "missing"
    try:
        meta = read_metadata(run_dir)
    except RecordsError:
        return "unfinished"
    spec = config.method(label)
    same = (meta.get("method") == spec.method and meta.get("seed") == seed
            and meta.get("batch_size") == config.batch_size
            and meta.get("config") == json.loads(json.dumps(run_config(config, problem, label))))
    if same and meta.get("status") == "completed" and int(meta.get("n_evaluations") or 0) >= config.budget \
            and int(meta.get("budget") or 0) >= config.budget:
        return "completed"
    return "unfinished"


def run_one(config: BenchmarkConfig, key: str, seed: int, out_dir: str | os.PathLike, progress: bool = False,
            evaluator: Any = None, callback: Callable[[pd.DataFrame], None] | None = None, fsync: bool = True,
            threads: int | None = 1, lock_wait: float = 30.0) -> dict[str, Any]:
    """Run, resume or skip the run ``key`` (``"<problem>/<label>"``) with ``seed``.

    Returns the same dict as ``wingbo.jobs.compare.run_one`` (label = the key). ``threads``: torch
    and BLAS threads while it runs (1 makes the floats independent of the machine)."""
    from wingbo.errors import RunConfigError
    from wingbo.optim.registry import make_optimizer
    from wingbo.runner import RunOptions, run

    problem_name, label = split_key(key)
    spec = config.method(label)
    run_dir = run_dir_for(out_dir, key, seed)
    base = {"label": key, "problem": problem_name, "method_label": label, "seed": int(seed), "run_dir": str(run_dir),
            "host": socket.gethostname()}
    t0 = time.perf_counter()
    if run_state(config, key, seed, out_dir) == "completed":
        meta = read_metadata(run_dir)
        return {**base, "action": "skipped", "status": "completed", "n_evaluations": int(meta["n_evaluations"]),
                "n_new": 0, "best_objective": math.nan, "seconds": 0.0}
    with contextlib.ExitStack() as stack:
        if threads is not None:
            stack.enter_context(torch_threads(threads))
            from threadpoolctl import threadpool_limits  # a dependency of botorch

            stack.enter_context(threadpool_limits(limits=threads))
        problem = config.build_problem(problem_name)
        optimizer = make_optimizer(spec.method, problem, seed=int(seed), **spec.options)
        deadline = time.monotonic() + lock_wait
        while True:
            try:
                summary = run(problem, optimizer, config.budget, run_dir, batch_size=config.batch_size,
                              progress=progress, evaluator=evaluator, fsync=fsync, callback=callback,
                              options=RunOptions(method=spec.method, config=run_config(config, problem_name, label),
                                                 resume_hint="rerun the same benchmark command"))
                break
            except RunConfigError as exc:
                if "in use by another process" not in str(exc) or time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
    return {**base, "action": "resumed" if summary.resumed else "started", "status": summary.status,
            "n_evaluations": summary.n_evaluations, "n_new": summary.n_new,
            "best_objective": summary.best_objective, "seconds": time.perf_counter() - t0}


def run_task(config_doc: Mapping[str, Any], key: str, seed: int, out_dir: str | os.PathLike,
             **kw: Any) -> dict[str, Any]:
    """``run_one`` of the benchmark ``config_doc`` (``BenchmarkConfig.to_dict()``): the target of the
    worker processes and Ray tasks (``BENCHMARK_TARGET``)."""
    return run_one(benchmark_config_from_dict(config_doc), key, seed, out_dir, **kw)
