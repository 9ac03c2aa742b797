"""``make_dataset``: generate or resume a dataset (``wingbo dataset``): orchestration,
progress, resume and the two backends.

``make_dataset(DatasetConfig(n=...), out_dir)`` samples ``n`` designs of the problem's box
(or a sub-box), evaluates them in chunks (``compute.compute_chunk``) and writes one Parquet
part per chunk beside a dataset card (``store``). Row ``i`` is design ``i`` of one fixed
sequence (``sampling``), so the rows are the same whatever the backend, the number of
workers or the order in which chunks finish.

Resume. A rerun with the same settings skips the chunks whose part exists and is valid
(``store.part_problem``: format, chunk index, rows and settings hash in the part's metadata)
and computes the rest; a rerun with different settings, or into a dataset of another format
version, is refused (``DatasetError``).

Backends: ``"local"`` (this process; Ray is not imported) and ``"ray"`` (one task per chunk,
at most ``workers`` in flight, on ``wingbo.parallel.pool.run_bounded``; see ``docs/datasets.md``).
"""

from __future__ import annotations

import os
import socket
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import torch

from wingbo._util.atomic_files import make_writable_dir
from wingbo._util.pause import PausePoint
from wingbo._util.threads import torch_threads
from wingbo.records.lock import folder_lock
from wingbo.records.quarantine import move_to_quarantine, quarantine_folder
from wingbo.errors import ConfigError, DatasetError, EvaluationError
from wingbo.jobs.dataset.compute import compute_chunk
from wingbo.jobs.dataset.config import DatasetConfig
from wingbo.jobs.dataset.store import (CARD_NAME, build_card, check_format, diff_settings, part_name, part_problem,
                                       read_card, remove_temporary_files, write_card, write_part)
from wingbo._util.provenance import utc_now_iso

__all__ = ["DatasetSummary", "make_dataset"]


@dataclass(frozen=True)
class DatasetSummary:
    """What ``make_dataset`` did: rows in the dataset, chunks computed now and skipped
    (already on disk), wall time of this call and its rate (rows computed / seconds), and the
    CPU time spent computing chunks (this process for the local backend; the sum over the
    tasks on Ray), which, unlike the wall time, hardly moves with the load of a shared machine."""

    out_dir: Path
    rows: int
    chunks_computed: int
    chunks_skipped: int
    seconds: float
    rate: float
    backend: str
    cpu_seconds: float = 0.0


ChunkCallback = Callable[[int, int], None]
_Finished = Callable[[int, int, float], None]


def _resolve_device(name: str) -> torch.device:
    from wingbo._util.devices import resolve_device

    return resolve_device(name)


def _chunk_is_valid(config: DatasetConfig, out: Path, k: int) -> bool:
    path = out / part_name(k)
    return path.exists() and part_problem(path, k, config.settings_hash(), *config.chunk_range(k)) is None


def make_dataset(config: DatasetConfig, out_dir: str | os.PathLike, backend: str = "local",
                 address: str | None = None, workers: int | None = None, progress: bool = True,
                 threads: int | None = 1, on_chunk: ChunkCallback | None = None) -> DatasetSummary:
    """Generate (or resume) the dataset of ``config`` in ``out_dir``.

    Args:
        config: the settings (rows are a function of them alone).
        out_dir: the dataset folder (created; must be empty, or a dataset with the same settings).
        backend: ``"local"`` (this process) or ``"ray"``.
        address: Ray cluster address (``ray.init(address=...)``); None starts a local cluster
            with ``workers`` CPUs (or reuses one already initialised in this process).
        workers: Ray only: tasks in flight at a time (default: the cluster's CPUs).
        progress: show a tqdm bar (designs/s and ETA) on stderr.
        threads: local only: torch intra-op threads while computing (default 1; None leaves
            torch's setting). One thread is the robust choice: on a machine whose cores are
            shared, torch's intra-op threads slowed the evaluator ~10x (measured); use the Ray
            backend with several workers to use several cores. Ray tasks use 1 thread each.
            Values do not depend on it.
        on_chunk: called in the driver as ``on_chunk(chunk_index, rows)`` after each part is
            on disk (a hook for tests and monitors; an exception stops the run, like a kill).

    Returns a ``DatasetSummary``. Raises ``ConfigError`` for bad arguments, ``DeviceError``
    for an unusable device, ``DatasetError`` for a folder with other settings or in another
    format, ``DependencyError`` for a missing Ray, ``EvaluationError`` for a failed Ray task.
    """
    if backend not in ("local", "ray"):
        raise ConfigError(f"unknown backend {backend!r}; use 'local' or 'ray'")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if threads is not None and threads < 1:
        raise ConfigError(f"--threads must be >= 1, got {threads}")
    device = _resolve_device(config.problem.device)
    identity = config.identity()
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out}: exists and is not a folder")
    make_writable_dir(out, DatasetError, "dataset folder")

    _check_folder(out, identity)  # a folder that is refused is left as it is (not even a lock file)
    # one writer at a time: a second command on the same folder is refused (the lock of run directories)
    with folder_lock(out, "dataset folder", DatasetError, DatasetError):
        return _make_locked(config, out, identity, device, backend, address, workers, progress, threads, on_chunk)


