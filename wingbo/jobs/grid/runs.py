"""One run of a grid of runs: its state on disk, running or resuming it through the runner, and
the result dict every backend reports (what compare, benchmark and the studies share).

A job's ``run_one(config, label, seed, out_dir, progress=, fsync=, callback=, threads=)``
returns a result dict with at least ``label``, ``seed``, ``run_dir``, ``action``
(``started`` | ``resumed`` | ``skipped`` | ``failed``) and ``status``; ``execute_run`` is the
optimiser run that compare and benchmark share, ``stored_run_state`` their skip rule.
"""

from __future__ import annotations

import contextlib
import math
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import pandas as pd

from wingbo._util.jsonio import jsonable
from wingbo._util.threads import torch_threads
from wingbo.errors import RecordsError
from wingbo.jobs.grid.config import MethodSpec, run_dir_for
from wingbo.records import is_run_dir, read_metadata

__all__ = ["stored_run_state", "skipped_result", "execute_run", "failed_result", "progress_line"]


def stored_run_state(run_dir: Path, spec: MethodSpec, seed: int, batch_size: int, budget: int,
                     stored_config: dict[str, Any], stop: Sequence[Any] = ()) -> str:
    """``run_state`` of the run directory ``run_dir`` against what a job would run there (the
    comparison's and the benchmark's rule): ``missing`` | ``completed`` | ``unfinished``.

    stop: the run's termination criteria besides the budget (``wingbo.termination``); a run
    that one of them stopped before the budget is completed when it ran under the same budget
    and criteria (run.json's ``stop``)."""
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
    if stop and same and meta.get("status") == "completed" and meta.get("stop_reason"):
        from wingbo.termination import Budget, describe_all

        if meta.get("stop") == describe_all([Budget(budget), *stop]):
            return "completed"
    return "unfinished"


def skipped_result(base: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """The result dict of a run found completed on disk (``base``: its identifying fields)."""
    meta = read_metadata(run_dir)
    return {**base, "action": "skipped", "status": "completed", "n_evaluations": int(meta["n_evaluations"]),
            "n_new": 0, "best_objective": math.nan, "seconds": 0.0}


def execute_run(base: dict[str, Any], build_problem: Callable[[], Any], spec: MethodSpec, seed: int, budget: int,
                batch_size: int, run_dir: Path, stored_config: dict[str, Any], resume_hint: str, *,
                progress: bool, evaluator: Any, callback: Callable[[pd.DataFrame], None] | None, fsync: bool,
                threads: int | None, lock_wait: float, stop: Sequence[Any] = ()) -> dict[str, Any]:
    """Build the problem and ``spec``'s optimiser, run or resume the run (what a comparison's and a
    benchmark's ``run_one`` share) and return ``base`` with what happened.

    ``threads``: see ``run_one``; ``lock_wait``: seconds to wait for a run directory that another
    process still holds (a worker of a killed driver may hold its lock for a moment); ``stop``:
    termination criteria besides the budget (``wingbo.termination``, the runner's ``stop``)."""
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
                summary = run(problem, optimizer, budget, run_dir, batch_size=batch_size, stop=stop,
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
