"""The Ray backend of a grid of runs: one Ray task per (label, seed) run."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Sequence

from wingbo._util.pause import PAUSE_ENV_VARS
from wingbo.errors import ConfigError
from wingbo.jobs.grid.config import run_dir_for
from wingbo.jobs.grid.runs import failed_result, progress_line
from wingbo.jobs.grid.workers import SINGLE_THREAD_ENV, resolve_target
from wingbo.records import is_run_dir

__all__ = ["run_on_ray"]


def _ray_run_task(target: str, config_doc: dict[str, Any], label: str, seed: int, out_dir: str,
                  fsync: bool) -> dict[str, Any]:
    """One Ray task: ``target`` (``run_one`` of the job) with one torch thread (the same call as the
    local backend)."""
    return resolve_target(target)(config_doc, label, seed, out_dir, progress=False, fsync=fsync, threads=1)


def _task_env() -> dict[str, str]:
    """The environment of a run's Ray task: one thread, and the test hook's variables if set
    (a Ray worker does not inherit the driver's environment)."""
    env = dict(SINGLE_THREAD_ENV)
    env.update({k: os.environ[k] for k in PAUSE_ENV_VARS if k in os.environ})
    return env


def run_on_ray(config: Any, out: Path, todo: Sequence[tuple[str, int]], address: str | None,
               workers: int | None, fsync: bool, done: list[dict[str, Any]], log: Callable[[str], None],
               total: int, target: str, visible: Callable[[Path], bool] = is_run_dir) -> str:
    """Every (label, seed) of ``todo`` as one Ray task (at most ``workers`` in flight); a failed
    run is recorded in ``done`` and the others go on. ``config`` has ``to_dict()``, which
    ``target`` (``"module:function"``, as for ``run_processes``) rebuilds in the task.
    ``visible(run_dir)``: whether a finished run's directory is seen by this driver (default: a
    runner run directory is there), the check that the folder is shared by every node."""
    from wingbo.parallel.pool import cluster_cpus, describe_error, run_bounded
    from wingbo.parallel.ray import init_ray

    ray, started_here = init_ray(address, workers)
    doc, out_abs = config.to_dict(), str(out.resolve())

    def finished(r: dict[str, Any]) -> None:
        done.append(r)
        log(progress_line(r, len(done), total))

    def on_error(item: tuple[str, int], exc: BaseException) -> None:
        finished(failed_result(out, *item, describe_error(exc)))

    def on_result(item: tuple[str, int], r: dict[str, Any]) -> None:
        if not visible(run_dir_for(out, *item)):
            on_error(item, ConfigError(
                f"the run was written by a worker on {r.get('host')} but {run_dir_for(out, *item)} is not visible "
                "here: on a multi-node cluster the --out folder must be on storage shared by all nodes"))
        else:
            finished(r)

    try:
        # a worker killed by the OS is retried once (the retry resumes its run); an exception is not retried;
        # Ctrl-C cancels (kills) what still runs: every record is atomic, and a rerun resumes
        run_bounded(ray, _ray_run_task, todo, workers or cluster_cpus(ray), on_result, on_error,
                    args=lambda item: (target, doc, *item, out_abs, fsync),
                    options={"num_cpus": 1, "max_retries": 1, "retry_exceptions": False,
                             "runtime_env": {"env_vars": _task_env()}}, force_cancel=True)
        return "completed"
    finally:
        if started_here:
            ray.shutdown()
