"""One bounded Ray task pool: one task per item, at most W in flight, results handled in the
driver as they finish; the jobs' Ray backends (datasets, comparisons) are built on it.

    >>> from wingbo.parallel.ray import init_ray
    >>> from wingbo.parallel.pool import cluster_cpus, run_bounded
    >>> ray, started_here = init_ray(address, workers)                       # doctest: +SKIP
    >>> run_bounded(ray, work, items, workers or cluster_cpus(ray),          # doctest: +SKIP
    ...             on_result=lambda item, value: ..., on_error=lambda item, exc: ...,
    ...             args=lambda item: (settings, item), options={"num_cpus": 1, "max_retries": 2})

* Items are submitted in their order, lazily (``items`` may be a generator), never more
  than ``max_in_flight`` at a time; a new one as soon as one finishes.
* ``on_result(item, value)`` runs in the driver for every task that returned, in the order
  tasks finish. ``on_error(item, exc)`` for every task that failed after Ray's retries;
  ``exc`` is the task's own exception (Ray's ``RayTaskError`` wrapper taken off), or Ray's
  error where there is none (a worker that died, a lost object). Returning from
  ``on_error`` goes on with the other items; raising stops the pool. Without ``on_error`` a
  failure raises ``TaskError``.
* Whatever ends the loop early (an exception from a handler, ``KeyboardInterrupt`` in the
  driver), the items not yet submitted are never submitted and the tasks still in flight are
  cancelled (``ray.cancel``; ``force_cancel`` kills their worker processes) before the
  exception propagates.

``ray`` is the module that ``wingbo.parallel.ray.init_ray`` returns (after it has connected);
this module never imports Ray itself.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Mapping

from wingbo.errors import EvaluationError, first_line

__all__ = ["run_bounded", "cluster_cpus", "TaskError", "describe_error"]


class TaskError(EvaluationError):
    """A Ray task of ``run_bounded`` failed (after Ray's retries) and no ``on_error`` handled it.
    ``item``: the item of the task; ``error``: its exception."""

    def __init__(self, item: Any, error: BaseException) -> None:
        super().__init__(f"the task for {item!r} failed on the Ray cluster: {describe_error(error)}")
        self.item, self.error = item, error


def describe_error(exc: BaseException) -> str:
    """``"Type: first line of the message"`` (the form the jobs' one-line errors use)."""
    return f"{type(exc).__name__}: {first_line(exc, '')}"


def cluster_cpus(ray) -> int:
    """The CPUs of the connected cluster (at least 1): the default number of tasks in flight."""
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def run_bounded(ray: Any, fn: Callable[..., Any], items: Iterable[Any], max_in_flight: int,
                on_result: Callable[[Any, Any], None],
                on_error: Callable[[Any, BaseException], None] | None = None, *,
                args: Callable[[Any], tuple] | None = None, options: Mapping[str, Any] | None = None,
                force_cancel: bool = False) -> int:
    """Run ``fn(*args(item))`` as one Ray task per item, at most ``max_in_flight`` at a time
    (see the module docstring).

    Args:
        ray: the ``ray`` module, connected (``init_ray``).
        fn: a plain, picklable function (made a remote function here).
        items: the work, submitted in order; consumed lazily.
        max_in_flight: the most tasks submitted and not yet handled (>= 1).
        on_result: ``on_result(item, value)`` in the driver as each task returns.
        on_error: ``on_error(item, exc)`` for a failed task; return to go on, raise to stop.
            None: raise ``TaskError``.
        args: ``item -> tuple`` of the task's arguments (default ``(item,)``).
        options: Ray task options (``num_cpus``, ``num_gpus``, ``max_retries``, ``runtime_env``, ...).
        force_cancel: on an early stop, kill the workers of the tasks in flight (``ray.cancel(force=True)``)
            instead of interrupting them.

    Returns the number of items handled (results plus handled failures).
    """
    if isinstance(max_in_flight, bool) or not isinstance(max_in_flight, int) or max_in_flight < 1:
        raise ValueError(f"max_in_flight must be an integer >= 1, got {max_in_flight!r}")
    remote = ray.remote(fn)
    if options:
        remote = remote.options(**options)
    args_of = args or (lambda item: (item,))
    queue = iter(items)
    pending: dict[Any, Any] = {}
    handled = 0
    exhausted = False
    try:
        while True:
            while not exhausted and len(pending) < max_in_flight:
                try:
                    item = next(queue)
                except StopIteration:
                    exhausted = True
                    break
                pending[remote.remote(*args_of(item))] = item
            if not pending:
                return handled
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                item = pending.pop(ref)
                try:
                    value = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    error = getattr(exc, "cause", None) or exc
                    if on_error is None:
                        raise TaskError(item, error) from None
                    on_error(item, error)
                else:
                    on_result(item, value)
                handled += 1
    finally:  # an early stop: cancel what is still in flight (the unsubmitted items are never submitted)
        for ref in pending:
            try:
                ray.cancel(ref, force=force_cancel)
            except Exception:  # noqa: BLE001 - a task that finished meanwhile, a lost connection
                pass
