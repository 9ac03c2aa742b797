"""A grid of runs: one run directory per (label, seed) point, run on local worker processes or
on Ray, skipped when finished and resumed when not, with a progress line per point. The
machinery of ``wingbo compare``, ``wingbo benchmark`` and ``wingbo study``.

Modules: ``config`` (the shared config pieces: ``MethodSpec``, seeds, ``run_dir_for``),
``runs`` (one run: its state, ``execute_run``, result dicts), ``driver`` (``run_grid``,
``check_execution``), ``workers`` (the local backend), ``on_ray`` (the Ray backend).
"""

from wingbo.jobs.grid.config import (TOML_NULL, MethodSpec, check_run_grid, config_error, methods_from_doc,
                                     options_from_doc, run_dir_for, seeds_from_doc)
from wingbo.jobs.grid.driver import check_execution, run_grid, run_in_process
from wingbo.jobs.grid.runs import execute_run, failed_result, progress_line, skipped_result, stored_run_state

__all__ = ["TOML_NULL", "MethodSpec", "check_run_grid", "config_error", "methods_from_doc", "options_from_doc",
           "run_dir_for", "seeds_from_doc", "check_execution", "run_grid", "run_in_process", "execute_run",
           "failed_result", "progress_line", "skipped_result", "stored_run_state"]
