"""Records: declared schema, validation, round trip, crash safety, compaction."""

from __future__ import annotations

import datetime as dt
import math
import os

import numpy as np
import pandas as pd
import pytest
import torch

import wingbo
from wingbo.problems.base import FunctionProblem, Outcome
from wingbo._util.provenance import package_versions
from wingbo.errors import RecordsError, RecordValidationError
from wingbo.records import PARTS_DIR, RecordSchema, RunRecorder, outcome_from_frame, read_run, read_schema


def _fn(x):
    return x.pow(2).sum(-1), (1.0 - x.sum(-1)).unsqueeze(-1)


@pytest.fixture
def problem():
    return FunctionProblem(_fn, lower=[-1, -1], upper=[1, 1], constraint_names=["budget"],
                           variable_names=["a_mm", "b_deg"], name="toy")


def _recorder(tmp_path, problem, **kw):
    schema = RecordSchema.for_problem(problem, **kw)
    return RunRecorder(tmp_path / "run", schema, run_id="r1", method="toy", seed=3, fsync=False)


def _good_row(rec: RunRecorder, i: int = 0) -> dict[str, list]:
    now = dt.datetime.now(dt.timezone.utc)
    row = {"run_id": "r1", "method": "toy", "seed": 3, "eval_index": i, "iteration": i, "batch_position": 0,
           "batch_size": 1, "phase": "", "a_mm": 0.1, "b_deg": -0.2, "u0": 0.55, "u1": 0.4, "objective": 0.05,
           "penalized_objective": math.nan, "slack_budget": 1.1, "feasible": True, "failed": False, "message": "",
           "eval_seconds": 0.01, "ask_seconds": 0.0, "timestamp": now, "ask_info": "{}"}
    return {k: [v] for k, v in row.items()}


def test_schema_declares_generic_design_and_unit_columns(problem):
    s = RecordSchema.for_problem(problem)
    for name in ("run_id", "method", "seed", "eval_index", "iteration", "batch_position", "a_mm", "b_deg", "u0",
                 "u1", "objective", "penalized_objective", "slack_budget", "feasible", "failed", "message",
                 "eval_seconds", "ask_seconds", "timestamp"):
        assert name in s
    assert s["u0"].lower == 0.0 and s["u0"].upper == 1.0
    assert s.role("design") == ("a_mm", "b_deg")
    assert RecordSchema.from_json(s.to_json()) == s


def test_round_trip_from_outcome(tmp_path, problem):
    rec = _recorder(tmp_path, problem)
    u = torch.tensor([[0.25, 0.75], [0.5, 0.5]], dtype=torch.float64)
    out = problem.evaluate(u)
    rows = rec.record(u, out, problem, eval_index=[0, 1], iteration=0, batch_position=[0, 1], batch_size=2,
                      ask_seconds=0.5, eval_seconds=0.25, ask_info={"phase": "init"})
    df = read_run(rec.run_dir)
    assert len(df) == 2 and list(df["eval_index"]) == [0, 1]
    assert df["phase"].tolist() == ["init", "init"]
    np.testing.assert_array_equal(df[["u0", "u1"]].to_numpy(), u.numpy())
    np.testing.assert_allclose(df["a_mm"], [-0.5, 0.0])
    np.testing.assert_array_equal(df["objective"].to_numpy(), out.objective.numpy())
    assert df["feasible"].dtype == bool and df["seed"].dtype == np.int64
    assert str(df["timestamp"].dtype).startswith("datetime64")
    pd.testing.assert_frame_equal(rec.schema.to_pandas(rows), df)
    back = outcome_from_frame(df, rec.schema)
    assert torch.equal(back.objective, out.objective) and torch.equal(back.slacks, out.slacks)
    assert back.penalized is None and torch.equal(back.failed, out.failed)
    # the package exports the reader
    assert wingbo.read_run is read_run