def _check_folder(out: Path, identity: dict) -> tuple[list[dict], str]:
    """``DatasetError`` unless ``out`` is empty or holds this dataset (same settings and format);
    returns the card's runs and creation time (none and now for a new dataset). Reads only."""
    runs: list[dict] = []
    created = utc_now_iso()
    if (out / CARD_NAME).exists():
        old = read_card(out)
        check_format(old, out)
        diffs = diff_settings(old.get("settings", {}), identity)
        if diffs:
            raise DatasetError(f"{out} holds a dataset with other settings ({'; '.join(diffs)}); "
                               "use another --out folder, or delete this one to start again")
        runs, created = list(old.get("runs", [])), old.get("created", created)
    else:
        foreign = [p.name for p in out.iterdir() if not p.name.startswith(".")]
        if foreign:
            raise DatasetError(f"{out}: the folder is not empty and holds no {CARD_NAME} "
                               f"(found {', '.join(sorted(foreign)[:3])}{', ...' if len(foreign) > 3 else ''}); "
                               "give an empty or new folder")
    return runs, created


def _make_locked(config: DatasetConfig, out: Path, identity: dict, device: torch.device, backend: str,
                 address: str | None, workers: int | None, progress: bool, threads: int | None,
                 on_chunk: ChunkCallback | None) -> DatasetSummary:
    runs, created = _check_folder(out, identity)  # again under the lock: the folder may have changed
    remove_temporary_files(out)
    todo = [k for k in range(config.n_chunks) if not _chunk_is_valid(config, out, k)]
    stale = [out / part_name(k) for k in todo if (out / part_name(k)).exists()]
    if stale:  # a damaged or foreign part is recomputed; the file itself is kept aside, never overwritten
        folder = quarantine_folder(out)
        for p in stale:
            move_to_quarantine(out, p, folder)
        warnings.warn(f"{out}: moved {', '.join(p.name for p in stale)} (not a valid part of this dataset) to "
                      f"{folder}; recomputing", RuntimeWarning, stacklevel=3)
    done_rows = config.n - sum(config.chunk_range(k)[1] - config.chunk_range(k)[0] for k in todo)
    write_card(out, build_card(config, "running", done_rows, runs, created))

    started, t0 = utc_now_iso(), time.perf_counter()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=config.n, initial=done_rows, unit="design", unit_scale=True, smoothing=0.05,
                   desc=f"dataset {out.name}", dynamic_ncols=True, file=sys.stderr)
    rows_now = 0
    cpu_seconds = 0.0
    pause = PausePoint(out.name)  # the documented test hook (wingbo._util.pause): counts written chunks

    def finished(k: int, rows: int, cpu: float) -> None:
        nonlocal rows_now, cpu_seconds
        rows_now += rows
        cpu_seconds += cpu
        if bar is not None:
            bar.update(rows)
        if on_chunk is not None:
            on_chunk(k, rows)
        pause.step(1)

    status = "incomplete"
    try:
        if todo:
            if backend == "local":
                _run_local(config, out, todo, device, threads, finished)
            else:
                workers = _run_ray(config, out, todo, address, workers, finished)
        status = "complete"
    finally:
        if bar is not None:
            bar.close()
        seconds = time.perf_counter() - t0
        if rows_now:
            runs.append({"started": started, "backend": backend, "workers": workers if backend == "ray" else None,
                         "threads": 1 if backend == "ray" else (threads or torch.get_num_threads()),
                         "device": str(device), "host": socket.gethostname(), "rows_computed": rows_now,
                         "seconds": round(seconds, 3), "rate": rows_now / seconds if seconds > 0 else 0.0,
                         "cpu_seconds": round(cpu_seconds, 3), "status": status})
        on_disk = done_rows + rows_now
        write_card(out, build_card(config, status if on_disk == config.n else "incomplete", on_disk, runs, created))
    return DatasetSummary(out, config.n, len(todo), config.n_chunks - len(todo), seconds,
                          rows_now / seconds if seconds > 0 else 0.0, backend, cpu_seconds)


