"""The design studies: their statistics on cases with known answers, the flat-wing variant, the
chance constraint and tiny runs of each study (resume and Ray: test_studies_runs.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from wingbo.errors import ConfigError
from wingbo.jobs.studies import (MassSweepConfig, RobustnessConfig, SensitivityConfig, TwistConfig, fit_power_law,
                                 run_study, study_report, wilson_interval)
from wingbo.jobs.studies.config import default_masses, load_study_config, mass_label
from wingbo.jobs.studies.robustness import monte_carlo
from wingbo.jobs.studies.sensitivity import elasticities, sobol_indices
from wingbo.problems.hover_spec import HoverSpec
from wingbo.problems.robust import ChanceConstrainedHover, perturbations
from wingbo.space import PAPER_OPTIMUM

COARSE = {"n_span": 4, "n_time": 8}
ROOT = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------------------- statistics
def test_power_law_fit_recovers_the_exponent_and_its_interval_covers_it():
    rng = np.random.default_rng(0)
    m = np.geomspace(2, 100, 20)
    exact = fit_power_law(m, 0.03 * m ** -0.21)
    assert exact.k == pytest.approx(-0.21, abs=1e-12) and exact.c == pytest.approx(0.03, rel=1e-12)
    assert exact.k_high - exact.k_low < 1e-10 and exact.r2 == pytest.approx(1.0)
    noisy = fit_power_law(m, 0.03 * m ** -0.21 * np.exp(rng.normal(0, 0.02, m.size)))
    assert noisy.k_low < -0.21 < noisy.k_high
    assert 0 < noisy.k_high - noisy.k_low < 0.05
    # the interval is the t interval of the slope: half-width t_{0.975, n-2} * se
    assert (noisy.k_high - noisy.k) / noisy.k_se == pytest.approx(2.10092204, rel=1e-6)  # t_{0.975, 18}
    with pytest.raises(ValueError, match="at least 3 points"):
        fit_power_law([1, 2], [1, 2])


def test_wilson_interval_contains_the_proportion():
    lo, hi = wilson_interval(25, 100)
    assert lo < 0.25 < hi and hi - lo == pytest.approx(0.1695, abs=2e-3)
    assert wilson_interval(0, 50)[0] == pytest.approx(0.0, abs=1e-12)


def test_sobol_indices_of_the_ishigami_function_match_the_known_values():
    pytest.importorskip("SALib")
    from SALib.test_functions import Ishigami

    a, b = 7.0, 0.1  # Ishigami & Homma (1990); the exact indices (Saltelli et al. 2008, sec. 4.7)
    var = a ** 2 / 8 + b * math.pi ** 4 / 5 + b ** 2 * math.pi ** 8 / 18 + 0.5
    v1 = 0.5 * (1 + b * math.pi ** 4 / 5) ** 2
    v2 = a ** 2 / 8
    v13 = b ** 2 * math.pi ** 8 * (1 / 18 - 1 / 50)
    s1 = np.array([v1, v2, 0.0]) / var
    st = np.array([v1 + v13, v2, v13]) / var
    bounds = np.array([[-math.pi, math.pi]] * 3)
    df, n = sobol_indices(lambda X: {"y": Ishigami.evaluate(X)}, ["x1", "x2", "x3"], bounds, 4096, seed=1)
    assert n == 4096 * 5
    assert np.allclose(st, [0.5576, 0.4424, 0.2437], atol=1e-4)
    for j in range(3):
        r = df.iloc[j]
        assert abs(r["S1"] - s1[j]) <= r["S1_conf"], (j, r["S1"], s1[j], r["S1_conf"])
        assert abs(r["ST"] - st[j]) <= r["ST_conf"], (j, r["ST"], st[j], r["ST_conf"])
        assert r["S1_conf"] < 0.05 and r["ST_conf"] < 0.05


def test_elasticities_match_finite_differences():
    problem = HoverSpec(**COARSE).build()
    x = np.array(PAPER_OPTIMUM)
    e = elasticities(problem, x)
    j = problem.space.columns.index("f_hz")
    h = 1e-6 * x[j]
    xp, xm = x.copy(), x.copy()
    xp[j] += h
    xm[j] -= h
    with torch.no_grad():
        pp = problem.evaluate_designs(torch.tensor(np.stack([xp, xm]), dtype=torch.float64)).ubet.power.numpy()
        p0 = float(problem.evaluate_designs(torch.tensor([x], dtype=torch.float64)).ubet.power[0])
    fd = (pp[0] - pp[1]) / (2 * h) * x[j] / p0
    row = e[(e["output"] == "power_w") & (e["variable"] == "f_hz")].iloc[0]
    assert row["elasticity"] == pytest.approx(fd, rel=1e-5)


# ---------------------------------------------------------------------------------------- the flat wing
def test_the_flat_wing_has_7_variables_and_equal_pitch_amplitudes():
    flat = HoverSpec(mass_g=10, space="scaling-law", flat_wing=True, **COARSE).build()
    full = HoverSpec(mass_g=10, space="scaling-law", **COARSE).build()
    assert flat.dim == 7 and "theta_tip_deg" not in flat.variable_names
    assert flat.raw_bounds.shape == (2, 7)
    u = torch.rand(5, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    cols = flat.design_columns(u)
    assert np.array_equal(cols["theta_root_deg"], cols["theta_tip_deg"])
    o7, o8 = flat.evaluate(u, with_gradients=True), full.evaluate(flat.full_unit(u))
    assert torch.allclose(o7.objective, o8.objective, rtol=1e-12, atol=0)
    assert torch.allclose(o7.slacks, o8.slacks, rtol=1e-12, atol=1e-15)
    assert o7.objective_grad.shape == (5, 7)
    assert torch.equal(flat.unit_from_full(flat.full_unit(u)), u)
    assert HoverSpec(flat_wing=True).identity()["flat_wing"] is True and "flat_wing" not in HoverSpec().identity()
    with pytest.raises(ConfigError, match="flat_wing must be true or false"):
        HoverSpec(flat_wing="yes")


# ---------------------------------------------------------------------------------------- robustness
def test_probability_of_lifting_too_little_under_a_frequency_tolerance():
    """Lift grows with f, so with only f perturbed (uniform +- t) around f0 = f_c + t/2, where f_c
    carries the weight exactly, P(lift < m g) = P(f < f_c) = 1/4."""
    problem = HoverSpec(**COARSE).build()
    x = torch.tensor([PAPER_OPTIMUM], dtype=torch.float64)
    j = problem.space.columns.index("f_hz")

    def slack(f: float) -> float:
        y = x.clone()
        y[0, j] = f
        with torch.no_grad():
            return float(problem.evaluate_designs(y).slack_lift[0])

    lo, hi = 3.0, 12.0
    assert slack(lo) < 0 < slack(hi)
    for _ in range(20):  # f_c to 1e-5 Hz: P changes by < 1e-5
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if slack(mid) < 0 else (lo, mid)
    f_c, t = 0.5 * (lo + hi), 0.5
    y = x.clone()
    y[0, j] = f_c + t / 2
    u = problem.space.to_unit(y)[0].tolist()
    n = 2000
    mc = monte_carlo(problem, u, perturbations({"f_hz": t}, problem.space.columns, n, seed=3))
    se = math.sqrt(0.25 * 0.75 / n)
    assert abs(mc["p_lift_short"] - 0.25) < 4 * se
    assert mc["p_lift_short_low"] < 0.25 < mc["p_lift_short_high"]
    assert mc["margin_p5"] < 0 < mc["margin_p95"]


def test_the_chance_constraint_is_the_empirical_probability():
    base = HoverSpec(**COARSE).build()
    deltas = perturbations({"f_hz": 0.5, "phi_m_deg": 2.0}, base.space.columns, 64, seed=0)
    cc = ChanceConstrainedHover(base, deltas, alpha=0.1)
    assert cc.k == 6
    u = torch.rand(6, 8, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    o = cc.evaluate(u, with_gradients=True)
    p = o.extras["p_lift_short"]
    assert torch.equal(o.slacks[:, 0] >= 0, p <= 6 / 64)
    assert o.objective_grad.shape == (6, 8) and o.slack_grad.shape == (6, 2, 8)
    nominal = base.evaluate(u)
    assert torch.allclose(o.objective, nominal.objective) and torch.allclose(o.slacks[:, 1], nominal.slacks[:, 1])
    with pytest.raises(ConfigError, match="unknown variable"):
        perturbations({"span": 1.0}, base.space.columns, 4, 0)


# ---------------------------------------------------------------------------------------- configs
def test_default_masses_and_labels():
    m = default_masses()
    assert len(m) == 20 and m[0] == 2.0 and m[-1] == 100.0 and 10.0 in m and 60.0 in m
    assert list(m) == sorted(m)
    assert mass_label(10) == "m010.000g" and mass_label(2.5, "flat") == "m002.500g-flat"


def test_configs_round_trip_and_refuse_bad_values():
    for cfg in (MassSweepConfig(masses_g=(5, 2)), TwistConfig(), SensitivityConfig(n_base=256),
                RobustnessConfig(alphas=(0.1, 0.05))):
        assert type(cfg).from_dict(cfg.to_dict()) == cfg
    assert MassSweepConfig(masses_g=(5, 2)).masses_g == (2.0, 5.0)
    with pytest.raises(ConfigError, match="mass_g is set by the study"):
        MassSweepConfig.from_dict({"problem": {"mass_g": 3}})
    with pytest.raises(ConfigError, match="n_base must be a power of 2"):
        SensitivityConfig.from_dict({"n_base": 1000})
    with pytest.raises(ConfigError, match="unknown key"):
        RobustnessConfig.from_dict({"tolerance": {}})
    with pytest.raises(ConfigError, match="a 'twist' config, not a 'mass-sweep' one"):
        MassSweepConfig.from_dict(TwistConfig().to_dict())


def test_a_study_config_file_that_is_missing_empty_or_not_toml_is_refused_in_one_line(tmp_path):
    with pytest.raises(ConfigError, match=r"^.*nope\.toml: no such config file$"):
        load_study_config(MassSweepConfig, tmp_path / "nope.toml")
    (tmp_path / "empty.toml").write_text("")
    with pytest.raises(ConfigError, match=r"empty\.toml: the config file holds no settings \(empty\)"):
        load_study_config(MassSweepConfig, tmp_path / "empty.toml")
    (tmp_path / "bad.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ConfigError, match=r"bad\.toml: not a text \(TOML\) file$"):
        load_study_config(MassSweepConfig, tmp_path / "bad.toml")
    (tmp_path / "ok.toml").write_text("masses_g = [5, 2]\n")
    assert load_study_config(MassSweepConfig, tmp_path / "ok.toml").masses_g == (2.0, 5.0)


def test_cli_errors_are_one_line(capsys):
    from wingbo.cli.main import main

    assert main(["study", "robustness", "--budget", "3"]) == 2
    assert capsys.readouterr().err == "wingbo study: error: --budget do(es) not apply to the robustness study\n"
    assert main(["study", "mass-sweep", "--masses", "1,x"]) == 2
    assert "--masses takes comma-separated numbers" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------- tiny runs
@pytest.mark.slow
def test_robustness_study_tiny_run_and_report(tmp_path):
    cfg = RobustnessConfig(problem=COARSE, design=PAPER_OPTIMUM, tolerances={"f_hz": 0.2, "theta_tip_deg": 2.0}, n_samples=256, n_crn=32,
                           alphas=(0.1,), maxiter=20)
    r = run_study(cfg, tmp_path, isolate=False, progress=False, fsync=False)
    assert r.status == "completed" and set(r.points) == {"nominal", "robust-a0.1"}
    nominal, robust = r.points["nominal"], r.points["robust-a0.1"]
    assert robust["robust"]["feasible"] and robust["robust"]["p_lift_short_crn"] <= 0.1
    assert robust["monte_carlo"]["p_lift_short"] < 0.25  # out of sample, 256 fresh draws
    text = (tmp_path / "report.md").read_text()
    assert "| robust, α = 0.1 |" in text and (tmp_path / "robustness.png").is_file()
    again = run_study(cfg, tmp_path, isolate=False, progress=False, fsync=False)
    assert [x["action"] for x in again.runs] == ["skipped", "skipped"]
    assert study_report(cfg, tmp_path)["report"] == tmp_path / "report.md"


@pytest.mark.slow
def test_sensitivity_study_tiny_run(tmp_path):
    pytest.importorskip("SALib")
    cfg = SensitivityConfig(problem=COARSE, n_base=256, replicates=3, n_fast=128, oat_points=5, num_resamples=20,
                            check_points=16)
    r = run_study(cfg, tmp_path, isolate=False, progress=False, fsync=False)
    assert r.status == "completed"
    box = r.points["box-sobol"]["indices"]
    st = {x["variable"]: x["ST"] for x in box if x["output"] == "power_w"}
    # over the Table 1 box the frequency drives the power (S_T 0.63 at N = 16384); C_theta barely (0.004)
    assert st["f_hz"] > 0.3 and st["c_theta"] < 0.05
    for name in ("sobol_box.png", "sobol_optimum.png", "local_sensitivity.png", "one_at_a_time.png"):
        assert (tmp_path / name).is_file()
    assert len(box) == 32 and all(x["ST_conf"] > 0 and x["S1_conf"] > 0 for x in box)
    # the cross-check: 3 samples of 2N with seeds of their own, a different estimate
    check = r.points["box-check"]
    assert check["n_evaluations"] == 3 * 512 * 10 == 2 * r.points["box-sobol"]["n_evaluations"]
    assert [x["ST"] for x in check["indices"]] != [x["ST"] for x in box]
    report = (tmp_path / "report.md").read_text()
    assert report.count("Cross-check against an independent estimate from 3 samples of N = 512") == 2
    assert report.count("Cross-check against extended FAST") == 2
    assert all(r.points[k]["cpu_seconds"] > 0 for k in ("box-sobol", "optimum-check", "local"))
    csv = pd.read_csv(tmp_path / "sobol_indices.csv")
    assert sorted(set(csv["method"])) == ["check", "fast", "sobol"] and len(csv) == 2 * 3 * 32


@pytest.mark.slow
def test_mass_sweep_and_twist_tiny_runs(tmp_path):
    sweep = MassSweepConfig(masses_g=(10.0, 20.0, 60.0), problem={"space": "scaling-law", **COARSE}, budget=25,
                            n_sobol=64, n_starts=2)
    r = run_study(sweep, tmp_path / "sweep", isolate=False, progress=False, fsync=False)
    assert r.status == "completed" and len(r.points) == 3
    for p in r.points.values():
        assert p["objective"] <= min(p["optimiser"]["objective"], p["reference"]["objective"])
        assert p["outputs"]["slack_lift"] >= -1e-9
    assert "**Power law, every mass:** P* = " in (tmp_path / "sweep" / "report.md").read_text()
    twist = TwistConfig(**{k: v for k, v in sweep.to_dict().items() if k != "study"})
    # the twisted points are the sweep's (same labels and settings): copied, they are skipped
    import shutil

    shutil.copytree(tmp_path / "sweep" / "runs", tmp_path / "twist" / "runs")
    t = run_study(twist, tmp_path / "twist", isolate=False, progress=False, fsync=False)
    actions = {x["label"]: x["action"] for x in t.runs}
    assert actions == {**{mass_label(m): "skipped" for m in sweep.masses_g},
                       **{mass_label(m, "flat"): "started" for m in sweep.masses_g}}
    flat = t.points[mass_label(20.0, "flat")]
    assert flat["design"]["theta_root_deg"] == flat["design"]["theta_tip_deg"] and len(flat["u"]) == 7
    assert "saved [%]" in (tmp_path / "twist" / "report.md").read_text()


def test_the_docs_config_blocks_are_valid_study_configs():
    import re
    import tomllib

    from wingbo.jobs.studies import STUDIES

    text = (ROOT / "docs" / "studies.md").read_text()
    blocks = re.findall(r'^```toml title="([a-z-]+)\.toml"\n(.*?)^```', text, flags=re.S | re.M)
    assert {name for name, _ in blocks} == {"mass-sweep", "sensitivity", "robustness"}
    for name, block in blocks:
        cfg = STUDIES[name].config_cls.from_dict(tomllib.loads(block), source=name)
        assert cfg.study == name


def test_a_point_without_a_feasible_optimiser_result_reads_as_infinite():
    """wingbo's JSON stores inf as "inf": the sweep's table reads it back as a float."""
    from wingbo.jobs.studies.sweep import _number

    assert _number("inf") == math.inf and _number("-inf") == -math.inf and math.isnan(_number(None))
    assert _number(0.5) == 0.5