@pytest.mark.parametrize("column, value, words", [
    ("objective", "fast", ["objective", "expected a number", "row 0"]),
    ("u1", 1.5, ["u1", "<= 1"]),
    ("u0", math.nan, ["u0", "NaN"]),
    ("eval_index", -1, ["eval_index", ">= 0"]),
    ("seed", 2.5, ["seed", "integer"]),
    ("failed", "no", ["failed", "bool"]),
    ("run_id", None, ["run_id", "missing value"]),
    ("timestamp", dt.datetime(2020, 1, 1), ["timestamp", "timezone"]),
])
def test_validation_rejects_a_bad_row(tmp_path, problem, column, value, words):
    rec = _recorder(tmp_path, problem)
    row = _good_row(rec)
    row[column] = [value]
    with pytest.raises(RecordValidationError) as err:
        rec.append(row)
    for w in words:
        assert w in str(err.value)
    assert rec.part_files() == []  # nothing written


def test_validation_structure_errors(tmp_path, problem):
    rec = _recorder(tmp_path, problem)
    row = _good_row(rec)
    with pytest.raises(RecordValidationError, match="unknown column"):
        rec.append({**row, "colour": ["red"]})
    with pytest.raises(RecordValidationError, match="missing column"):
        rec.append({k: v for k, v in row.items() if k != "objective"})
    with pytest.raises(RecordValidationError, match="failed row cannot be feasible"):
        rec.append({**row, "failed": [True]})
    with pytest.raises(RecordValidationError, match="different lengths"):
        rec.append({**row, "objective": [1.0, 2.0]})
    rec.append(row)
    assert len(read_run(rec.run_dir)) == 1


