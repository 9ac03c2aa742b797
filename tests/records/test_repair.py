"""Repairing damaged run directories (``wingbo runs repair``) and listing runs that cannot be read."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from wingbo.cli import main
from wingbo.errors import RecordsError
from wingbo.optim.baselines import RandomSearch
from wingbo.problems.base import FunctionProblem
from wingbo.records import CHECKPOINT_FILE, PARTS_DIR, read_metadata, read_run, repair_run
from wingbo.runner import run

COLUMNS = ["eval_index", "iteration", "batch_position", "u0", "u1", "objective", "feasible"]


def problem():
    return FunctionProblem(lambda x: ((x - 0.2).pow(2).sum(-1), (1 - x.sum(-1)).unsqueeze(-1)), lower=[0, 0],
                           upper=[1, 1], constraint_names=["c"], name="toy")


def go(run_dir, budget=20, stop_after=None):
    seen = []

    def cb(rows):
        seen.append(len(rows))
        if stop_after is not None and sum(seen) >= stop_after:
            raise KeyboardInterrupt

    p = problem()
    return run(p, RandomSearch.from_problem(p, seed=4), budget, run_dir, batch_size=2, progress=False, fsync=False,
               callback=cb)


def damage(run_dir, eval_index: int) -> str:
    part = next(p for p in (run_dir / PARTS_DIR).glob("*.parquet") if p.name.startswith(f"{eval_index:08d}-"))
    part.write_bytes(part.read_bytes()[:40])  # a truncated file
    return part.name


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_a_damaged_middle_part_is_repaired_and_the_run_resumes_exactly(tmp_path):
    ref = tmp_path / "ref"
    go(ref)
    d = tmp_path / "d"
    assert go(d, stop_after=12).status == "interrupted"
    name = damage(d, 5)
    with pytest.raises(RecordsError) as info:
        go(d)
    assert f"wingbo runs repair {d}" in str(info.value) and name in str(info.value)
    report = repair_run(d)
    assert report.kept == 5 and report.before == 11
    moved = dict(report.quarantined)
    assert moved[f"{PARTS_DIR}/{name}"].startswith("unreadable")
    assert CHECKPOINT_FILE in moved and sum(k.startswith(PARTS_DIR) for k in moved) == 1 + 6
    assert all((report.quarantine / k).is_file() for k in moved)  # moved, not deleted
    meta = read_metadata(d)
    assert meta["status"] == "repaired" and meta["n_evaluations"] == 5 and meta["repairs"][-1]["kept"] == 5
    assert read_run(d)["eval_index"].tolist() == list(range(5))
    s = go(d)
    assert s.completed and s.n_new == 15
    pd.testing.assert_frame_equal(read_run(d)[COLUMNS], read_run(ref)[COLUMNS])
    assert repair_run(d).changed is False  # a healthy run: nothing to do


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_a_part_from_another_run_is_quarantined(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    go(a, budget=4)
    go(b, budget=6, stop_after=4)
    foreign = next((a / PARTS_DIR).glob("*.parquet"))
    (b / PARTS_DIR / "00000004-00000005.parquet").write_bytes(foreign.read_bytes())
    report = repair_run(b)
    assert report.kept == 4
    assert dict(report.quarantined)[f"{PARTS_DIR}/00000004-00000005.parquet"].startswith("rows of another run")
    assert go(b, budget=6).completed and read_run(b)["eval_index"].tolist() == list(range(6))


def test_cli_runs_lists_the_healthy_runs_and_reports_the_bad(tmp_path, capsys):
    parent = tmp_path / "runs"
    for name in ("good", "badjson", "badpart"):
        go(parent / name, budget=4, stop_after=None if name == "good" else 3)
    (parent / "badjson" / "run.json").write_text("{not json")
    damage(parent / "badpart", 1)
    capsys.readouterr()
    assert main(["runs", str(parent)]) == 0
    out, err = capsys.readouterr()
    assert "good" in out and "badpart" not in out and "badjson" not in out
    bad = err.strip().splitlines()
    assert len(bad) == 2 and all(line.startswith("wingbo runs: unreadable run ") for line in bad)
    assert "badjson" in bad[0] and "unreadable run metadata" in bad[0]
    assert "badpart" in bad[1] and "wingbo runs repair" in bad[1]
    assert main(["runs", str(parent), "--strict", "--format", "csv"]) == 2
    out, _ = capsys.readouterr()
    assert out.splitlines()[1].startswith("good,")
    assert main(["runs", "repair", str(parent / "badpart")]) == 0
    out, _ = capsys.readouterr()
    assert "kept evaluations 0..0" in out and "wingbo optimize --run-dir" in out
    assert main(["runs", str(parent / "badpart"), "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)[0]["status"] == "repaired"
