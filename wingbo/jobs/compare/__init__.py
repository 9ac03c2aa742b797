"""Optimiser comparisons: ``config`` (TOML), ``running`` (the runs, local or Ray), ``report``
(tables and figures from the records)."""

from wingbo.jobs.compare.config import CompareConfig, MethodSpec, check_methods, config_from_dict, load_config, run_dir_for
from wingbo.jobs.compare.report import (DEFAULT_REFERENCE_PATH, REACH_TOLERANCES, convergence_frames, load_reference,
                                        summarize, summarize_runs, write_outputs)
from wingbo.jobs.compare.running import ComparisonResult, run_comparison
from wingbo.jobs.compare.runs import run_one

__all__ = ["CompareConfig", "MethodSpec", "check_methods", "config_from_dict", "load_config", "run_dir_for",
           "DEFAULT_REFERENCE_PATH", "REACH_TOLERANCES", "convergence_frames", "load_reference", "summarize",
           "summarize_runs", "write_outputs", "ComparisonResult", "run_comparison", "run_one"]
