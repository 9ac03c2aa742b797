"""The local backend of a grid of runs: runs in plain worker processes, one BLAS/OpenMP thread each."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any, Callable, Sequence

from wingbo._util.jsonio import jsonable
from wingbo.errors import first_line
from wingbo.jobs.grid.runs import failed_result, progress_line

__all__ = ["SINGLE_THREAD_ENV", "WORKER_CODE", "resolve_target", "run_processes", "worker_main"]

# a task's target is the function a worker runs, as "module:function" (each job names its own, e.g.
# ``wingbo.jobs.compare.runs:run_task``): ``fn(config_doc, label, seed, out, progress=, fsync=,
# callback=, threads=) -> result dict``


def resolve_target(target: str):
    """The function named by ``"module:function"``."""
    import importlib

    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


#: the thread environment of every run's process (a Ray worker with num_cpus=1 gets OMP_NUM_THREADS=1)
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


# a Ctrl-C while the worker still imports must not print a traceback: one exit status, 130
WORKER_CODE = ("import sys\ntry:\n    from wingbo.jobs.grid.workers import worker_main\n"
                "except KeyboardInterrupt:\n    sys.exit(130)\nsys.exit(worker_main())")


def worker_main() -> int:
    """A local worker process: one JSON task per line on stdin -> one JSON result per line.

    Everything the run prints (to stdout too) goes to stderr; results go to the original
    stdout. The worker stops its run cleanly (as after Ctrl-C) when its parent dies.
    """
    results = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # prints of the optimisers, C libraries included, go to stderr
    sys.stdout = sys.stderr
    parent = os.getppid()

    def orphaned(_rows: Any) -> None:
        if os.getppid() != parent:
            raise KeyboardInterrupt

    try:
        for line in sys.stdin:
            task = json.loads(line)
            try:
                fn = resolve_target(task["target"])
                r = fn(task["config"], task["label"], task["seed"], task["out"],
                       progress=task["progress"], fsync=task["fsync"], callback=orphaned, threads=1)
            except Exception as exc:  # reported by the driver; the worker goes on
                r = failed_result(Path(task["out"]), task["label"], task["seed"],
                            f"{type(exc).__name__}: {first_line(exc)}")
            results.write(json.dumps(jsonable(r)) + "\n")
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # the driver is gone
        return 1
    return 0


class _Worker:
    """A local worker process (``_worker_main``) started with ``SINGLE_THREAD_ENV``."""

    def __init__(self) -> None:
        import subprocess

        env = {**os.environ, **SINGLE_THREAD_ENV}
        self.proc = subprocess.Popen([sys.executable, "-c", WORKER_CODE], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env, text=True, bufsize=1)
        self.task: tuple[str, int] | None = None

    def submit(self, task: dict[str, Any]) -> None:
        self.task = (task["label"], task["seed"])
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps(task) + "\n")
        self.proc.stdin.flush()

    def close(self, timeout: float = 60.0) -> None:
        import subprocess

        try:
            if self.proc.stdin is not None:
                self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout=timeout)
        except (subprocess.TimeoutExpired, KeyboardInterrupt):
            self.proc.kill()
            self.proc.wait()


def run_processes(config: Any, out: Path, todo: Sequence[tuple[str, int]], workers: int,
                   progress: bool, fsync: bool, done: list[dict[str, Any]], log: Callable[[str], None],
                   total: int, target: str) -> str:
    """The local backend: the runs in ``workers`` fresh worker processes (one BLAS/OpenMP thread each).

    ``config`` is anything with ``to_dict()`` that ``target`` (``"module:function"``) rebuilds; each task is ``target(config.to_dict(), label, seed, out, ...)``.

    Plain subprocesses (not multiprocessing), so that it works from any script or notebook.
    A worker that dies costs its own run (reported as failed; the next call resumes it).
    """
    import selectors

    doc, status = config.to_dict(), "completed"
    bars = progress and workers == 1  # several bars at once would garble the terminal
    queue = list(todo)
    pool = [_Worker() for _ in range(min(workers, len(queue)))]
    sel = selectors.DefaultSelector()
    for w in pool:
        sel.register(w.proc.stdout, selectors.EVENT_READ, w)

    def dispatch(w: _Worker) -> None:
        label, seed = queue.pop(0)
        w.submit({"config": doc, "label": label, "seed": seed, "out": str(out.resolve()), "progress": bars,
                  "fsync": fsync, "target": target})

    try:
        for w in pool:
            if queue:
                dispatch(w)
        while any(w.task is not None for w in pool):
            for key, _ in sel.select():
                w = key.data
                line = w.proc.stdout.readline()
                label, seed = w.task
                if line:
                    r = json.loads(line)
                else:  # the worker died (killed, out of memory): report its run, start another worker
                    w.proc.wait()
                    r = failed_result(out, label, seed, f"the worker process died (exit status {w.proc.returncode})")
                    sel.unregister(w.proc.stdout)
                    pool.remove(w)
                    w = _Worker()
                    pool.append(w)
                    sel.register(w.proc.stdout, selectors.EVENT_READ, w)
                w.task = None
                done.append(r)
                log(progress_line(r, len(done), total))
                if r.get("status") == "interrupted":
                    status, queue = "interrupted", []
                if queue:
                    dispatch(w)
    except KeyboardInterrupt:
        status = "interrupted"  # Ctrl-C reaches the workers too: their runners stop cleanly between samples
    finally:
        sel.close()
        for w in pool:
            w.close()
    return status