def test_partial_temporary_files_are_ignored_and_cleaned(tmp_path, problem):
    rec = _recorder(tmp_path, problem)
    rec.append(_good_row(rec, 0))
    parts = rec.run_dir / PARTS_DIR
    # a killed writer leaves a hidden, truncated temporary file behind
    good = next(parts.glob("*.parquet")).read_bytes()
    (parts / ".00000001-00000001.parquet.999-deadbeef.tmp").write_bytes(good[: len(good) // 2])
    (parts / ".00000002-00000002.parquet").write_bytes(b"PAR1 garbage")
    df = read_run(rec.run_dir)
    assert df["eval_index"].tolist() == [0]
    RunRecorder(rec.run_dir, rec.schema, run_id="r1", method="toy", seed=3, fsync=False)  # reopen cleans up
    assert not list(parts.glob(".*.tmp"))


def test_crash_during_write_leaves_no_part(tmp_path, problem, monkeypatch):
    rec = _recorder(tmp_path, problem)
    rec.append(_good_row(rec, 0))

    def boom(*a, **k):
        raise OSError("disk on fire")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        rec.append(_good_row(rec, 1))
    monkeypatch.undo()
    assert read_run(rec.run_dir)["eval_index"].tolist() == [0]
    assert not [p for p in (rec.run_dir / PARTS_DIR).iterdir() if p.name.startswith(".")]


def test_corrupt_visible_part_is_reported(tmp_path, problem):
    rec = _recorder(tmp_path, problem)
    rec.append(_good_row(rec, 0))
    (rec.run_dir / PARTS_DIR / "00000001-00000001.parquet").write_bytes(b"not parquet")
    with pytest.raises(RecordsError, match="unreadable record part"):
        read_run(rec.run_dir)


def test_duplicates_dropped_and_compaction(tmp_path, problem):
    rec = _recorder(tmp_path, problem)
    for i in range(4):
        rec.append(_good_row(rec, i))
    # a duplicate of row 2 (e.g. from an interrupted compaction)
    dup = _good_row(rec, 2)
    rec.schema.validate(dup)
    import pyarrow.parquet as pq

    pq.write_table(rec.schema.to_table(dup), rec.run_dir / PARTS_DIR / "00000002-00000002x.parquet")
    before = read_run(rec.run_dir)
    assert before["eval_index"].tolist() == [0, 1, 2, 3]
    rec.compact()
    assert len(rec.part_files()) == 1
    pd.testing.assert_frame_equal(read_run(rec.run_dir), before)


def test_extras_declared_from_first_outcome(tmp_path, problem):
    rec = _recorder(tmp_path, problem)
    u = torch.tensor([[0.5, 0.5]], dtype=torch.float64)
    fail = Outcome.failure(1, 1, "solver exploded")
    rec.record(u, fail, problem, eval_index=[0], iteration=0, batch_position=[0], batch_size=1, ask_seconds=0.0,
               eval_seconds=0.1)
    assert not read_schema(rec.run_dir).extras_declared
    ok = problem.evaluate(u)
    ok = Outcome(ok.objective, ok.slacks, ok.failed, ok.messages, extras={
        "lift_g": torch.tensor([2.0], dtype=torch.float64), "converged": torch.tensor([True]),
        "n_iter": torch.tensor([7]), "feasible": torch.tensor([True])})
    rec.record(u, ok, problem, eval_index=[1], iteration=1, batch_position=[0], batch_size=1, ask_seconds=0.0,
               eval_seconds=0.1)
    schema = read_schema(rec.run_dir)
    assert schema.extras_declared and schema.role("extra") == ("lift_g", "converged", "n_iter")
    assert schema.shadowed == ("feasible",)
    df = read_run(rec.run_dir)
    assert df["message"].tolist() == ["solver exploded", ""]
    assert df["failed"].tolist() == [True, False]
    assert math.isnan(df["lift_g"][0]) and df["lift_g"][1] == 2.0
    assert str(df["converged"].dtype) == "boolean" and df["converged"].isna().tolist() == [True, False]
    assert str(df["n_iter"].dtype) == "Int64"
    # an undeclared extra later is rejected
    bad = Outcome(ok.objective, ok.slacks, ok.failed, ok.messages, extras={"colour": torch.tensor([1.0])})
    with pytest.raises(RecordValidationError, match="colour"):
        rec.record(u, bad, problem, eval_index=[2], iteration=2, batch_position=[0], batch_size=1,
                   ask_seconds=0.0, eval_seconds=0.1)


def test_gradient_columns(tmp_path, problem):
    rec = _recorder(tmp_path, problem, gradients=True)
    u = torch.tensor([[0.5, 0.5]], dtype=torch.float64)
    out = problem.evaluate(u)
    g = torch.tensor([[1.0, 2.0]], dtype=torch.float64)
    sg = torch.tensor([[[3.0, 4.0]]], dtype=torch.float64)
    out = Outcome(out.objective, out.slacks, out.failed, out.messages, objective_grad=g, slack_grad=sg)
    rec.record(u, out, problem, eval_index=[0], iteration=0, batch_position=[0], batch_size=1, ask_seconds=0.0,
               eval_seconds=0.0)
    df = read_run(rec.run_dir)
    assert df[["grad_objective_u0", "grad_objective_u1", "grad_slack_budget_u0"]].iloc[0].tolist() == [1, 2, 3]
    back = outcome_from_frame(df, rec.schema)
    assert torch.equal(back.objective_grad, g) and torch.equal(back.slack_grad, sg)


def test_layout_mismatch_is_refused(tmp_path, problem):
    rec = _recorder(tmp_path, problem)
    other = FunctionProblem(_fn, lower=[-1, -1, -1], upper=[1, 1, 1], constraint_names=["budget"])
    with pytest.raises(RecordsError, match="does not match"):
        RunRecorder(rec.run_dir, RecordSchema.for_problem(other), run_id="r1", method="toy", seed=3)


def test_package_versions():
    v = package_versions()
    for k in ("torch", "numpy", "pandas", "pyarrow", "scipy", "wingbo"):
        assert v[k]
