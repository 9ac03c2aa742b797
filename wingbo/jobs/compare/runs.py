"""One (method, seed) run of a comparison: run, resume or skip it (used by every backend)."""

from __future__ import annotations

import contextlib
import math
import os
import socket
import time
from pathlib import Path
from typing import Any, Callable, Mapping

import pandas as pd

from wingbo._util.jsonio import jsonable
from wingbo._util.threads import torch_threads
from wingbo.errors import RecordsError
from wingbo.jobs.compare.config import CompareConfig, MethodSpec, run_dir_for
from wingbo.records import is_run_dir, read_metadata

__all__ = ["run_config", "run_state", "run_one", "run_task", "skipped_result", "execute_run", "stored_run_state", "failed_result",
           "progress_line"]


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


def stored_run_state(run_dir: Path, spec: MethodSpec, seed: int, batch_size: int, budget: int,
                     stored_config: dict[str, Any]) -> str:
    """``run_state`` of the run directory ``run_dir`` against what a job would run there (the
    comparison's and the benchmark's rule): ``missing`` | ``completed`` | ``unfinished``."""
    if not is_run_dir(run_dir):
        return "missing"
    try:
        meta = read_metadata(run_dir)
    except RecordsError:
        return "unfinished"
    same = (meta.get("method") == spec.method and meta.get("seed") == seed
            and meta.get("batch_size") == batch_size
            and meta.get("config") == jsonable(stored_config))
    if same and meta.get("status") == "completed" and int(meta.get("n_evaluations") or 0) >= budget \
            and int(meta.get("budget") or 0) >= budget:
        return "completed"
    return "unfinished"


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


def skipped_result(base: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """The result dict of a run found completed on disk (``base``: its identifying fields)."""
    meta = read_metadata(run_dir)
    return {**base, "action": "skipped", "status": "completed", "n_evaluations": int(meta["n_evaluations"]),
            "n_new": 0, "best_objective": math.nan, "seconds": 0.0}


def execute_run(base: dict[str, Any], build_problem: Callable[[], Any], spec: MethodSpec, seed: int, budget: int,
                batch_size: int, run_dir: Path, stored_config: dict[str, Any], resume_hint: str, *,
                progress: bool, evaluator: Any, callback: Callable[[pd.DataFrame], None] | None, fsync: bool,
                threads: int | None, lock_wait: float) -> dict[str, Any]:
    """Build the problem and ``spec``'s optimiser, run or resume the run (what a comparison's and a
    benchmark's ``run_one`` share) and return ``base`` with what happened.

    ``threads``: see ``run_one``; ``lock_wait``: seconds to wait for a run directory that another
    process still holds (a worker of a killed driver may hold its lock for a moment)."""
    from wingbo.errors import RunConfigError
    from wingbo.optim.registry import make_resumed_optimizer
    from wingbo.runner import RunOptions, run

    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if threads is not None:
            stack.enter_context(torch_threads(threads))
            # numpy/scipy's BLAS and OpenMP pools too (Ray workers get OMP_NUM_THREADS=1): the rounding of a
            # multi-threaded BLAS call depends on the thread count, and the optimisers' scipy steps see it
            from threadpoolctl import threadpool_limits  # a dependency of botorch

            stack.enter_context(threadpool_limits(limits=threads))
        problem = build_problem()
        stored_settings = None
        if is_run_dir(run_dir):
            try:
                stored_settings = read_metadata(run_dir).get("optimizer")
            except RecordsError:
                pass  # the runner reports the unreadable run
        # a run started under other defaults resumes with the settings it was started with
        optimizer, _pinned = make_resumed_optimizer(spec.method, problem, int(seed), spec.options, stored_settings)
        deadline = time.monotonic() + lock_wait
        while True:
            try:
                summary = run(problem, optimizer, budget, run_dir, batch_size=batch_size,
                              progress=progress, evaluator=evaluator, fsync=fsync, callback=callback,
                              options=RunOptions(method=spec.method, config=stored_config, resume_hint=resume_hint))
                break
            except RunConfigError as exc:
                if "in use by another process" not in str(exc) or time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
    return {**base, "action": "resumed" if summary.resumed else "started", "status": summary.status,
            "n_evaluations": summary.n_evaluations, "n_new": summary.n_new,
            "best_objective": summary.best_objective, "seconds": time.perf_counter() - t0}


def run_task(config_doc: Mapping[str, Any], label: str, seed: int, out_dir: str | os.PathLike,
             **kw: Any) -> dict[str, Any]:
    """``run_one`` of the comparison ``config_doc`` (``CompareConfig.to_dict()``): what a worker
    process or a Ray task runs (``wingbo.jobs.compare.workers.COMPARE_TARGET``)."""
    from wingbo.jobs.compare.config import config_from_dict

    return run_one(config_from_dict(config_doc), label, seed, out_dir, **kw)


def failed_result(out: Path, label: str, seed: int, error: str) -> dict[str, Any]:
    return {"label": label, "seed": seed, "run_dir": str(run_dir_for(out, label, seed)), "action": "failed",
            "status": "failed", "error": error}


def progress_line(r: Mapping[str, Any], k: int, total: int) -> str:
    """One log line for a finished run (the ``k``-th of ``total``)."""
    head = f"[{k}/{total}] {r['label']} seed {r['seed']}: "
    if r.get("action") == "failed":
        return head + f"FAILED ({r.get('error')}); rerun to resume it"
    best = r.get("best_objective", math.nan)
    best_s = f", best feasible {best:.5g}" if isinstance(best, float) and math.isfinite(best) else ""
    return head + (f"{r['action']}, {r['status']}, {r.get('n_evaluations')} evaluations ({r.get('n_new', 0)} new)"
                   f"{best_s}, {r.get('seconds', 0.0):.1f} s")
