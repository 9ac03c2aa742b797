"""The surrogate benchmark: learning curves of every model, resumable cell by cell.

A *cell* is one (model, n_train, seed): fit the model on the first ``n_train`` designs of the
training dataset, predict the box test set and the near-boundary test set, and write
``OUT/cells/<model>-n<n>-s<seed>.json`` (atomically) with the metrics
(``wingbo.jobs.surrogate_benchmark.metrics``), the fit time, the prediction throughput, the
model's card and the cell's settings. A rerun skips every cell whose file exists, so a killed
benchmark resumes where it stopped; ``report.write_report`` turns the cell files into a
Markdown table and log-log figures.

Each model runs up to its ``max_n`` (or the config's ``max_n`` override); bigger sizes are
listed in the report as not run, with the reason. A model whose optional package is missing
(the SMT peers) is skipped with that reason.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import torch

from wingbo._util.atomic_files import atomic_write_text
from wingbo._util.provenance import package_versions, utc_now_iso
from wingbo._util.threads import torch_threads
from wingbo.errors import DatasetError
from wingbo.jobs.surrogate_benchmark.config import SurrogateBenchmarkConfig
from wingbo.jobs.surrogate_benchmark.metrics import hover_metrics
from wingbo.surrogates.data import HoverData, read_hover_data
from wingbo.surrogates.hover import HoverSurrogate, HoverTargets
from wingbo.surrogates.registry import SURROGATES, make_surrogate, unavailable_reason

__all__ = ["BenchmarkData", "load_benchmark_data", "run_benchmark", "run_cell", "cell_path", "model_path", "planned_cells",
           "CellPlan"]


@dataclass
class BenchmarkData:
    """The benchmark's data: the training rows (as many as the largest cell needs, with
    gradients when a model uses them), the box test set and the near-boundary test set."""

    train: HoverData
    test: HoverData
    boundary: HoverData | None


def load_benchmark_data(cfg: SurrogateBenchmarkConfig, n_train: int, gradients: bool) -> BenchmarkData:
    train = read_hover_data(cfg.train, n=n_train, gradients=gradients)
    test = read_hover_data(cfg.test)
    test = test.head(min(cfg.test_n, len(test)))
    boundary = None
    if cfg.boundary:
        pool = read_hover_data(cfg.boundary)
        near = torch.nonzero(pool.slack_lift.abs() <= cfg.band).squeeze(-1)[: cfg.boundary_n]
        if near.numel() == 0:
            raise DatasetError(f"{cfg.boundary}: no design with |slack_lift| <= {cfg.band}")
        boundary = pool.subset(near)
    if train.spec.identity() != test.spec.identity():
        raise DatasetError(f"{cfg.train} and {cfg.test} are of different problems (their HoverSpecs differ)")
    return BenchmarkData(train, test, boundary)


def cell_path(out: Path, model: str, n: int, seed: int) -> Path:
    return Path(out) / "cells" / f"{model}-n{n}-s{seed}.json"


@dataclass(frozen=True)
class CellPlan:
    """One planned cell: ``skip`` is None to run it, else why it is not run."""

    model: str
    n: int
    seed: int
    skip: str | None = None


def planned_cells(cfg: SurrogateBenchmarkConfig, n_available: int | None = None) -> list[CellPlan]:
    """Every (model, size, seed) of ``cfg``, with the reason where one is not run."""
    out = []
    for model in cfg.models:
        why = unavailable_reason(model)
        limit = cfg.limit(model)
        for n in cfg.sizes:
            for seed in cfg.seeds:
                skip = why
                if skip is None and limit is not None and n > limit:
                    skip = f"above its limit of {limit:,} designs on a 2-core machine (max_n)"
                if skip is None and n_available is not None and n > n_available:
                    skip = f"the training dataset has only {n_available} rows"
                out.append(CellPlan(model, n, seed, skip))
    return out


def _throughput(hs: HoverSurrogate, data: HoverData, repeats: int = 1) -> float:
    """Designs per second of ``hs.predict`` (no autograd) on ``data``."""
    with torch.no_grad():
        t = time.perf_counter()
        for _ in range(repeats):
            hs.predict(data.u)
        dt = time.perf_counter() - t
    return repeats * len(data) / dt if dt > 0 else float("inf")


def model_path(out: Path, model: str, n: int, seed: int) -> Path:
    return Path(out) / "models" / f"{model}-n{n}-s{seed}.pt"


def run_cell(cfg: SurrogateBenchmarkConfig, data: BenchmarkData, model: str, n: int, seed: int,
             out: Path | None = None) -> dict[str, Any]:
    """Fit ``model`` on the first ``n`` training designs with ``seed``, measure it, and (with
    ``out``) write the cell file (and, with ``cfg.save_models``, the fitted model to
    ``out/models/<model>-n<n>-s<seed>.pt``, a ``HoverSurrogate`` file). Returns the cell's record."""
    cls = SURROGATES[model]
    options = {**cfg.model_options(model), "seed": seed}
    surrogate = make_surrogate(model, **options)
    hs = HoverSurrogate(surrogate, data.train.spec, HoverTargets())
    train = data.train.head(n)
    t0 = time.perf_counter()
    with torch_threads(cfg.threads):
        hs.fit(train)
        fit_seconds = time.perf_counter() - t0
        with torch.no_grad():
            metrics = {"box": hover_metrics(hs.predict(data.test.u), data.test, hs.problem.mass_g)}
            if data.boundary is not None:
                metrics["boundary"] = hover_metrics(hs.predict(data.boundary.u), data.boundary, hs.problem.mass_g)
        rate = _throughput(hs, data.test)
    record = {"model": model, "n": n, "seed": seed, "status": "done", "fit_seconds": fit_seconds,
              "predict_designs_per_s": rate, "metrics": metrics, "options": options,
              "uses_gradients": cls.uses_gradients, "has_std": cls.has_std, "card": surrogate.card,
              "train": cfg.train, "test": cfg.test, "boundary": cfg.boundary, "band": cfg.band,
              "threads": torch.get_num_threads() if cfg.threads is None else cfg.threads,
              "finished": utc_now_iso(), "versions": package_versions(("wingbo", "torch", "botorch", "gpytorch",
                                                                        "smt", "numpy"))}
    if out is not None and cfg.save_models:
        mp = model_path(out, model, n, seed)
        mp.parent.mkdir(parents=True, exist_ok=True)
        hs.save(mp, metrics=metrics["box"])
    if out is not None:
        path = cell_path(out, model, n, seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(record, indent=1, default=str) + "\n")
    return record


