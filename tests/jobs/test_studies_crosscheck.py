"""The sensitivity study's replicated Sobol estimates, their cross-check against an independent
sample, and the mass sweep's stop at the optimiser's convergence."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from wingbo.jobs.studies import MassSweepConfig, SensitivityConfig
from wingbo.jobs.studies.sensitivity import agreement, replicate_seeds, sobol_indices

COARSE = {"n_span": 4, "n_time": 8}


def _linear(X: np.ndarray) -> dict[str, np.ndarray]:
    """An additive model on [0, 1]^3: y = x1 + 2 x2 + 3 x3, so S1_j = ST_j = a_j^2 / sum a^2."""
    return {"y": X @ np.array([1.0, 2.0, 3.0])}


EXACT = np.array([1.0, 4.0, 9.0]) / 14.0


def test_replicated_sobol_indices_cover_the_exact_values_and_their_interval_is_the_t_interval():
    pytest.importorskip("SALib")
    bounds = np.array([[0.0, 1.0]] * 3)
    df, n = sobol_indices(_linear, ["x1", "x2", "x3"], bounds, 256, seed=3, num_resamples=50, replicates=8)
    assert n == 8 * 256 * 5
    assert list(df.columns) == ["output", "variable", "S1", "S1_conf", "ST", "ST_conf", "S1_boot", "ST_boot",
                                "S1_rep", "ST_rep"]
    for j in range(3):
        r = df.iloc[j]
        for index in ("S1", "ST"):
            assert abs(r[index] - EXACT[j]) <= r[f"{index}_conf"], (j, index, r[index], r[f"{index}_conf"])
            # the mean of 8 replicates: t(0.975, 7) s / sqrt(8) against one replicate's 1.96 s
            assert r[f"{index}_conf"] == pytest.approx(r[f"{index}_rep"] * 2.364624 / 1.959964 / math.sqrt(8),
                                                       rel=1e-5)
        # scrambled Sobol points on a smooth model: the bootstrap (points as if independent)
        # overstates one sample's error, which the spread of the scrambles measures
        assert r["ST_boot"] > r["ST_rep"]


def test_the_cross_check_stream_is_independent_of_the_indices_stream():
    a, b = replicate_seeds(0, 0, 4), replicate_seeds(0, 1, 4)
    assert a == replicate_seeds(0, 0, 4) and len(set(a) | set(b)) == 8
    assert replicate_seeds(1, 0, 4) != a


def test_agreement_uses_the_half_width_of_the_difference():
    key = {"output": ["y", "y", "y"], "variable": ["x1", "x2", "x3"]}
    a = pd.DataFrame({**key, "ST": [0.50, 0.30, 0.10], "ST_conf": [0.03, 0.03, 0.03]})
    b = pd.DataFrame({**key, "ST": [0.54, 0.35, 0.10], "ST_conf": [0.04, 0.04, 0.0]})
    g = agreement(a, b, "ST")
    # |diff| 0.04 <= sqrt(0.03^2 + 0.04^2) = 0.05; 0.05 <= 0.05 holds only within rounding; 0 <= 0.03
    assert g["combined"].tolist() == pytest.approx([0.05, 0.05, 0.03])
    assert g["agree"].tolist()[0] and g["agree"].tolist()[2]
    assert g["agree_sum"].all()
    c = b.assign(ST=[0.56, 0.30, 0.14])
    g = agreement(a, c, "ST")
    assert g["agree"].tolist() == [False, True, False] and g["agree_sum"].tolist() == [True, True, False]


def test_sensitivity_config_takes_replicates_and_refuses_a_bootstrap_of_fewer_than_two_resamples():
    assert SensitivityConfig().replicates > 1
    assert SensitivityConfig(replicates=4, num_resamples=0).to_dict()["replicates"] == 4
    with pytest.raises(ValueError, match="num_resamples must be an integer >= 2"):
        SensitivityConfig(replicates=1, num_resamples=0)
    with pytest.raises(ValueError, match="replicates must be a positive integer"):
        SensitivityConfig(replicates=0)


def test_the_mass_sweep_stops_at_convergence_by_default_and_keeps_it_in_the_point_settings():
    from wingbo.jobs.studies.sweep import MassSweepStudy

    cfg = MassSweepConfig(masses_g=(10.0,))
    assert cfg.converged and cfg.to_dict()["converged"] is True
    assert MassSweepConfig.from_dict(cfg.to_dict()) == cfg
    label = MassSweepStudy().points(cfg)[0]
    assert MassSweepStudy().point_config(cfg, label, None)["converged"] is True
    fixed = MassSweepConfig(masses_g=(10.0,), converged=False)
    assert "converged" not in MassSweepStudy().point_config(fixed, label, None)
    with pytest.raises(ValueError, match="converged must be true or false"):
        MassSweepConfig(converged=1)


def test_a_run_a_criterion_stopped_early_counts_as_completed_under_the_same_criteria(tmp_path):
    from wingbo.jobs.grid.config import MethodSpec
    from wingbo.jobs.grid.runs import execute_run, stored_run_state
    from wingbo.problems.hover_spec import HoverSpec
    from wingbo.termination import Target

    spec = HoverSpec(**COARSE)
    stored = {"options": {}, "problem_args": spec.identity()}
    stop = [Target(1e9)]  # any feasible point meets it
    run_dir = tmp_path / "run"
    mspec = MethodSpec("sobol")
    assert stored_run_state(run_dir, mspec, 0, 1, 64, stored, stop) == "missing"
    r = execute_run({"label": "sobol"}, spec.build, mspec, 0, 64, 1, run_dir, stored, "rerun", progress=False,
                    evaluator=None, callback=None, fsync=False, threads=None, lock_wait=1.0, stop=stop)
    assert r["status"] == "completed" and r["n_evaluations"] < 64
    assert stored_run_state(run_dir, mspec, 0, 1, 64, stored, stop) == "completed"
    # without the criterion, or under another budget, the run is not done
    assert stored_run_state(run_dir, mspec, 0, 1, 64, stored) == "unfinished"
    assert stored_run_state(run_dir, mspec, 0, 1, 65, stored, stop) == "unfinished"
