"""Optimiser comparison: methods x seeds x budget, every sample recorded through the runner.

    >>> from wingbo.jobs.compare.running import load_config, run_comparison
    >>> cfg = load_config("experiments/configs/compare_tiny.toml")
    >>> result = run_comparison(cfg, "results/compare-tiny", progress=False)  # doctest: +SKIP
    >>> result.summary  # one row per method (pandas DataFrame)          # doctest: +SKIP

Layout of a comparison folder ``OUT``::

    OUT/config.json             the comparison's settings (CompareConfig.to_dict) of the last call
    OUT/runs/<label>-seed<k>/   one run directory per (method, seed), written by wingbo.runner.run
    OUT/summary.md, summary.csv one row per method (see ``summarize``)
    OUT/runs.csv                one row per run
    OUT/comparison.json         settings, reference, per-method and per-run summaries, timings
    OUT/convergence.png/.svg    best feasible P* vs evaluations (median + IQR over seeds) and,
                                with a reference optimum, the regret on a log scale
    OUT/feasible_fraction.png/.svg, OUT/time_per_iteration.png/.svg

Resume: a run whose metadata says ``completed`` with at least the budget's rows is skipped;
any other run (interrupted, killed, failed, or a smaller budget) is handed to the runner,
which resumes it exactly (``docs/records_and_runner.md``). Rerunning the same command is
therefore always safe and finishes what is missing.

Backends: ``"local"`` runs the runs in ``workers`` plain worker processes of the same
interpreter (or, with ``isolate=False``, one after the other in this process; Ray is not
imported); ``"ray"`` submits one Ray task per (method, seed) run, each writing its own run
directory through the same runner (the folder must be on storage every node sees). Both
set torch to one intra-op thread while a run executes, so the samples do not depend on the
backend or on the machine's core count: a comparison on Ray equals the local one, sample
for sample.

Modules: the configuration is ``wingbo.jobs.compare.config`` (TOML files, ``load_config``; see
``docs/compare.md``), the summaries, tables and figures ``wingbo.jobs.compare.report``; this module
runs the runs. ``wingbo.jobs.compare`` gathers the public names of all three.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import pandas as pd

from wingbo._util.pause import PAUSE_ENV_VARS
from wingbo.jobs.compare.config import CompareConfig, MethodSpec, check_methods, config_from_dict, run_dir_for
from wingbo.jobs.compare.report import _jsonable, load_reference, summarize, summarize_runs, write_outputs
from wingbo.errors import ConfigError, first_line
from wingbo.records.core import RecordsError, is_run_dir, read_metadata, utc_now_iso, write_json_atomic
from wingbo._util.threads import torch_threads

__all__ = ["ComparisonResult", "run_comparison", "run_one", "run_config", "run_state"]



# ============================================================================ one run

def run_config(config: CompareConfig, spec: MethodSpec) -> dict[str, Any]:
    """The ``config`` stored in the run's metadata: the same shape as ``wingbo optimize``'s, so
    ``wingbo optimize --run-dir OUT/runs/<label>-seed<k>`` can resume or extend a run too."""
    return {"options": dict(spec.options), "problem_args": config.problem.identity()}


def run_state(config: CompareConfig, label: str, seed: int, out_dir: str | os.PathLike) -> str:
    """``missing`` | ``completed`` (this run, finished with >= budget rows) | ``unfinished``
    (anything else: interrupted, killed, failed, a smaller budget, or a run directory that holds
    another run, which the runner then refuses with a message naming the difference)."""
    run_dir = run_dir_for(out_dir, label, seed)
    if not is_run_dir(run_dir):
        return "missing"
    try:
        meta = read_metadata(run_dir)
    except RecordsError:
        return "unfinished"
    spec = config.method(label)
    same = (meta.get("method") == spec.method and meta.get("seed") == seed
            and meta.get("batch_size") == config.batch_size
            and meta.get("config") == json.loads(json.dumps(run_config(config, spec))))
    if same and meta.get("status") == "completed" and int(meta.get("n_evaluations") or 0) >= config.budget \
            and int(meta.get("budget") or 0) >= config.budget:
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
    from wingbo.optim.registry import make_optimizer
    from wingbo.runner import RunConfigError, run

    spec = config.method(label)
    run_dir = run_dir_for(out_dir, label, seed)
    state = run_state(config, label, seed, out_dir)
    t0 = time.perf_counter()
    base = {"label": label, "seed": int(seed), "run_dir": str(run_dir), "host": socket.gethostname()}
    if state == "completed":
        meta = read_metadata(run_dir)
        return {**base, "action": "skipped", "status": "completed", "n_evaluations": int(meta["n_evaluations"]),
                "n_new": 0, "best_objective": math.nan, "seconds": 0.0}
    with contextlib.ExitStack() as stack:
        if threads is not None:
            stack.enter_context(torch_threads(threads))
            # numpy/scipy's BLAS and OpenMP pools too (Ray workers get OMP_NUM_THREADS=1): the rounding of a
            # multi-threaded BLAS call depends on the thread count, and the optimisers' scipy steps see it
            from threadpoolctl import threadpool_limits  # a dependency of botorch

            stack.enter_context(threadpool_limits(limits=threads))
        problem = config.problem.build()
        optimizer = make_optimizer(spec.method, problem, seed=int(seed), **spec.options)
        deadline = time.monotonic() + lock_wait
        while True:
            try:
                summary = run(problem, optimizer, config.budget, run_dir, batch_size=config.batch_size,
                              progress=progress, evaluator=evaluator, method=spec.method,
                              config=run_config(config, spec), fsync=fsync, callback=callback,
                              resume_hint="rerun the same comparison command")
                break
            except RunConfigError as exc:
                # a worker of a killed driver may still hold the run's lock for a moment
                if "in use by another process" not in str(exc) or time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
    return {**base, "action": "resumed" if summary.resumed else "started", "status": summary.status,
            "n_evaluations": summary.n_evaluations, "n_new": summary.n_new,
            "best_objective": summary.best_objective, "seconds": time.perf_counter() - t0}


# ============================================================================ driver
@dataclass
class ComparisonResult:
    """What ``run_comparison`` did and found.

    runs: one dict per run of this call (``run_one``'s, or ``{"action": "failed", "error"}``);
    summary: one row per method (``summarize``); per_run: one row per run
    (``summarize_runs``); reference: P*_ref used for regret (None: regret omitted) and
    reference_note why; files: the written outputs; status: ``completed`` (every run has its
    budget), ``incomplete`` (a run failed) or ``interrupted`` (Ctrl-C).
    """

    out_dir: Path
    config: CompareConfig
    backend: str
    runs: list[dict[str, Any]]
    summary: pd.DataFrame
    per_run: pd.DataFrame
    reference: float | None
    reference_note: str
    files: dict[str, Path]
    status: str
    seconds: float

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.runs if r.get("action") == "failed"]


def run_comparison(config: CompareConfig, out_dir: str | os.PathLike, backend: str = "local",
                   address: str | None = None, workers: int | None = None, progress: bool = True,
                   fsync: bool = True, log: Callable[[str], None] | None = None,
                   isolate: bool = True) -> ComparisonResult:
    """Run (or resume) every (method, seed) run of ``config`` into ``out_dir`` and write the report.

    Args:
        config: the comparison.
        out_dir: the results folder (created); its ``runs/`` holds one run directory per run.
        backend: ``"local"`` (one run after the other in this process; Ray is not imported)
            or ``"ray"`` (one Ray task per run).
        address: Ray only: the cluster to connect to (``ray.init(address=...)``, e.g.
            ``auto`` or ``ray://host:10001``); None starts a local cluster with ``workers``
            CPUs (or uses one already initialised in this process).
        workers: runs at a time: local, worker processes (default 1); Ray, tasks in flight
            (default: the cluster's CPUs).
        progress: a progress bar per run (local) / a line per finished run (both).
        fsync: flush every record to disk (False only for tests).
        log: where progress lines go (default: stderr when ``progress``).
        isolate: local only: run the runs in worker processes started with one BLAS/OpenMP
            thread (``SINGLE_THREAD_ENV``), the environment of a Ray worker (default). Some
            numerics (scipy's OpenBLAS, used e.g. by bo-grad's SLSQP steps) round differently
            in a process whose BLAS started with several threads, even when limited to one at
            run time; isolated runs give the Ray backend's samples bit for bit. False runs them
            in this process (no start-up cost; torch and BLAS limited to one thread at run
            time, which gives the same samples for sobol, random, bo and cand).

    A failed run is reported (``result.failed``, status ``incomplete``) and the others go on;
    rerunning resumes it. Ctrl-C stops the comparison (status ``interrupted``); rerunning
    resumes. The report (tables, figures) is written in every case from what is on disk.
    """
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
    if log is None:
        log = (lambda s: print(s, file=sys.stderr, flush=True)) if progress else (lambda s: None)
    check_methods(config)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "config.json", config.to_dict(), fsync=fsync)
    t0 = time.perf_counter()
    started = utc_now_iso()
    todo = []
    done: list[dict[str, Any]] = []
    for spec, seed in config.runs:
        if run_state(config, spec.label, seed, out) == "completed":
            done.append({"label": spec.label, "seed": seed, "run_dir": str(run_dir_for(out, spec.label, seed)),
                         "action": "skipped", "status": "completed"})
        else:
            todo.append((spec.label, seed))
    total = len(config.runs)
    log(f"wingbo compare: {total} runs ({len(config.methods)} methods x {len(config.seeds)} seeds, budget "
        f"{config.budget}) in {out}; {len(done)} already complete, {len(todo)} to run on the {backend} backend")
    status = "completed"
    try:
        if todo:
            if backend == "local":
                if isolate:
                    status = _run_processes(config, out, todo, workers or 1, progress, fsync, done, log, total)
                else:
                    status = _run_local(config, out, todo, progress, fsync, done, log, total)
            else:
                status = _run_ray(config, out, todo, address, workers, fsync, done, log, total)
    except KeyboardInterrupt:
        status = "interrupted"
    if status == "completed" and any(r.get("action") == "failed" for r in done):
        status = "incomplete"
    seconds = time.perf_counter() - t0
    reference, note = load_reference(config)
    per_run = summarize_runs(config, out, reference)
    summary = summarize(config, per_run, reference)
    files = write_outputs(config, out, per_run, summary, reference, note, fsync=fsync,
                          invocation={"started": started, "finished": utc_now_iso(), "backend": backend,
                                      "address": address, "workers": workers, "seconds": round(seconds, 3),
                                      "status": status, "host": socket.gethostname(), "runs": done})
    log(f"wingbo compare: {status} in {seconds:.1f} s; report in {out / 'summary.md'}")
    return ComparisonResult(out, config, backend, done, summary, per_run, reference, note, files, status, seconds)


def _line(r: Mapping[str, Any], k: int, total: int) -> str:
    head = f"[{k}/{total}] {r['label']} seed {r['seed']}: "
    if r.get("action") == "failed":
        return head + f"FAILED ({r.get('error')}); rerun to resume it"
    best = r.get("best_objective", math.nan)
    best_s = f", best feasible {best:.5g}" if isinstance(best, float) and math.isfinite(best) else ""
    return head + (f"{r['action']}, {r['status']}, {r.get('n_evaluations')} evaluations ({r.get('n_new', 0)} new)"
                   f"{best_s}, {r.get('seconds', 0.0):.1f} s")


def _run_local(config: CompareConfig, out: Path, todo: Sequence[tuple[str, int]], progress: bool, fsync: bool,
               done: list[dict[str, Any]], log: Callable[[str], None], total: int) -> str:
    for label, seed in todo:
        try:
            r = run_one(config, label, seed, out, progress=progress, fsync=fsync)
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # one failed run does not stop the others
            r = _failed(out, label, seed, f"{type(exc).__name__}: {first_line(exc)}")
        done.append(r)
        log(_line(r, len(done), total))
        if r.get("status") == "interrupted":
            return "interrupted"
    return "completed"


#: the thread environment of every run's process (a Ray worker with num_cpus=1 gets OMP_NUM_THREADS=1)
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _environ(values: Mapping[str, str]):
    """Set environment variables for the block (child processes started in it inherit them)."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


_WORKER_CODE = "import sys; from wingbo.jobs.compare.running import _worker_main; sys.exit(_worker_main())"


def _worker_main() -> int:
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
                r = run_one(config_from_dict(task["config"]), task["label"], task["seed"], task["out"],
                            progress=task["progress"], fsync=task["fsync"], callback=orphaned, threads=1)
            except Exception as exc:  # reported by the driver; the worker goes on
                r = _failed(Path(task["out"]), task["label"], task["seed"],
                            f"{type(exc).__name__}: {first_line(exc)}")
            results.write(json.dumps(_jsonable(r)) + "\n")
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
        self.proc = subprocess.Popen([sys.executable, "-c", _WORKER_CODE], stdin=subprocess.PIPE,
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


def _run_processes(config: CompareConfig, out: Path, todo: Sequence[tuple[str, int]], workers: int,
                   progress: bool, fsync: bool, done: list[dict[str, Any]], log: Callable[[str], None],
                   total: int) -> str:
    """The local backend: the runs in ``workers`` fresh worker processes (one BLAS/OpenMP thread each).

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
                  "fsync": fsync})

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
                    r = _failed(out, label, seed, f"the worker process died (exit status {w.proc.returncode})")
                    sel.unregister(w.proc.stdout)
                    pool.remove(w)
                    w = _Worker()
                    pool.append(w)
                    sel.register(w.proc.stdout, selectors.EVENT_READ, w)
                w.task = None
                done.append(r)
                log(_line(r, len(done), total))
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


def _failed(out: Path, label: str, seed: int, error: str) -> dict[str, Any]:
    return {"label": label, "seed": seed, "run_dir": str(run_dir_for(out, label, seed)), "action": "failed",
            "status": "failed", "error": error}


# ------------------------------------------------------------------ Ray
def _ray_run_task(config_doc: dict[str, Any], label: str, seed: int, out_dir: str, fsync: bool) -> dict[str, Any]:
    """One Ray task: ``run_one`` with one torch thread (the same call as the local backend)."""
    config = config_from_dict(config_doc)
    return run_one(config, label, seed, out_dir, progress=False, fsync=fsync, threads=1)


def _task_env() -> dict[str, str]:
    """The environment of a run's Ray task: one thread, and the test hook's variables if set
    (a Ray worker does not inherit the driver's environment)."""
    env = dict(SINGLE_THREAD_ENV)
    env.update({k: os.environ[k] for k in PAUSE_ENV_VARS if k in os.environ})
    return env


def _run_ray(config: CompareConfig, out: Path, todo: Sequence[tuple[str, int]], address: str | None,
             workers: int | None, fsync: bool, done: list[dict[str, Any]], log: Callable[[str], None],
             total: int) -> str:
    from wingbo.parallel.ray import init_ray

    ray, started_here = init_ray(address, workers)
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        in_flight_max = workers or max(1, cpus)
        # a worker killed by the OS is retried once (the retry resumes its run); an exception is not retried
        task = ray.remote(_ray_run_task).options(num_cpus=1, max_retries=1, retry_exceptions=False,
                                                 runtime_env={"env_vars": _task_env()})
        doc, out_abs = config.to_dict(), str(out.resolve())
        queue, pending = list(todo), {}
        try:
            while queue or pending:
                while queue and len(pending) < in_flight_max:
                    label, seed = queue.pop(0)
                    pending[task.remote(doc, label, seed, out_abs, fsync)] = (label, seed)
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    label, seed = pending.pop(ref)
                    try:
                        r = ray.get(ref)
                        if not is_run_dir(run_dir_for(out, label, seed)):
                            raise ConfigError(
                                f"the run was written by a worker on {r.get('host')} but "
                                f"{run_dir_for(out, label, seed)} is not visible here: on a multi-node cluster "
                                "the --out folder must be on storage shared by all nodes")
                    except (ray.exceptions.RayError, ConfigError) as exc:
                        cause = getattr(exc, "cause", None) or exc
                        r = {"label": label, "seed": seed, "run_dir": str(run_dir_for(out, label, seed)),
                             "action": "failed", "status": "failed",
                             "error": f"{type(cause).__name__}: {first_line(cause)}"}
                    done.append(r)
                    log(_line(r, len(done), total))
        finally:
            for ref in pending:  # Ctrl-C: stop what still runs (every record is atomic; rerun resumes)
                ray.cancel(ref, force=True)
        return "completed"
    finally:
        if started_here:
            ray.shutdown()




