"""``wingbo benchmark`` on problems of several objectives: the hypervolume regret on hand-made
records, and a tiny benchmark of the NSGA-II peers on the multi-objective suite end to end (the
per-run hypervolume and log regret recomputed from the records, the report's table, the data
profile)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from wingbo.jobs.benchmark import benchmark_config_from_dict, load_benchmark_config, run_benchmark
from wingbo.jobs.benchmark.hypervolume import HypervolumeReference, hypervolume_curve, log_regret_curve
from wingbo.jobs.benchmark.report import references
from wingbo.jobs.compare import run_dir_for
from wingbo.optim.pareto import hypervolume
from wingbo.optim.registry import missing_dependency
from wingbo.records import read_run

ROOT = Path(__file__).resolve().parents[2]


def _records(Y, feasible):
    Y = np.asarray(Y, dtype=float)
    return pd.DataFrame({"objective_a": Y[:, 0], "objective_b": Y[:, 1], "objective": Y[:, 0],
                         "feasible": feasible})


def test_hypervolume_curve_is_the_prefix_hypervolume():
    rng = np.random.default_rng(0)
    Y = rng.uniform(0, 5, size=(40, 2))
    feasible = rng.uniform(size=40) < 0.7
    Y[3] = [np.nan, 1.0]  # a failed row counts for nothing
    ref = HypervolumeReference("toy", ("a", "b"), (4.0, 4.0), 16.0, "the box")
    curve = hypervolume_curve(_records(Y, feasible), ref)
    want = [hypervolume(torch.as_tensor(Y[:n + 1]), ref.reference_point,
                        torch.as_tensor(feasible[:n + 1] & np.isfinite(Y[:n + 1]).all(-1))) for n in range(40)]
    np.testing.assert_allclose(curve, want, rtol=1e-12, atol=0)
    assert (np.diff(curve) >= 0).all() and curve[-1] < 16.0
    np.testing.assert_allclose(ref.normalised_regret(curve), (16.0 - curve) / 16.0)
    np.testing.assert_allclose(log_regret_curve(curve, ref), np.log10(16.0 - curve))
    # before a feasible point inside the box: no hypervolume, regret 1 (not inf: it is defined)
    none = hypervolume_curve(_records([[5.0, 1.0], [1.0, 1.0]], [True, False]), ref)
    assert none.tolist() == [0.0, 0.0] and ref.normalised_regret(none).tolist() == [1.0, 1.0]
    assert log_regret_curve(np.array([16.0]), ref).tolist() == [-math.inf]


def test_the_suite_config_loads_and_names_the_mo_peers():
    cfg = load_benchmark_config(ROOT / "experiments" / "configs" / "benchmark_mo_suite.toml")
    assert set(cfg.problems) == {"constrained-branin-currin", "disc-brake", "welded-beam-mo", "osy", "vehicle-safety"}
    assert {"optuna-nsga2", "pymoo-nsga2", "optuna-tpe", "optuna-gp"} <= {m.method for m in cfg.methods}
    assert cfg.budget == 100 and len(cfg.seeds) == 5
    refs = references(cfg)
    assert all(isinstance(r, HypervolumeReference) and r.value > 0 for r in refs.values())


@pytest.mark.slow  # 8 short runs through the runner
@pytest.mark.skipif(missing_dependency("pymoo-nsga2") is not None, reason="pymoo is not installed")
def test_tiny_mo_benchmark(tmp_path):
    cfg = benchmark_config_from_dict({
        "name": "mo-tiny", "problems": ["constrained-branin-currin", "vehicle-safety"], "seeds": [0, 1], "budget": 12,
        "methods": ["optuna-nsga2", {"name": "pymoo-pop6", "method": "pymoo-nsga2", "options": {"pop_size": 6}}],
        "checkpoints": [6, 12], "tolerances": [0.5, 0.01]})
    res = run_benchmark(cfg, tmp_path, isolate=False, progress=False, fsync=False)
    assert res.status == "completed" and len(res.per_run) == 8
    refs = references(cfg)
    for _, r in res.per_run.iterrows():
        ref = refs[r["problem"]]
        df = read_run(run_dir_for(tmp_path, f"{r['problem']}/{r['label']}", r["seed"]))
        Y = torch.as_tensor(df[[f"objective_{c}" for c in ref.objective_names]].to_numpy())
        hv = hypervolume(Y, ref.reference_point, torch.as_tensor(df["feasible"].to_numpy()))
        assert r["hypervolume"] == pytest.approx(hv, rel=1e-12) and 0 < hv < ref.value
        assert r["log_hv_regret"] == pytest.approx(math.log10(ref.value - hv), rel=1e-12)
        assert r["regret"] == pytest.approx((ref.value - hv) / ref.value, rel=1e-12)
        assert math.isnan(r["best_objective"])  # one objective's best means nothing here
    report = (tmp_path / "report.md").read_text()
    assert "HV* = 609.1227387 at the reference point (80, 12) of (branin, currin)" in report
    assert "HV* = 246.8160708" in report and "| log10 HV regret |" in report
    p = res.profile[(res.profile["tau"] == 0.5) & (res.profile["evaluations"] == 12)]
    solved = (res.per_run.groupby("label")["regret"].apply(lambda s: float((s <= 0.5).mean())))
    assert dict(zip(p["label"], p["fraction"])) == solved.to_dict()
    doc = json.loads((tmp_path / "benchmark.json").read_text())
    assert doc["references"]["vehicle-safety"]["kind"] == "max_hypervolume"
    assert doc["references"]["vehicle-safety"]["objectives"] == ["mass", "acceleration", "toe_board_intrusion"]
