"""What every design study shares: its points on the grid of runs, the point files, the driver.

A study is a set of points (labels), each computed by one call of the study's ``run_point``
into its own run directory ``OUT/runs/<label>-seed<k>/`` (``wingbo.jobs.grid``), which ends by
writing ``point.json`` (atomically) with the point's results and the settings it was computed
with. A point whose ``point.json`` holds the same settings is finished: a rerun skips it; any
other point runs again, and the optimiser runs inside it resume exactly from their records.
The study's ``prepare`` runs once in the driver before the points (e.g. the nominal optimum,
into ``OUT/optimum.json``); its ``report`` writes ``OUT/report.md`` and the figures from the
point files alone (``--report-only``).

Layout of ``OUT``::

    OUT/config.json                 the study's settings (last call)
    OUT/runs/<label>-seed<k>/       one directory per point: point.json (+ optimiser runs)
    OUT/report.md, OUT/*.csv        the report and its tables
    OUT/*.png, OUT/*.svg            the figures
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from wingbo._util.atomic_files import make_writable_dir
from wingbo._util.jsonio import jsonable, write_json_atomic
from wingbo._util.provenance import package_versions, utc_now_iso
from wingbo._util.threads import torch_threads
from wingbo.errors import ConfigError
from wingbo.jobs.grid.config import run_dir_for
from wingbo.jobs.grid.driver import check_execution, run_grid

__all__ = ["POINT_FILE", "STUDY_TARGET", "Study", "StudyResult", "read_point", "point_state", "run_task",
           "run_study", "study_report", "single_threaded", "read_points", "require_salib"]

POINT_FILE = "point.json"
#: what a worker process or Ray task runs for a point (``wingbo.jobs.grid``)
STUDY_TARGET = "wingbo.jobs.studies.base:run_task"


class Study:
    """One study: a subclass names its config class and defines the points and the report.

    ``config_cls`` is a frozen dataclass with ``to_dict()`` / ``from_dict(doc, source)``; its
    ``seed`` field is every point's seed.
    """

    name: str = ""
    config_cls: type = object

    def points(self, config: Any) -> list[str]:
        """The labels of the points, in report order."""
        raise NotImplementedError

    def point_config(self, config: Any, label: str, out: Path) -> dict[str, Any]:
        """The settings a point's result depends on (stored in its ``point.json``; ``out``: the
        study's folder, where ``prepare`` left what the points start from)."""
        raise NotImplementedError

    def prepare(self, config: Any, out: Path, log: Callable[[str], None]) -> None:
        """Work done once in the driver before the points (default: none)."""

    def run_point(self, config: Any, label: str, point_dir: Path, out: Path, *, progress: bool, fsync: bool,
                  callback: Callable | None) -> dict[str, Any]:
        """Compute the point ``label`` (its files under ``point_dir``); returns its results (JSON values)."""
        raise NotImplementedError

    def report(self, config: Any, out: Path, points: Mapping[str, dict[str, Any]]) -> dict[str, Path]:
        """Write ``OUT/report.md``, tables and figures from the finished points; returns the files."""
        raise NotImplementedError


def require_salib():
    """The SALib package, or ``ConfigError`` naming the extra that installs it."""
    try:
        import SALib  # noqa: F401
    except ImportError:
        raise ConfigError("this study needs the SALib package; pip install 'wingbo[studies]' "
                          "(from a checkout: pip install -e \".[studies]\")") from None
    return SALib


@contextlib.contextmanager
def single_threaded(threads: int | None):
    """torch and BLAS limited to ``threads`` while a point runs (None: left alone): the floats of
    a point do not depend on the machine's core count or the backend."""
    with contextlib.ExitStack() as stack:
        if threads is not None:
            stack.enter_context(torch_threads(threads))
            from threadpoolctl import threadpool_limits  # a dependency of botorch

            stack.enter_context(threadpool_limits(limits=threads))
        yield


def studies() -> dict[str, Study]:
    from wingbo.jobs.studies.registry import STUDIES

    return STUDIES


def read_point(point_dir: Path) -> dict[str, Any] | None:
    """The ``point.json`` of a point directory (None when missing or unreadable)."""
    try:
        return json.loads((Path(point_dir) / POINT_FILE).read_text())
    except (OSError, ValueError):
        return None


def point_state(study: Study, config: Any, label: str, out: Path) -> str:
    """``completed`` (a ``point.json`` with this point's settings) or ``missing``."""
    doc = read_point(run_dir_for(out, label, config.seed))
    same = doc is not None and doc.get("config") == jsonable(study.point_config(config, label, out))
    return "completed" if same else "missing"


def read_points(study: Study, config: Any, out: Path) -> dict[str, dict[str, Any]]:
    """The finished points' results, by label (points not finished are left out)."""
    out_pts = {}
    for label in study.points(config):
        if point_state(study, config, label, out) == "completed":
            out_pts[label] = read_point(run_dir_for(out, label, config.seed))["result"]
    return out_pts


