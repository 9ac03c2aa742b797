"""A run's records and checkpoint carry its identity: foreign parts, stray copies and foreign
checkpoints are refused with the repair hint, quarantined by ``runs repair``, never deleted."""

from __future__ import annotations

import shutil

import pandas as pd
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from wingbo.cli import main
from wingbo.errors import RecordsError
from wingbo.optim.baselines import RandomSearch
from wingbo.problems.base import FunctionProblem
from wingbo.records import CHECKPOINT_FILE, PARTS_DIR, QUARANTINE_DIR, read_metadata, read_run, repair_run
from wingbo.runner import run

COLUMNS = ["eval_index", "iteration", "batch_position", "u0", "u1", "objective", "feasible"]


def problem():
    return FunctionProblem(lambda x: ((x - 0.2).pow(2).sum(-1), (1 - x.sum(-1)).unsqueeze(-1)), lower=[0, 0],
                           upper=[1, 1], constraint_names=["c"], name="toy")


def go(run_dir, budget=12, stop_after=None, seed=4, compact=True):
    seen = []

    def cb(rows):
        seen.append(len(rows))
        if stop_after is not None and sum(seen) >= stop_after:
            raise KeyboardInterrupt

    from wingbo.runner import RunOptions

    p = problem()
    return run(p, RandomSearch.from_problem(p, seed=seed), budget, run_dir, batch_size=2, progress=False, fsync=False,
               callback=cb, options=RunOptions(compact=compact))


def quarantined(run_dir):
    return sorted(p.name for p in (run_dir / QUARANTINE_DIR).rglob("*") if p.is_file())


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_a_foreign_part_overlapping_the_runs_own_is_refused_then_quarantined(tmp_path, capsys):
    ref, other, d = tmp_path / "ref", tmp_path / "other", tmp_path / "d"
    go(ref)
    go(other, seed=9)
    assert go(d, stop_after=6).status == "interrupted"
    src = next((other / PARTS_DIR).glob("*.parquet"))  # 00000000-00000011: overlaps d's evaluations 0..5
    foreign = d / PARTS_DIR / src.name
    shutil.copy(src, foreign)
    with pytest.raises(RecordsError) as info:
        go(d)
    msg = str(info.value)
    assert msg.startswith(f"{foreign}: rows of another run (random-s9-") and f"wingbo runs repair {d}" in msg
    with pytest.raises(RecordsError, match="rows of another run"):
        read_run(d)
    assert main(["runs", "repair", str(d)]) == 0
    assert "rows of another run" in capsys.readouterr().out
    assert quarantined(d) == [src.name, CHECKPOINT_FILE]  # moved, not deleted
    assert go(d).completed
    pd.testing.assert_frame_equal(read_run(d)[COLUMNS], read_run(ref)[COLUMNS])


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_a_foreign_part_in_place_of_one_of_the_runs_own_is_refused(tmp_path):
    ref, other, d = tmp_path / "ref", tmp_path / "other", tmp_path / "d"
    go(ref)
    go(other, seed=9)
    go(d, stop_after=6)
    shutil.copy(next((other / PARTS_DIR).glob("*.parquet")), d / PARTS_DIR / "00000002-00000002.parquet")
    with pytest.raises(RecordsError, match="rows of another run"):
        go(d)
    report = repair_run(d)
    assert report.kept == 2 and dict(report.quarantined)[f"{PARTS_DIR}/00000002-00000002.parquet"].startswith(
        "rows of another run")
    assert go(d).completed  # evaluations 2.. are made again, exactly as the uninterrupted run made them
    pd.testing.assert_frame_equal(read_run(d)[COLUMNS], read_run(ref)[COLUMNS])


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_a_stray_copy_in_parts_is_merged_and_quarantined_not_deleted(tmp_path):
    ref, d = tmp_path / "ref", tmp_path / "d"
    go(ref)
    go(d, stop_after=6)
    src = d / PARTS_DIR / "00000000-00000000.parquet"
    copy = d / PARTS_DIR / "00000000-00000000 (copy).parquet"
    shutil.copy(src, copy)
    with pytest.warns(RuntimeWarning, match=r"moved parts/00000000-00000000 \(copy\)\.parquet"):
        assert go(d).completed
    assert not copy.exists() and quarantined(d) == [copy.name]
    assert read_metadata(d)["quarantined"][0]["file"] == f"{PARTS_DIR}/{copy.name}"
    pd.testing.assert_frame_equal(read_run(d)[COLUMNS], read_run(ref)[COLUMNS])


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_an_evaluation_recorded_twice_with_different_values_is_refused(tmp_path):
    d = tmp_path / "d"
    go(d, stop_after=6)
    part = d / PARTS_DIR / "00000002-00000002.parquet"
    t = pq.read_table(part)
    t = t.set_column(t.column_names.index("objective"), "objective", pc.add(t.column("objective"), 1.0))
    pq.write_table(t, d / PARTS_DIR / "00000002-00000002 (edited).parquet")
    with pytest.raises(RecordsError, match=r"evaluation 2 is recorded twice with different values; .*runs repair"):
        read_run(d)
    report = repair_run(d)
    assert dict(report.quarantined)[f"{PARTS_DIR}/00000002-00000002 (edited).parquet"] == (
        "evaluation 2 differs from its row in 00000002-00000002.parquet")


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_a_checkpoint_of_another_run_is_refused_then_quarantined(tmp_path, capsys):
    ref, other, d = tmp_path / "ref", tmp_path / "other", tmp_path / "d"
    go(ref)
    go(other, seed=9, stop_after=6)  # the same method and told count
    go(d, stop_after=6)
    shutil.copy(other / CHECKPOINT_FILE, d / CHECKPOINT_FILE)
    with pytest.raises(RecordsError) as info:
        go(d)
    assert str(info.value).startswith(f"{d / CHECKPOINT_FILE}: the optimiser checkpoint belongs to another run "
                                      f"({read_metadata(other)['run_id']}), not to this one")
    assert f"wingbo runs repair {d}" in str(info.value)
    report = repair_run(d)
    assert [f for f, _ in report.quarantined] == [CHECKPOINT_FILE] and quarantined(d) == [CHECKPOINT_FILE]
    assert go(d).completed  # the optimiser is rebuilt by replaying the records: exactly the reference
    pd.testing.assert_frame_equal(read_run(d)[COLUMNS], read_run(ref)[COLUMNS])


def test_a_checkpoint_built_from_other_evaluations_is_refused(tmp_path):
    d = tmp_path / "d"
    go(d, stop_after=6)
    part = d / PARTS_DIR / "00000000-00000000.parquet"
    t = pq.read_table(part)
    pq.write_table(t.set_column(t.column_names.index("objective"), "objective",
                                pc.add(t.column("objective"), 1.0)), part)  # the records edited by hand
    with pytest.raises(RecordsError, match=r"built from other evaluations than the 4 told ones .*runs repair"):
        go(d)
    report = repair_run(d)
    assert dict(report.quarantined)[CHECKPOINT_FILE].startswith("the optimiser checkpoint was built from other")
    assert go(d).completed
