"""Run records: an append-only parquet journal with a declared schema (one row per evaluation).

``schema`` (the declared columns), ``recorder`` (writing a run directory), ``reader``
(``read_run`` and friends), ``summaries`` (best feasible row, best-so-far, one line per run).
See ``docs/records_and_runner.md`` for the layout of a run directory and the full schema.
"""

from wingbo.records.reader import (CHECKPOINT_FILE, PARTS_DIR, RUN_FILE, SCHEMA_FILE, is_part_name, is_run_dir,
                                   outcome_from_frame, part_files, read_metadata, read_run, read_schema, repair_hint,
                                   run_identity)
from wingbo.records.quarantine import QUARANTINE_DIR
from wingbo.records.repair import RepairReport, repair_run
from wingbo.records.recorder import RunRecorder
from wingbo.records.schema import SCHEMA_VERSION, Column, RecordSchema
from wingbo.records.summaries import (best_feasible_row, best_so_far, feasible_mask, front_hypervolume, objective_matrix,
                                      summarize_run)

__all__ = ["CHECKPOINT_FILE", "PARTS_DIR", "RUN_FILE", "SCHEMA_FILE", "SCHEMA_VERSION", "Column", "RecordSchema",
           "RunRecorder", "best_feasible_row", "best_so_far", "feasible_mask", "is_run_dir", "outcome_from_frame",
           "part_files", "read_metadata", "read_run", "read_schema", "summarize_run", "repair_hint",
           "repair_run", "RepairReport", "QUARANTINE_DIR", "is_part_name", "run_identity", "front_hypervolume",
           "objective_matrix"]