def run_one(config: Any, label: str, seed: int, out_dir: str | os.PathLike, progress: bool = False,
            fsync: bool = True, callback: Callable | None = None, threads: int | None = 1) -> dict[str, Any]:
    """Run or skip one point of a study (``config`` carries its study name as ``study``)."""
    study = studies()[config.study]
    out = Path(out_dir)
    point_dir = run_dir_for(out, label, seed)
    base = {"label": label, "seed": int(seed), "run_dir": str(point_dir), "host": socket.gethostname()}
    if point_state(study, config, label, out) == "completed":
        return {**base, "action": "skipped", "status": "completed", "seconds": 0.0}
    t0, c0 = time.perf_counter(), time.process_time()
    point_dir.mkdir(parents=True, exist_ok=True)
    with single_threaded(threads):
        result = study.run_point(config, label, point_dir, out, progress=progress, fsync=fsync, callback=callback)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    write_json_atomic(point_dir / POINT_FILE, {"study": study.name, "label": label, "seed": int(seed),
                                               "config": study.point_config(config, label, out),
                                               "result": result, "seconds": round(seconds, 3),
                                               "cpu_seconds": round(cpu, 3),
                                               "finished": utc_now_iso(), "host": socket.gethostname()},
                      fsync=fsync)
    return {**base, "action": "started", "status": "completed", "n_evaluations": result.get("n_evaluations"),
            "n_new": result.get("n_evaluations", 0), "best_objective": result.get("objective", float("nan")),
            "seconds": seconds}


def run_task(config_doc: Mapping[str, Any], label: str, seed: int, out_dir: str | os.PathLike,
             **kw: Any) -> dict[str, Any]:
    """``run_one`` of the study config ``config_doc`` (its ``to_dict()``): the target of the
    worker processes and Ray tasks (``STUDY_TARGET``)."""
    study = studies()[config_doc["study"]]
    return run_one(study.config_cls.from_dict(config_doc), label, seed, out_dir, **kw)



@dataclass
class StudyResult:
    """What ``run_study`` did: ``runs`` (one dict per point of this call), ``points`` (every
    finished point's results), the written ``files``, ``status`` (``completed``, ``incomplete``
    when a point failed or is missing, ``interrupted``) and the wall ``seconds``."""

    out_dir: Path
    config: Any
    runs: list[dict[str, Any]]
    points: dict[str, dict[str, Any]]
    files: dict[str, Path]
    status: str
    seconds: float

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.runs if r.get("action") == "failed"]


def run_study(config: Any, out_dir: str | os.PathLike, backend: str = "local", address: str | None = None,
              workers: int | None = None, progress: bool = True, fsync: bool = True,
              log: Callable[[str], None] | None = None, isolate: bool = True) -> StudyResult:
    """Run (or resume) every point of the study ``config`` into ``out_dir``, then write its report.

    backend, address, workers, isolate: as ``wingbo.jobs.compare.run_comparison`` (local
    worker processes, one thread each; or Ray, one task per point). Rerunning the same call
    skips the finished points and resumes the others.
    """
    study = studies()[config.study]
    out = check_execution(out_dir, backend, address, workers, isolate)
    if log is None:
        log = (lambda s: print(s, file=sys.stderr, flush=True)) if progress else (lambda s: None)
    make_writable_dir(out, ConfigError, "results folder")
    make_writable_dir(out / "runs", ConfigError, "results folder")
    write_json_atomic(out / "config.json", config.to_dict(), fsync=fsync)
    t0, started = time.perf_counter(), utc_now_iso()
    with single_threaded(1 if isolate or backend == "ray" else None):
        study.prepare(config, out, log)
    labels = study.points(config)
    header = lambda n_done, n_todo: (  # noqa: E731
        f"wingbo study {study.name}: {len(labels)} points in {out}; {n_done} already complete, {n_todo} to run "
        f"on the {backend} backend")
    status, done = run_grid(config, out, [(label, config.seed) for label in labels],
                            lambda label, seed: point_state(study, config, label, out), STUDY_TARGET, run_one,
                            backend, address, workers, isolate, progress, fsync, log, header,
                            visible=lambda d: (d / POINT_FILE).is_file())
    points = read_points(study, config, out)
    if status == "completed" and len(points) < len(labels):
        status = "incomplete"
    seconds = time.perf_counter() - t0
    files = study.report(config, out, points) if points else {}
    write_json_atomic(out / "study.json", {"study": study.name, "config": config.to_dict(), "status": status,
                                           "started": started, "finished": utc_now_iso(),
                                           "seconds": round(seconds, 3), "backend": backend,
                                           "workers": workers or 1, "host": socket.gethostname(),
                                           "versions": package_versions(), "runs": jsonable(done)}, fsync=fsync)
    log(f"wingbo study {study.name}: {status} in {seconds:.1f} s; report in {out / 'report.md'}")
    return StudyResult(out, config, done, points, files, status, seconds)


def study_report(config: Any, out_dir: str | os.PathLike) -> dict[str, Path]:
    """Rewrite the report of ``out_dir`` from its point files (runs nothing)."""
    study = studies()[config.study]
    out = Path(out_dir)
    points = read_points(study, config, out)
    if not points:
        raise ConfigError(f"{out}: no finished point of the {study.name} study (nothing to report)")
    return study.report(config, out, points)
