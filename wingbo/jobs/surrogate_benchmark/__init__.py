"""The surrogate benchmark (``wingbo surrogates benchmark``): learning curves of every
registered surrogate (and the SMT peers) on wingbo datasets, resumable per cell, with a
Markdown report and log-log figures; and surrogate-based design (``design``): optimise a
trained surrogate, verify and polish on the true model. See docs/surrogates.md."""

from wingbo.jobs.surrogate_benchmark.config import BENCHMARK_OPTIONS, DEFAULT_MODELS, SIZES, SurrogateBenchmarkConfig
from wingbo.jobs.surrogate_benchmark.job import (BenchmarkData, CellPlan, cell_path, load_benchmark_data, model_path,
                                                 planned_cells, run_benchmark, run_cell)
from wingbo.jobs.surrogate_benchmark.metrics import hover_metrics, relative_errors
from wingbo.jobs.surrogate_benchmark.report import collect, markdown_report, plot_learning_curves, write_report

__all__ = ["BENCHMARK_OPTIONS", "DEFAULT_MODELS", "SIZES", "SurrogateBenchmarkConfig", "BenchmarkData", "CellPlan",
           "cell_path", "model_path", "load_benchmark_data", "planned_cells", "run_benchmark", "run_cell", "hover_metrics",
           "relative_errors", "collect", "markdown_report", "plot_learning_curves", "write_report"]