def _run_local(config: DatasetConfig, out: Path, todo: Sequence[int], device: torch.device,
               threads: int | None, finished: _Finished) -> None:
    with torch_threads(threads):
        problem = config.build_problem(str(device))
        for k in todo:
            t, c = time.perf_counter(), time.process_time()
            table = compute_chunk(config, k, problem)
            write_part(config, out, k, table, time.perf_counter() - t, str(device))
            finished(k, table.num_rows, time.process_time() - c)
            del table


# ------------------------------------------------------------------ Ray
_WORKER_PROBLEMS: dict[tuple[str, str], Any] = {}


def _ray_chunk_task(config: DatasetConfig, k: int, out_dir: str) -> tuple[int, int, str, float, float]:
    """One Ray task: evaluate chunk ``k`` with one thread and write its part (atomically).
    Returns (chunk, rows, host, seconds, cpu seconds)."""
    from wingbo._util.malloc_tuning import tune_malloc

    tune_malloc()  # as the wingbo command does
    torch.set_num_threads(1)
    t, c = time.perf_counter(), time.process_time()
    device = "cuda" if config.problem.device.startswith("cuda") else "cpu"  # Ray sets CUDA_VISIBLE_DEVICES
    key = (config.settings_hash(), device)
    if key not in _WORKER_PROBLEMS:
        _WORKER_PROBLEMS.clear()
        _WORKER_PROBLEMS[key] = config.build_problem(device)
    table = compute_chunk(config, k, _WORKER_PROBLEMS[key])
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    write_part(config, out_dir, k, table, time.perf_counter() - t, device)
    return k, table.num_rows, socket.gethostname(), time.perf_counter() - t, time.process_time() - c


def _run_ray(config: DatasetConfig, out: Path, todo: Sequence[int], address: str | None,
             workers: int | None, finished: _Finished) -> int:
    from wingbo.parallel.pool import cluster_cpus, describe_error, run_bounded
    from wingbo.parallel.ray import init_ray

    ray, started_here = init_ray(address, workers)
    try:
        in_flight_max = workers or cluster_cpus(ray)
        options: dict[str, Any] = {"num_cpus": 1, "max_retries": 2}
        if config.problem.device.startswith("cuda"):
            options["num_gpus"] = 1
        out_abs = str(out.resolve())

        def on_result(k: int, value: tuple[int, int, str, float, float]) -> None:
            _, rows, host, _secs, cpu = value
            part = out / part_name(k)
            if not part.exists():
                raise EvaluationError(
                    f"chunk {k} was written by a worker on {host} but {part} is not visible here: on a "
                    "multi-node cluster the --out folder must be on storage shared by all nodes")
            finished(k, rows, cpu)

        def on_error(k: int, exc: BaseException) -> None:
            raise EvaluationError(f"chunk {k} failed on the Ray cluster: {describe_error(exc)}")

        # parts are atomic: a task cancelled on an early stop leaves at most a temporary file
        run_bounded(ray, _ray_chunk_task, todo, in_flight_max, on_result, on_error,
                    args=lambda k: (config, k, out_abs), options=options)
        return in_flight_max
    finally:
        if started_here:
            ray.shutdown()
