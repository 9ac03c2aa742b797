"""One (method, seed) run of a comparison: run, resume or skip it (used by every backend)."""

from __future__ import annotations

import os
import socket
from typing import Any, Callable, Mapping

import pandas as pd

from wingbo.jobs.compare.config import CompareConfig, MethodSpec, run_dir_for
from wingbo.jobs.grid.runs import execute_run, skipped_result, stored_run_state

__all__ = ["COMPARE_TARGET", "run_config", "run_state", "run_one", "run_task"]

#: what a worker process or Ray task runs for a comparison run (``wingbo.jobs.grid``)
COMPARE_TARGET = "wingbo.jobs.compare.runs:run_task"


def run_config(config: CompareConfig, spec: MethodSpec) -> dict[str, Any]:
    """The ``config`` stored in the run's metadata: the same shape as ``wingbo optimize``'s, so
    ``wingbo optimize --run-dir OUT/runs/<label>-seed<k>`` can resume or extend a run too."""
    return {"options": dict(spec.options), "problem_args": config.problem.identity()}


def run_state(config: CompareConfig, label: str, seed: int, out_dir: str | os.PathLike) -> str:
    """``missing`` | ``completed`` (this run, finished with >= budget rows) | ``unfinished``
    (anything else: interrupted, killed, failed, a smaller budget, or a run directory that holds
    another run, which the runner then refuses with a message naming the difference)."""
    spec = config.method(label)
    return stored_run_state(run_dir_for(out_dir, label, seed), spec, seed, config.batch_size, config.budget,
                            run_config(config, spec))


def run_one(config: CompareConfig, label: str, seed: int, out_dir: str | os.PathLike, progress: bool = False,
            evaluator: Any = None, callback: Callable[[pd.DataFrame], None] | None = None,
            fsync: bool = True, threads: int | None = 1, lock_wait: float = 30.0) -> dict[str, Any]:
    """Run, resume or skip one (method, seed) run of the comparison; used by both backends.

    Returns ``{"label", "seed", "run_dir", "action" (skipped|started|resumed), "status",
    "n_evaluations", "n_new", "best_objective", "seconds", "host"}``. ``threads``: torch
    intra-op threads while the run executes (1, the default, makes the floats independent
    of the machine: torch's pool and, through threadpoolctl, numpy/scipy's BLAS and OpenMP;
    None leaves them alone). ``lock_wait``: seconds to wait for a run
    directory that another process still holds (e.g. a worker of a killed driver that has not
    died yet) before giving up. Raises what the runner raises.
    """
    spec = config.method(label)
    run_dir = run_dir_for(out_dir, label, seed)
    base = {"label": label, "seed": int(seed), "run_dir": str(run_dir), "host": socket.gethostname()}
    if run_state(config, label, seed, out_dir) == "completed":
        return skipped_result(base, run_dir)
    return execute_run(base, config.problem.build, spec, seed, config.budget, config.batch_size, run_dir,
                       run_config(config, spec), "rerun the same comparison command", progress=progress,
                       evaluator=evaluator, callback=callback, fsync=fsync, threads=threads, lock_wait=lock_wait)


def run_task(config_doc: Mapping[str, Any], label: str, seed: int, out_dir: str | os.PathLike,
             **kw: Any) -> dict[str, Any]:
    """``run_one`` of the comparison ``config_doc`` (``CompareConfig.to_dict()``): what a worker
    process or a Ray task runs (``COMPARE_TARGET``)."""
    from wingbo.jobs.compare.config import config_from_dict

    return run_one(config_from_dict(config_doc), label, seed, out_dir, **kw)
