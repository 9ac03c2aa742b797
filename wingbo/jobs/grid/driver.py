"""Running a grid of runs: one run directory per (label, seed) point, on the local worker
processes or on Ray, resumable, with a progress line per finished run.

    >>> status, done = run_grid(config, out, keys, state=lambda label, seed: "missing",   # doctest: +SKIP
    ...                         target="wingbo.jobs.compare.runs:run_task", run_fn=run_one)

The rule every job follows (compare, benchmark, the design studies):

* ``keys``: every point as ``(label, seed)``; the run directory of a point is
  ``run_dir_for(out, label, seed)`` = ``OUT/runs/<label>-seed<k>``.
* ``state(label, seed)`` says ``"completed"`` for a point whose results are on disk: it is
  skipped (reported as ``skipped``) and never handed to a worker; any other point runs, and its
  ``run_one`` resumes whatever a killed or interrupted call left behind.
* Backends: ``"local"`` with ``isolate`` (default) runs the points in ``workers`` fresh
  worker processes with one BLAS/OpenMP thread each (``wingbo.jobs.grid.workers``); without
  ``isolate``, one after the other in this process; ``"ray"`` submits one Ray task per point
  (``wingbo.jobs.grid.on_ray``). A worker runs ``target`` (``"module:function"``,
  ``fn(config.to_dict(), label, seed, out, progress=, fsync=, callback=, threads=)``); the
  in-process backend calls ``run_fn(config, label, seed, out, progress=, fsync=)``.
* A failed point is reported (``action = "failed"``; status ``incomplete``) and the others go
  on; Ctrl-C stops cleanly (status ``interrupted``). Rerunning the same call finishes what is
  missing.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Sequence

from wingbo.errors import ConfigError, first_line
from wingbo.jobs.grid.config import run_dir_for
from wingbo.jobs.grid.runs import failed_result, progress_line

__all__ = ["check_execution", "run_in_process", "run_grid"]


def check_execution(out_dir: str | os.PathLike, backend: str, address: str | None, workers: int | None,
                    isolate: bool) -> Path:
    """The results folder as a ``Path`` after checking the execution settings that a comparison
    and a benchmark share (``ConfigError``, one line, before anything is written)."""
    if backend not in ("local", "ray"):
        raise ConfigError(f"unknown backend {backend!r}; use 'local' or 'ray'")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if backend == "local" and address:
        raise ConfigError("--address is for --backend ray")
    if backend == "local" and not isolate and (workers or 1) > 1:
        raise ConfigError("several local workers need isolate=True (worker processes)")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: exists and is not a folder")
    return out


def run_in_process(run_fn: Callable[..., dict[str, Any]], config: Any, out: Path, todo: Sequence[tuple[str, int]],
                   progress: bool, fsync: bool, done: list[dict[str, Any]], log: Callable[[str], None],
                   total: int) -> str:
    """The runs ``todo`` one after the other in this process (``isolate=False``): ``run_fn`` is the
    job's ``run_one(config, label, seed, out, progress=, fsync=)``; a failed run is recorded in
    ``done`` and the others go on; ``"interrupted"`` or ``"completed"``."""
    for label, seed in todo:
        try:
            r = run_fn(config, label, seed, out, progress=progress, fsync=fsync)
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # one failed run does not stop the others
            r = failed_result(out, label, seed, f"{type(exc).__name__}: {first_line(exc)}")
        done.append(r)
        log(progress_line(r, len(done), total))
        if r.get("status") == "interrupted":
            return "interrupted"
    return "completed"


def run_grid(config: Any, out: Path, keys: Sequence[tuple[str, int]], state: Callable[[str, int], str],
             target: str, run_fn: Callable[..., dict[str, Any]], backend: str = "local", address: str | None = None,
             workers: int | None = None, isolate: bool = True, progress: bool = True, fsync: bool = True,
             log: Callable[[str], None] = lambda s: None,
             header: Callable[[int, int], str] | None = None,
             visible: Callable[[Path], bool] | None = None) -> tuple[str, list[dict[str, Any]]]:
    """Run (or resume) every point of ``keys`` that ``state`` does not call ``"completed"``.

    ``config``: the job's config (``to_dict()`` for the worker processes and Ray tasks);
    ``header(n_done, n_todo)``: the line logged before anything runs (None: none). Returns
    ``(status, done)``: ``completed`` | ``incomplete`` (a point failed) | ``interrupted``, and
    one result dict per point of this call (skipped ones included), in the order they finished.
    ``visible(run_dir)``: on Ray, whether a finished point's directory is seen by the driver
    (default: it is a runner run directory).
    Call ``check_execution`` first (the execution settings are not checked here).
    """
    from wingbo.jobs.grid.on_ray import run_on_ray
    from wingbo.jobs.grid.workers import run_processes

    todo, done = [], []
    for label, seed in keys:
        if state(label, seed) == "completed":
            done.append({"label": label, "seed": seed, "run_dir": str(run_dir_for(out, label, seed)),
                         "action": "skipped", "status": "completed"})
        else:
            todo.append((label, seed))
    total = len(keys)
    if header is not None:
        log(header(len(done), len(todo)))
    status = "completed"
    try:
        if todo:
            if backend == "local" and isolate:
                status = run_processes(config, out, todo, workers or 1, progress, fsync, done, log, total,
                                       target=target)
            elif backend == "local":
                status = run_in_process(run_fn, config, out, todo, progress, fsync, done, log, total)
            else:
                status = run_on_ray(config, out, todo, address, workers, fsync, done, log, total, target=target,
                                    **({"visible": visible} if visible is not None else {}))
    except KeyboardInterrupt:
        status = "interrupted"
    if status == "completed" and any(r.get("action") == "failed" for r in done):
        status = "incomplete"
    return status, done
