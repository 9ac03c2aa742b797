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

The grid machinery (backends, skip and resume, progress) is ``wingbo.jobs.grid``, shared with
the benchmark and the design studies. Modules: the configuration is ``wingbo.jobs.compare.config`` (TOML files, ``load_config``; see
``docs/compare.md``), the summaries, tables and figures ``wingbo.jobs.compare.report``; this module
runs the runs. ``wingbo.jobs.compare`` gathers the public names of all three.
"""

from __future__ import annotations

import os
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from wingbo._util.atomic_files import make_writable_dir
from wingbo._util.jsonio import write_json_atomic
from wingbo._util.provenance import utc_now_iso
from wingbo.errors import ConfigError
from wingbo.jobs.compare.config import CompareConfig, check_methods
from wingbo.jobs.compare.report import load_reference, summarize, summarize_runs, write_outputs
from wingbo.jobs.compare.runs import COMPARE_TARGET, run_one, run_state
from wingbo.jobs.grid.driver import check_execution, run_grid

__all__ = ["ComparisonResult", "run_comparison"]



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
    out = check_execution(out_dir, backend, address, workers, isolate)
    if log is None:
        log = (lambda s: print(s, file=sys.stderr, flush=True)) if progress else (lambda s: None)
    check_methods(config)
    make_writable_dir(out, ConfigError, "results folder")
    make_writable_dir(out / "runs", ConfigError, "results folder")
    write_json_atomic(out / "config.json", config.to_dict(), fsync=fsync)
    t0 = time.perf_counter()
    started = utc_now_iso()
    header = lambda n_done, n_todo: (  # noqa: E731
        f"wingbo compare: {len(config.runs)} runs ({len(config.methods)} methods x {len(config.seeds)} seeds, budget "
        f"{config.budget}) in {out}; {n_done} already complete, {n_todo} to run on the {backend} backend")
    status, done = run_grid(config, out, [(spec.label, seed) for spec, seed in config.runs],
                            lambda label, seed: run_state(config, label, seed, out), COMPARE_TARGET, run_one,
                            backend, address, workers, isolate, progress, fsync, log, header)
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
