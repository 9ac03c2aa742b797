"""Benchmarks: problems x methods x seeds x budget (``config``), run through the comparison's
machinery (``running``, ``runs``), reported as regret tables, data profiles and a leaderboard
(``report``, ``figures``). See ``docs/benchmark.md``."""

from wingbo.jobs.benchmark.config import (DEFAULT_METHODS, DEFAULT_PROBLEMS, BenchmarkConfig,
                                          benchmark_config_from_dict, check_benchmark, load_benchmark_config, run_key)
from wingbo.jobs.benchmark.report import (data_profile, evals_to, leaderboard, regret_at, regret_curve,
                                          summarize_benchmark_runs, summarize_problems, write_benchmark_outputs)
from wingbo.jobs.benchmark.running import BenchmarkResult, benchmark_report, run_benchmark
from wingbo.jobs.benchmark.runs import run_one

__all__ = ["DEFAULT_METHODS", "DEFAULT_PROBLEMS", "BenchmarkConfig", "benchmark_config_from_dict", "check_benchmark",
           "load_benchmark_config", "run_key", "data_profile", "evals_to", "leaderboard", "regret_at", "regret_curve",
           "summarize_benchmark_runs", "summarize_problems", "write_benchmark_outputs", "BenchmarkResult",
           "benchmark_report", "run_benchmark", "run_one"]
