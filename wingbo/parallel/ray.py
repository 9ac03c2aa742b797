"""Batch-parallel evaluation on Ray: ``RayEvaluator``, the runner's ``Evaluator`` hook.

    >>> from wingbo.parallel.ray import RayEvaluator
    >>> from wingbo.runner import run
    >>> with RayEvaluator(num_cpus=2) as ev:                                   # doctest: +SKIP
    ...     run(problem, make_optimizer("bo", problem, seed=0), 60, "runs/bo-ray", batch_size=4,
    ...         evaluator=ev)

Every point of a batch (or every ``chunk_size`` points) is evaluated as its own Ray task;
the completions are yielded as the tasks finish, in any order, and the runner records each
one the moment it arrives. The records are those of ``LocalEvaluator`` (same values, bit for
bit: each task runs ``problem.evaluate`` on the same points, with one torch thread; tested
for the hover problem, gradients included), except the timings and the evaluator recorded in
``run.json``. This is meant for expensive evaluators (e.g. a CFD solver behind the
``Problem`` protocol): a q-batch from BO, or several CAND points, run in parallel. For the
cheap UBET model the task overhead (milliseconds) exceeds the evaluation itself.

The problem object is shipped to the workers once per batch (``ray.put``); it must be
picklable. Ray is optional (``pip install 'wingbo[ray]'``); importing this module does not
import it.
"""

from __future__ import annotations

import os
import time
from typing import Any, Iterator

import torch
from torch import Tensor

from wingbo.errors import ConfigError, DependencyError, EvaluationError, first_line
from wingbo.problems.base import Outcome, Problem
from wingbo.evaluators import Completion, Evaluator

__all__ = ["RayEvaluator", "RayEvaluationError", "import_ray", "init_ray"]


class RayEvaluationError(EvaluationError):
    """A point's evaluation task failed on the Ray cluster (after its retries)."""


def import_ray():
    """``import ray``, or a ``DependencyError`` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise DependencyError("the Ray backend needs Ray, which is not installed; install the extra with "
                           "pip install 'wingbo[ray]' (or use the local backend)") from None
    return ray


def init_ray(address: str | None = None, num_cpus: int | None = None):
    """Connect to the cluster at ``address`` or start a local one with ``num_cpus`` CPUs (default:
    all), unless Ray is already initialised in this process. Returns ``(ray, started_here)``."""
    ray = import_ray()
    if ray.is_initialized():
        return ray, False
    try:
        if address:
            ray.init(address=address, log_to_driver=True)
        else:
            ray.init(num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False, log_to_driver=True)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = f"the Ray cluster at {address}" if address else "a local Ray cluster"
        raise ConfigError(f"cannot connect to {where}: {first_line(exc)}") from None
    return ray, True


def _evaluate_task(problem: Problem, u: Tensor, with_gradients: bool, threads: int | None) -> tuple[Outcome, float]:
    """One Ray task: ``problem.evaluate(u)`` with ``threads`` torch threads; (outcome, seconds)."""
    if threads is not None:
        torch.set_num_threads(threads)
    t0 = time.perf_counter()
    out = problem.evaluate(u, with_gradients=with_gradients)
    return out, time.perf_counter() - t0


class RayEvaluator(Evaluator):
    """Evaluate a batch on Ray workers, ``chunk_size`` points per task, yielding completions as
    tasks finish (the runner records each point as it completes).

    Args:
        chunk_size: points per task (default 1: every point is its own task).
        address: the Ray cluster (``ray.init(address=...)``, e.g. ``auto``); None starts a
            local cluster with ``num_cpus`` CPUs when Ray is not initialised yet.
        num_cpus: CPUs of a local cluster started here (default: all).
        cpus_per_task: Ray CPUs of one evaluation task.
        gpus_per_task: Ray GPUs of one evaluation task.
        max_retries: retries of a task whose worker died (default 2).
        threads: torch intra-op threads in a task (default 1; None: Ray's default).

    A cluster started here is shut down by ``close()`` (or leaving the ``with`` block).
    A task that raises gives ``RayEvaluationError`` (the run stops as with a local
    exception; rerunning resumes it, re-evaluating only the missing points).
    """

    name = "ray"

    def __init__(self, chunk_size: int = 1, address: str | None = None, num_cpus: int | None = None,
                 cpus_per_task: float = 1.0, gpus_per_task: float = 0.0, max_retries: int = 2,
                 threads: int | None = 1) -> None:
        if int(chunk_size) != chunk_size or chunk_size < 1:
            raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
        self.chunk_size = int(chunk_size)
        self.address, self.num_cpus = address, num_cpus
        self.cpus_per_task, self.gpus_per_task = float(cpus_per_task), float(gpus_per_task)
        self.max_retries, self.threads = int(max_retries), threads
        self._ray = None
        self._started = False

    # ------------------------------------------------------------------ cluster
    def _connect(self):
        if self._ray is None or not self._ray.is_initialized():
            self._ray, started = init_ray(self.address, self.num_cpus)
            self._started = self._started or started
        return self._ray

    def close(self) -> None:
        """Shut down the local cluster if this evaluator started it."""
        if self._started and self._ray is not None and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False

    def __enter__(self) -> "RayEvaluator":
        self._connect()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------ evaluation
    def completions(self, problem: Problem, u: Tensor, with_gradients: bool = False) -> Iterator[Completion]:
        ray = self._connect()
        options: dict[str, Any] = {"num_cpus": self.cpus_per_task, "max_retries": self.max_retries,
                                   "retry_exceptions": False}
        if self.gpus_per_task:
            options["num_gpus"] = self.gpus_per_task
        task = ray.remote(_evaluate_task).options(**options)
        problem_ref = ray.put(problem)
        n = u.shape[0]
        pending: dict[Any, tuple[int, ...]] = {}
        for start in range(0, n, self.chunk_size):
            idx = tuple(range(start, min(start + self.chunk_size, n)))
            pending[task.remote(problem_ref, u[start:start + len(idx)].clone(), with_gradients, self.threads)] = idx
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    idx = pending.pop(ref)
                    try:
                        out, seconds = ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        cause = getattr(exc, "cause", None) or exc
                        raise RayEvaluationError(
                            f"evaluating point(s) {list(idx)} of the batch failed on the Ray cluster: "
                            f"{type(cause).__name__}: {first_line(cause, '')}") from None
                    yield Completion(idx, out, float(seconds))
        finally:  # interrupted (Ctrl-C) or failed: stop the rest; the runner resumes the missing points
            for ref in pending:
                ray.cancel(ref, force=True)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "chunk_size": self.chunk_size, "address": self.address,
                "cpus_per_task": self.cpus_per_task, "gpus_per_task": self.gpus_per_task,
                "threads": self.threads}
