"""Optimiser comparison: methods x seeds x budget, every sample recorded through the runner.

    >>> from wingbo.compare import load_config, run_comparison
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

Backends: ``"local"`` runs the runs one after the other in this process (Ray is not
imported); ``"ray"`` submits one Ray task per (method, seed) run, each writing its own run
directory through the same runner (the folder must be on storage every node sees). Both
set torch to one intra-op thread while a run executes, so the samples do not depend on the
backend or on the machine's core count: a comparison on Ray equals the local one, sample
for sample.

Config files are TOML (``load_config``); see ``docs/compare.md``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import re
import socket
import sys
import time
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd
import torch

from .atomic_files import atomic_write_text
from .errors import CommandError
from .records import (RecordsError, is_run_dir, package_versions, read_metadata, read_run, read_schema,
                      write_json_atomic)

__all__ = [
    "MethodSpec",
    "ProblemSpec",
    "CompareConfig",
    "ComparisonResult",
    "load_config",
    "config_from_dict",
    "run_comparison",
    "run_one",
    "run_dir_for",
    "summarize",
    "summarize_runs",
    "convergence_frames",
    "load_reference",
    "write_outputs",
    "REACH_TOLERANCES",
    "DEFAULT_REFERENCE_PATH",
]

#: relative gaps to P*_ref whose first-hit evaluation count the summary reports
REACH_TOLERANCES: tuple[float, ...] = (1e-2, 5e-3, 1e-3)
#: where ``experiments/find_reference_optimum.py`` writes the model's true optimum
DEFAULT_REFERENCE_PATH = Path(__file__).resolve().parents[1] / "data" / "reference_optimum.json"
#: asks at the end of a run whose median is "time per iteration at the end of the budget"
END_ITERATIONS = 10

_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
_PROBLEM_ARGS = ("mass_g", "re_max", "space", "sigma", "scheme", "n_span", "n_time", "dtype")


# ============================================================================ config
@dataclass(frozen=True)
class MethodSpec:
    """One compared method.

    label: the name in tables, figures and run directories (``<label>-seed<k>``; letters,
    digits, ``_.+-``); method: the registered optimiser (``wingbo.optim.registry.METHODS``;
    default: the label); options: keywords of its ``from_problem`` (JSON values).
    """

    label: str
    method: str = ""
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.label, str) or not _LABEL.match(self.label):
            raise ValueError(f"method label {self.label!r}: use letters, digits and _.+- (it names run directories)")
        if not self.method:
            object.__setattr__(self, "method", self.label)
        if not isinstance(self.options, Mapping):
            raise ValueError(f"method {self.label!r}: options must be a table, got {type(self.options).__name__}")
        try:
            opts = json.loads(json.dumps(dict(self.options)))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"method {self.label!r}: options must be JSON values ({exc})") from None
        object.__setattr__(self, "options", opts)

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "method": self.method, "options": dict(self.options)}


@dataclass(frozen=True)
class ProblemSpec:
    """The hover problem of every run (the options of ``wingbo optimize``).

    mass_g: body mass [g]; re_max: Reynolds-number limit; space: ``table1`` or
    ``scaling-law`` (with half-width ``sigma``); scheme, n_span, n_time: the model
    resolution (None: the scheme's defaults); dtype: ``float64`` or ``float32``.
    """

    mass_g: float = 30.0
    re_max: float = 13000.0
    space: str = "table1"
    sigma: float = 0.2
    scheme: str = "gauss"
    n_span: int | None = None
    n_time: int | None = None
    dtype: str = "float64"

    def __post_init__(self) -> None:
        for name in ("mass_g", "re_max", "sigma"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"problem.{name} must be a finite number > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.space not in ("table1", "scaling-law"):
            raise ValueError(f"problem.space must be 'table1' or 'scaling-law', got {self.space!r}")
        if self.scheme not in ("gauss", "midpoint"):
            raise ValueError(f"problem.scheme must be 'gauss' or 'midpoint', got {self.scheme!r}")
        for name in ("n_span", "n_time"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                raise ValueError(f"problem.{name} must be a positive integer (or left out), got {v!r}")
        if self.dtype not in ("float64", "float32"):
            raise ValueError(f"problem.dtype must be 'float64' or 'float32', got {self.dtype!r}")

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def build(self):
        """The ``HoverProblem`` (on the CPU), built exactly as ``wingbo optimize`` builds it."""
        import argparse

        from .cli_common import problem_from_args

        return problem_from_args(argparse.Namespace(**self.to_dict(), device="cpu"))

    @property
    def is_default(self) -> bool:
        """The paper's problem at the default resolution (the one ``data/reference_optimum.json`` is for)."""
        d = ProblemSpec()
        keys = [k for k in _PROBLEM_ARGS if not (k == "sigma" and self.space == "table1")]
        return all(getattr(self, k) == getattr(d, k) for k in keys)


@dataclass(frozen=True)
class CompareConfig:
    """A comparison: every method of ``methods`` with every seed of ``seeds``, ``budget``
    evaluations each (initial design included), ``batch_size`` points per ask.

    reference: the best known objective for regret: ``"auto"`` (``data/reference_optimum.json``
    when the problem is the default one), a number [W/g], a path to such a JSON file, or
    ``"none"``. name: a label for the report.
    """

    methods: tuple[MethodSpec, ...] = (
        MethodSpec("bo"), MethodSpec("bo-grad"), MethodSpec("cand"), MethodSpec("sobol"), MethodSpec("random"))
    seeds: tuple[int, ...] = (0, 1, 2)
    budget: int = 50
    batch_size: int = 1
    problem: ProblemSpec = field(default_factory=ProblemSpec)
    reference: Any = "auto"
    name: str = "default"

    def __post_init__(self) -> None:
        methods = tuple(m if isinstance(m, MethodSpec) else MethodSpec(**m) for m in self.methods)
        if not methods:
            raise ValueError("a comparison needs at least one method")
        labels = [m.label for m in methods]
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise ValueError(f"method labels must be unique; repeated: {dup} (give each variant its own label)")
        object.__setattr__(self, "methods", methods)
        seeds = tuple(self.seeds)
        if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
            raise ValueError(f"seeds must be a non-empty list of integers >= 0, got {list(seeds)}")
        if len(set(seeds)) != len(seeds):
            raise ValueError(f"seeds must be distinct, got {list(seeds)}")
        object.__setattr__(self, "seeds", seeds)
        for name in ("budget", "batch_size"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if isinstance(self.problem, Mapping):
            object.__setattr__(self, "problem", ProblemSpec(**self.problem))
        ref = self.reference
        if not (ref is None or isinstance(ref, str) or (isinstance(ref, (int, float)) and not isinstance(ref, bool)
                                                         and math.isfinite(ref))):
            raise ValueError(f"reference must be 'auto', 'none', a number or a path, got {ref!r}")
        if not isinstance(self.name, str) or not _LABEL.match(self.name):
            raise ValueError(f"name {self.name!r}: use letters, digits and _.+-")

    @property
    def runs(self) -> list[tuple[MethodSpec, int]]:
        """Every (method, seed) pair, in config order (methods outer, seeds inner)."""
        return [(m, s) for m in self.methods for s in self.seeds]

    def method(self, label: str) -> MethodSpec:
        for m in self.methods:
            if m.label == label:
                return m
        raise KeyError(f"no method labelled {label!r} in the comparison")

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "budget": self.budget, "batch_size": self.batch_size, "seeds": list(self.seeds),
                "reference": self.reference, "problem": self.problem.to_dict(),
                "methods": [m.to_dict() for m in self.methods]}


_TOP_KEYS = {"name", "budget", "batch_size", "seeds", "n_seeds", "reference", "problem", "methods"}


def config_from_dict(doc: Mapping[str, Any], source: str = "config") -> CompareConfig:
    """A ``CompareConfig`` from the TOML/JSON structure (see ``docs/compare.md``).

    ``methods`` is a list of tables ``{name|label, method?, options?}`` or of strings;
    ``seeds`` a list, or ``n_seeds = N`` for ``0 .. N-1``. Unknown keys are refused.
    """
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise CommandError(f"{source}: unknown key(s) {unknown}; allowed: {sorted(_TOP_KEYS)}")
    kw: dict[str, Any] = {k: doc[k] for k in ("name", "budget", "batch_size", "reference") if k in doc}
    if "seeds" in doc and "n_seeds" in doc:
        raise CommandError(f"{source}: give seeds or n_seeds, not both")
    if "n_seeds" in doc:
        n = doc["n_seeds"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise CommandError(f"{source}: n_seeds must be a positive integer, got {n!r}")
        kw["seeds"] = tuple(range(n))
    elif "seeds" in doc:
        if not isinstance(doc["seeds"], list):
            raise CommandError(f"{source}: seeds must be a list of integers, got {doc['seeds']!r}")
        kw["seeds"] = tuple(doc["seeds"])
    try:
        if "problem" in doc:
            p = doc["problem"]
            if not isinstance(p, Mapping):
                raise CommandError(f"{source}: [problem] must be a table")
            bad = sorted(set(p) - set(_PROBLEM_ARGS))
            if bad:
                raise CommandError(f"{source}: unknown problem key(s) {bad}; allowed: {list(_PROBLEM_ARGS)}")
            kw["problem"] = ProblemSpec(**p)
        if "methods" in doc:
            methods = []
            for i, m in enumerate(doc["methods"]):
                if isinstance(m, str):
                    methods.append(MethodSpec(m))
                    continue
                if not isinstance(m, Mapping):
                    raise CommandError(f"{source}: methods[{i}] must be a table or a name, got {m!r}")
                bad = sorted(set(m) - {"name", "label", "method", "options"})
                if bad:
                    raise CommandError(f"{source}: methods[{i}]: unknown key(s) {bad}; allowed: name (or label), "
                                       "method, options")
                label = m.get("label", m.get("name"))
                if label is None:
                    raise CommandError(f"{source}: methods[{i}] needs a name")
                methods.append(MethodSpec(label, m.get("method", ""), m.get("options", {})))
            kw["methods"] = tuple(methods)
        return CompareConfig(**kw)
    except (ValueError, TypeError) as exc:
        raise CommandError(f"{source}: {exc}") from None


def load_config(path: str | os.PathLike) -> CompareConfig:
    """Read a comparison config from a TOML file (``tomllib``)."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise CommandError(f"{p}: no such config file") from None
    except tomllib.TOMLDecodeError as exc:
        raise CommandError(f"{p}: not valid TOML ({exc})") from None
    return config_from_dict(doc, source=str(p))


def check_methods(config: CompareConfig) -> None:
    """Build every method once (seed 0) so that an unknown method or option fails before any run."""
    from .optim.registry import MethodUnavailableError, OptionError, UnknownMethodError, make_optimizer

    problem = config.problem.build()
    for m in config.methods:
        try:
            make_optimizer(m.method, problem, seed=config.seeds[0], **m.options)
        except (UnknownMethodError, MethodUnavailableError, OptionError) as exc:
            raise CommandError(f"method {m.label!r}: {exc}") from None
        except (TypeError, ValueError, RuntimeError) as exc:
            raise CommandError(f"method {m.label!r} ({m.method}): {exc}") from None


# ============================================================================ one run
def run_dir_for(out_dir: str | os.PathLike, label: str, seed: int) -> Path:
    """``OUT/runs/<label>-seed<seed>``."""
    return Path(out_dir) / "runs" / f"{label}-seed{seed}"


def run_config(config: CompareConfig, spec: MethodSpec) -> dict[str, Any]:
    """The ``config`` stored in the run's metadata: the same shape as ``wingbo optimize``'s, so
    ``wingbo optimize --run-dir OUT/runs/<label>-seed<k>`` can resume or extend a run too."""
    return {"options": dict(spec.options), "problem_args": config.problem.to_dict()}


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
    from .optim.registry import make_optimizer
    from .runner import RunConfigError, run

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
            old = torch.get_num_threads()
            torch.set_num_threads(threads)
            stack.callback(torch.set_num_threads, old)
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
        raise CommandError(f"unknown backend {backend!r}; use 'local' or 'ray'")
    if workers is not None and workers < 1:
        raise CommandError(f"--workers must be >= 1, got {workers}")
    if backend == "local" and address:
        raise CommandError("--address is for --backend ray")
    if backend == "local" and not isolate and (workers or 1) > 1:
        raise CommandError("several local workers need isolate=True (worker processes)")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise CommandError(f"{out}: exists and is not a folder")
    if log is None:
        log = (lambda s: print(s, file=sys.stderr, flush=True)) if progress else (lambda s: None)
    check_methods(config)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "config.json", config.to_dict(), fsync=fsync)
    t0 = time.perf_counter()
    started = _now()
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
                          invocation={"started": started, "finished": _now(), "backend": backend,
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
            r = _failed(out, label, seed, f"{type(exc).__name__}: {_first_line(exc)}")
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


_WORKER_CODE = "import sys; from wingbo.compare import _worker_main; sys.exit(_worker_main())"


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
                            f"{type(exc).__name__}: {_first_line(exc)}")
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


def _run_ray(config: CompareConfig, out: Path, todo: Sequence[tuple[str, int]], address: str | None,
             workers: int | None, fsync: bool, done: list[dict[str, Any]], log: Callable[[str], None],
             total: int) -> str:
    from .ray_backend import init_ray

    ray, started_here = init_ray(address, workers)
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        in_flight_max = workers or max(1, cpus)
        # a worker killed by the OS is retried once (the retry resumes its run); an exception is not retried
        task = ray.remote(_ray_run_task).options(num_cpus=1, max_retries=1, retry_exceptions=False,
                                                 runtime_env={"env_vars": dict(SINGLE_THREAD_ENV)})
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
                            raise CommandError(
                                f"the run was written by a worker on {r.get('host')} but "
                                f"{run_dir_for(out, label, seed)} is not visible here: on a multi-node cluster "
                                "the --out folder must be on storage shared by all nodes")
                    except (ray.exceptions.RayError, CommandError) as exc:
                        cause = getattr(exc, "cause", None) or exc
                        r = {"label": label, "seed": seed, "run_dir": str(run_dir_for(out, label, seed)),
                             "action": "failed", "status": "failed",
                             "error": f"{type(cause).__name__}: {_first_line(cause)}"}
                    done.append(r)
                    log(_line(r, len(done), total))
        finally:
            for ref in pending:  # Ctrl-C: stop what still runs (every record is atomic; rerun resumes)
                ray.cancel(ref, force=True)
        return "completed"
    finally:
        if started_here:
            ray.shutdown()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# ============================================================================ reference
def load_reference(config: CompareConfig) -> tuple[float | None, str]:
    """(P*_ref or None, a note saying where it comes from or why regret is omitted)."""
    ref = config.reference
    if ref is None or (isinstance(ref, str) and ref.lower() in ("none", "off", "")):
        return None, "no reference optimum (reference = none): regret panels and columns are omitted"
    if isinstance(ref, (int, float)):
        return float(ref), f"reference optimum P*_ref = {float(ref):.8g} W/g (from the config)"
    auto = isinstance(ref, str) and ref.lower() == "auto"
    path = Path(ref)
    if auto:  # the source checkout's data/ (editable install), else ./data/ of the working directory
        path = next((p for p in (DEFAULT_REFERENCE_PATH, Path("data") / DEFAULT_REFERENCE_PATH.name) if p.is_file()),
                    DEFAULT_REFERENCE_PATH)
    if auto and not config.problem.is_default:
        return None, ("regret omitted: data/reference_optimum.json (the model's true optimum) is for the default "
                      "problem (Table 1 box, 30 g, Re_max 13000, default resolution, float64) and this comparison "
                      "uses another; set reference = <P*_ref in W/g> in the config to get regret")
    if not path.is_file():
        if auto:
            return None, ("regret omitted: no data/reference_optimum.json (write it with "
                          "experiments/find_reference_optimum.py)")
        raise CommandError(f"reference file {path} does not exist")
    try:
        doc = json.loads(path.read_text())
        value = _reference_value(doc)
    except (ValueError, KeyError, TypeError) as exc:
        raise CommandError(f"{path}: cannot read the reference optimum ({exc})") from None
    return value, f"reference optimum P*_ref = {value:.8g} W/g from {'data/' + path.name if auto else path}"


def _reference_value(doc: Mapping[str, Any]) -> float:
    for key in ("p_star_w_per_g", "p_star_ref", "objective", "p_star"):
        if key in doc and isinstance(doc[key], (int, float)) and math.isfinite(doc[key]):
            return float(doc[key])
    raise KeyError("no p_star_w_per_g / p_star_ref key")


# ============================================================================ summaries
def _best_so_far(df: pd.DataFrame) -> np.ndarray:
    """Best feasible objective after each evaluation (inf before the first feasible one)."""
    obj = df["objective"].to_numpy(dtype=float)
    ok = df["feasible"].to_numpy(dtype=bool) & np.isfinite(obj)
    return np.minimum.accumulate(np.where(ok, obj, np.inf)) if len(obj) else np.empty(0)


def _run_frames(config: CompareConfig, out: Path) -> dict[tuple[str, int], pd.DataFrame]:
    frames = {}
    for spec, seed in config.runs:
        d = run_dir_for(out, spec.label, seed)
        if is_run_dir(d):
            df = read_run(d)
            if len(df):
                frames[(spec.label, seed)] = df
    return frames


def summarize_runs(config: CompareConfig, out_dir: str | os.PathLike, reference: float | None) -> pd.DataFrame:
    """One row per (method, seed) run on disk: evaluations, status, feasible fraction, best
    feasible P* and its design, regret, evaluations to reach each tolerance of P*_ref, and
    timings (median ask time at the end of the run and overall, mean time per iteration)."""
    out = Path(out_dir)
    rows = []
    for spec, seed in config.runs:
        d = run_dir_for(out, spec.label, seed)
        row: dict[str, Any] = {"label": spec.label, "method": spec.method, "seed": seed, "run_dir": str(d)}
        if not is_run_dir(d):
            rows.append({**row, "status": "missing", "evaluations": 0})
            continue
        meta = read_metadata(d)
        df = read_run(d)
        n = len(df)
        row.update(status=meta.get("status"), evaluations=n,
                   feasible_fraction=float(df["feasible"].mean()) if n else math.nan,
                   failed=int(df["failed"].sum()) if n else 0)
        best = _best_so_far(df)
        b = float(best[-1]) if n and math.isfinite(best[-1]) else math.nan
        row["best_objective"] = b
        if math.isfinite(b):
            i = int(np.argmax(best == b))
            row["best_eval_index"] = int(df["eval_index"].iloc[i])
            schema = read_schema(d)
            for c in (schema.design_names if schema is not None else ()):
                row[c] = float(df[c].iloc[i])
        if reference is not None:
            row["regret"] = b - reference if math.isfinite(b) else math.nan
            row["relative_regret"] = b / reference - 1.0 if math.isfinite(b) else math.nan
            for tol in REACH_TOLERANCES:
                hit = np.nonzero(best <= reference * (1.0 + tol))[0]
                row[f"evals_to_{_tol_name(tol)}"] = float(hit[0] + 1) if hit.size else math.inf
        if n:
            per_iter = df.groupby("iteration").agg(ask=("ask_seconds", "first"), ev=("eval_seconds", "sum"))
            asks = per_iter["ask"].to_numpy(dtype=float)
            row["ask_seconds_end"] = float(np.median(asks[-END_ITERATIONS:]))
            row["ask_seconds_mean"] = float(np.mean(asks))
            row["eval_seconds_mean"] = float(df["eval_seconds"].mean())
            row["seconds_per_iteration"] = float((per_iter["ask"] + per_iter["ev"]).mean())
            row["compute_seconds"] = float((per_iter["ask"] + per_iter["ev"]).sum())
        rows.append(row)
    return pd.DataFrame(rows)


def _tol_name(tol: float) -> str:
    return f"{tol * 100:g}pct".replace(".", "p")


def _q(values: np.ndarray, q: float) -> float:
    """Quantile over the finite values (NaN if none)."""
    v = values[np.isfinite(values)]
    return float(np.quantile(v, q)) if v.size else math.nan


def _q_best(values: np.ndarray, q: float) -> float:
    """Quantile of per-seed best values, a seed without a feasible point counting as +inf, by
    the nearest-rank rule, exactly as the convergence figure draws its median and band."""
    v = np.where(np.isnan(values), np.inf, values)
    return float(np.quantile(v, q, method="nearest")) if v.size else math.nan


def summarize(config: CompareConfig, per_run: pd.DataFrame, reference: float | None) -> pd.DataFrame:
    """One row per method, from ``summarize_runs``'s table.

    Columns: label, method, runs, completed, evaluations (median per run), feasible_fraction
    (mean over runs), best_median / best_q25 / best_q75 (best feasible P* over seeds [W/g],
    nearest-rank quantiles with a run without a feasible point counted as +inf, as the
    convergence figure draws them), best_min, runs_without_feasible; with a reference: regret_median [W/g],
    relative_regret_median, and for each tolerance ``evals_to_<tol>_median`` (median over
    seeds, a run that never got there counted as infinitely many: inf = not reached by the
    median seed) and ``reached_<tol>`` (how many seeds got there); timings:
    ask_seconds_end (median over seeds of each run's median ask time over its last 10
    iterations), ask_seconds_mean (median over seeds of each run's mean ask time over all its
    iterations), seconds_per_iteration (median over seeds of the mean ask + evaluation time
    per iteration).
    """
    rows = []
    for spec in config.methods:
        g = per_run[per_run["label"] == spec.label]
        present = g[g["status"] != "missing"]
        row: dict[str, Any] = {"label": spec.label, "method": spec.method, "runs": len(present),
                               "completed": int((present["status"] == "completed").sum())}
        col = lambda c: present[c].to_numpy(dtype=float) if c in present else np.full(len(present), np.nan)  # noqa: E731
        row["evaluations"] = float(np.median(col("evaluations"))) if len(present) else 0.0
        ff = col("feasible_fraction")
        row["feasible_fraction"] = float(np.nanmean(ff)) if np.isfinite(ff).any() else math.nan
        best = col("best_objective")
        row.update(best_median=_q_best(best, 0.5), best_q25=_q_best(best, 0.25), best_q75=_q_best(best, 0.75),
                   best_min=float(np.nanmin(best)) if np.isfinite(best).any() else math.nan,
                   runs_without_feasible=int((~np.isfinite(best)).sum()))
        if reference is not None:
            # a run without a feasible point has infinite regret (counts against the median)
            reg = np.where(np.isfinite(best), best - reference, np.inf)
            row["regret_median"] = float(np.median(reg)) if reg.size else math.nan
            row["relative_regret_median"] = row["regret_median"] / reference if reg.size else math.nan
            for tol in REACH_TOLERANCES:
                name = _tol_name(tol)
                e = col(f"evals_to_{name}")
                e = np.where(np.isnan(e), np.inf, e)
                row[f"evals_to_{name}_median"] = float(np.median(e)) if e.size else math.nan
                row[f"reached_{name}"] = int(np.isfinite(e).sum())
        for c in ("ask_seconds_end", "ask_seconds_mean", "seconds_per_iteration"):
            v = col(c)
            row[c] = _q(v, 0.5)
        rows.append(row)
    return pd.DataFrame(rows)


def convergence_frames(config: CompareConfig, out_dir: str | os.PathLike) -> dict[str, pd.DataFrame]:
    """``{label: long DataFrame (eval_index = evaluations so far, 1-based; seed;
    best_feasible_objective, inf before the first feasible point)}`` for ``plots.plot_convergence``."""
    frames = _run_frames(config, Path(out_dir))
    out: dict[str, pd.DataFrame] = {}
    for spec in config.methods:
        parts = []
        for seed in config.seeds:
            df = frames.get((spec.label, seed))
            if df is None:
                continue
            best = _best_so_far(df)
            # inf (not NaN) before the first feasible point: a seed without one still counts in the median
            parts.append(pd.DataFrame({"eval_index": df["eval_index"].to_numpy() + 1, "seed": seed,
                                       "best_feasible_objective": best}))
        if parts:
            out[spec.label] = pd.concat(parts, ignore_index=True)
    return out


# ============================================================================ outputs
def _fmt(v: Any, digits: int = 5, inf: str = "not reached") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, float) and math.isinf(v):
        return inf
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.{digits}g}"


def _fmt_s(v: float) -> str:
    if v is None or not math.isfinite(v):
        return "–"
    return f"{v:.3f}" if v < 10 else f"{v:.1f}"


def summary_markdown(config: CompareConfig, summary: pd.DataFrame, reference: float | None, note: str,
                     invocation: Mapping[str, Any] | None = None) -> str:
    """The Markdown report: settings, the per-method table, the notes."""
    p = config.problem
    res = "default resolution" if (p.n_span is None and p.n_time is None) else f"n_span {p.n_span}, n_time {p.n_time}"
    lines = [f"# Optimiser comparison `{config.name}`", "",
             f"{len(config.methods)} methods x {len(config.seeds)} seeds ({', '.join(map(str, config.seeds))}), "
             f"budget {config.budget} evaluations per run (initial design included), batch size "
             f"{config.batch_size}; problem: {p.space} box, m = {p.mass_g:g} g, Re_max = {p.re_max:g}, "
             f"{p.scheme} scheme, {res}, {p.dtype}.", ""]
    lines += [f"{note}.", ""] if not note.endswith(".") else [note, ""]
    head = ["method", "runs", "evals/run", "feasible", "best P* median [IQR] [W/g]", "best P* min [W/g]"]
    if reference is not None:
        head += ["regret median"] + [f"evals to {t * 100:g} %" for t in REACH_TOLERANCES]
    head += ["ask s (end)", "ask s (mean)", "s/iter"]
    lines += ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
    for _, r in summary.iterrows():
        label = r["label"] if r["label"] == r["method"] else f"{r['label']} ({r['method']})"
        runs = f"{int(r['completed'])}/{len(config.seeds)}" + ("" if r["runs"] == r["completed"] else
                                                               f" (+{int(r['runs'] - r['completed'])} unfinished)")
        best = (f"{_fmt(r['best_median'])} [{_fmt(r['best_q25'])}, {_fmt(r['best_q75'], inf='none')}]"
                if math.isfinite(r["best_median"]) else "no feasible point (median seed)")
        if r["runs_without_feasible"]:
            best += f" ({int(r['runs_without_feasible'])} of {int(r['runs'])} runs without a feasible point)"
        cells = [label, runs, _fmt(r["evaluations"]), f"{100 * r['feasible_fraction']:.1f} %"
                 if math.isfinite(r["feasible_fraction"]) else "–", best, _fmt(r["best_min"])]
        if reference is not None:
            rr = r["relative_regret_median"]
            cells.append("∞ (no feasible point)" if math.isinf(rr) else f"{100 * rr:.3g} %" if math.isfinite(rr)
                         else "–")
            for tol in REACH_TOLERANCES:
                name = _tol_name(tol)
                m, k = r[f"evals_to_{name}_median"], int(r[f"reached_{name}"])
                cells.append(f"{_fmt(m)} ({k}/{int(r['runs'])})")
        cells += [_fmt_s(r["ask_seconds_end"]), _fmt_s(r["ask_seconds_mean"]), _fmt_s(r["seconds_per_iteration"])]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Columns: *runs* completed runs of the seeds; *evals/run* median evaluations per run; *feasible* "
              "mean fraction of feasible samples; *best P\\** best feasible P* of a run, median and inter-quartile "
              "range over seeds (nearest rank, a run without a feasible point counting as worst, as in "
              "convergence.png), and the minimum over seeds."]
    if reference is not None:
        lines += [f"*regret* (best P* / P*_ref − 1), median over seeds, with P*_ref = {reference:.8g} W/g; "
                  "*evals to x %*: evaluations until the best feasible P* is within x % of P*_ref, median over seeds "
                  "(a seed that never got there counts as infinitely many; 'not reached': the median seed did not "
                  "get there), with the number of seeds that did in brackets."]
    lines += [f"*ask s (end)* median over seeds of the median proposal time of the last {END_ITERATIONS} "
              "iterations [s]; *ask s (mean)* mean proposal time over all iterations (initial design included), "
              "median over seeds [s]; *s/iter* mean wall time per iteration (ask + evaluations) [s]. Timings are "
              "wall-clock on the machine that ran the runs (noisy on shared cores)."]
    if invocation:
        lines += ["", f"Last invocation: {invocation.get('started')} – {invocation.get('finished')}, backend "
                      f"{invocation.get('backend')}, {invocation.get('seconds', 0):.1f} s wall, status "
                      f"{invocation.get('status')}, host {invocation.get('host')}."]
    return "\n".join(lines) + "\n"


def _jsonable(v: Any) -> Any:
    if isinstance(v, float):
        return None if math.isnan(v) else ("inf" if math.isinf(v) else v)
    if isinstance(v, (np.floating,)):
        return _jsonable(float(v))
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    return v


def _records(df: pd.DataFrame) -> list[dict[str, Any]]:
    return [_jsonable({k: (None if (v is pd.NA) else v) for k, v in r.items()}) for r in df.to_dict("records")]


def write_outputs(config: CompareConfig, out_dir: str | os.PathLike, per_run: pd.DataFrame, summary: pd.DataFrame,
                  reference: float | None, note: str, fsync: bool = True,
                  invocation: Mapping[str, Any] | None = None) -> dict[str, Path]:
    """Write summary.md/.csv, runs.csv, comparison.json and the figures; returns ``{name: path}``."""
    from matplotlib.ticker import MaxNLocator

    from .plots import plot_convergence, save_figure

    out = Path(out_dir)
    files: dict[str, Path] = {}

    def text(name: str, s: str) -> None:
        atomic_write_text(out / name, s, fsync=fsync)
        files[name] = out / name

    text("summary.md", summary_markdown(config, summary, reference, note, invocation))
    text("summary.csv", summary.to_csv(index=False))
    text("runs.csv", per_run.to_csv(index=False))
    doc = {"format": "wingbo-comparison", "format_version": 1, "config": config.to_dict(),
           "reference": {"p_star_ref": reference, "note": note}, "methods": _records(summary),
           "runs": _records(per_run), "invocation": _jsonable(dict(invocation or {})), "updated": _now(),
           "versions": package_versions()}
    old = out / "comparison.json"
    if old.is_file():
        try:
            doc["invocations"] = json.loads(old.read_text()).get("invocations", [])
        except (ValueError, OSError):
            doc["invocations"] = []
    else:
        doc["invocations"] = []
    if invocation:
        doc["invocations"].append(_jsonable({k: v for k, v in invocation.items() if k != "runs"}))
    text("comparison.json", json.dumps(doc, indent=2, allow_nan=False) + "\n")

    frames = {k: v for k, v in convergence_frames(config, out).items()
              if np.isfinite(v["best_feasible_objective"].to_numpy(dtype=float)).any()}
    if not frames:  # nothing feasible yet: no convergence curve to draw (plot_convergence needs one)
        for name in ("convergence.png", "convergence.svg"):
            (out / name).unlink(missing_ok=True)
    if _run_frames(config, out):
        if frames:
            title = f"Comparison '{config.name}': {len(config.seeds)} seeds, batch size {config.batch_size}"
            fig = plot_convergence(frames, reference=reference, title=title)
            for ax in fig.axes:  # evaluations are counts
                ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            for p in save_figure(fig, out / "convergence"):
                files[Path(p).name] = Path(p)
        fig = plot_feasible_fraction(per_run, [m.label for m in config.methods])
        for p in save_figure(fig, out / "feasible_fraction"):
            files[Path(p).name] = Path(p)
        fig = plot_time_per_iteration(config, out)
        if fig is not None:
            for p in save_figure(fig, out / "time_per_iteration"):
                files[Path(p).name] = Path(p)
    return files


# ------------------------------------------------------------------ figures of the report
def _style():
    import matplotlib

    from .plots import STYLE

    return matplotlib.rc_context(STYLE)


def _new_figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_feasible_fraction(per_run: pd.DataFrame, labels: Sequence[str]):
    """Fraction of feasible samples per method: bars = mean over seeds, dots = seeds (3.5 x 2.6 in)."""
    import matplotlib

    colors = matplotlib.colormaps["tab10"].colors
    with _style():
        fig = _new_figure(3.5, 0.9 + 0.32 * max(len(labels), 2))
        ax = fig.subplots()
        ticks = []
        for i, label in enumerate(labels):
            g = per_run[(per_run["label"] == label) & (per_run["status"] != "missing")]
            v = 100 * g["feasible_fraction"].to_numpy(dtype=float) if len(g) else np.array([])
            v = v[np.isfinite(v)]
            ticks.append(f"{label} ({v.mean():.1f} %)" if v.size else f"{label} (no runs)")
            if v.size:
                ax.barh(i, v.mean(), color=colors[i % len(colors)], alpha=0.45, height=0.6)
                jitter = np.linspace(-0.15, 0.15, v.size) if v.size > 1 else np.zeros(1)
                ax.plot(v, i + jitter, "o", ms=3, color=colors[i % len(colors)], mec="black", mew=0.3)
        ax.set_yticks(range(len(labels)), ticks)
        ax.invert_yaxis()
        ax.set_xlim(-2, 100)
        ax.set_xlabel("Feasible samples [% of evaluations]")
        ax.grid(axis="y", visible=False)
        ax.set_title("Bars: mean over seeds; dots: single seeds", fontsize=8)
    return fig


def plot_time_per_iteration(config: CompareConfig, out_dir: Path):
    """Proposal (ask) time per iteration vs evaluations: median over seeds per method, log scale."""
    import matplotlib
    from matplotlib.ticker import MaxNLocator

    frames = _run_frames(config, Path(out_dir))
    if not frames:
        return None
    colors = matplotlib.colormaps["tab10"].colors
    with _style():
        fig = _new_figure(3.5, 3.0)
        ax = fig.subplots()
        lo = math.inf
        for i, spec in enumerate(config.methods):
            series = []
            for seed in config.seeds:
                df = frames.get((spec.label, seed))
                if df is None:
                    continue
                it = df.groupby("iteration").agg(n=("eval_index", "max"), ask=("ask_seconds", "first"))
                series.append(pd.Series(it["ask"].to_numpy(dtype=float), index=it["n"].to_numpy() + 1))
            if not series:
                continue
            wide = pd.concat(series, axis=1).sort_index()
            med = wide.median(axis=1, skipna=True)
            y = np.maximum(med.to_numpy(dtype=float), 1e-5)
            lo = min(lo, float(np.nanmin(y)))
            ax.plot(med.index.to_numpy(), y, color=colors[i % len(colors)], label=spec.label, lw=1.1)
        ax.set_yscale("log")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("Evaluations")
        ax.set_ylabel("Proposal time per iteration [s]")
        ax.set_title("Ask time, median over seeds", fontsize=8.5)
        handles, labs = ax.get_legend_handles_labels()
        fig.legend(handles, labs, loc="outside lower center", ncol=min(len(handles), 3), frameon=False)
    return fig