def run_benchmark(cfg: SurrogateBenchmarkConfig, out: str | Path, progress: bool = True,
                  on_cell: Callable[[CellPlan, dict | None], None] | None = None) -> list[dict[str, Any]]:
    """Run every planned cell of ``cfg`` not yet in ``out`` (``out/cells/*.json``); returns
    the records of the cells run now. Writes ``out/benchmark.json`` (the config)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "benchmark.json", json.dumps({"config": cfg.to_dict(), "updated": utc_now_iso()},
                                                         indent=1) + "\n")
    from wingbo.surrogates.data import read_card_light

    n_available = int(read_card_light(cfg.train)["settings"]["n"])
    plan = planned_cells(cfg, n_available)
    todo = [c for c in plan if c.skip is None and not cell_path(out, c.model, c.n, c.seed).exists()]
    if not todo:
        return []
    need_n = max(c.n for c in todo)
    need_grad = any(SURROGATES[c.model].uses_gradients for c in todo)
    data = load_benchmark_data(cfg, need_n, need_grad)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(todo), unit="cell", desc="surrogate benchmark", dynamic_ncols=True, file=sys.stderr)
    records = []
    try:
        for c in todo:
            if bar is not None:
                bar.set_postfix_str(f"{c.model} n={c.n} seed={c.seed}")
            rec = run_cell(cfg, data, c.model, c.n, c.seed, out)
            records.append(rec)
            if on_cell is not None:
                on_cell(c, rec)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return records
