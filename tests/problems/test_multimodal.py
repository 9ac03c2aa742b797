"""The multimodal problems with SCBO's constraints (``levy-10d``, ``michalewicz-5d``,
``styblinski-tang-8d``): BoTorch's values, the known unconstrained minima, Ackley-10's
constraints carried through the unit cube, and the stored reference optima (feasible, they
reproduce, and no feasible sample beats them)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from botorch.test_functions import synthetic
from scipy.optimize import minimize_scalar

from wingbo.problems.registry import make_problem, reference_optimum
from wingbo.problems.suites import (MULTIMODAL, SUITE, ConstrainedLevy, ConstrainedMichalewicz,
                                    ConstrainedStyblinskiTang)
from wingbo.sampling import sobol

BOXES = {"levy-10d": (synthetic.Levy, 10, -5.0, 10.0), "michalewicz-5d": (synthetic.Michalewicz, 5, 0.0, math.pi),
         "styblinski-tang-8d": (synthetic.StyblinskiTang, 8, -5.0, 10.0)}


def _t(rows) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.float64)


def test_registered_in_the_suite():
    assert set(MULTIMODAL) == set(BOXES) and set(MULTIMODAL) <= set(SUITE)
    for name, (_, d, lo, hi) in BOXES.items():
        p = make_problem(name)
        assert (p.dim, p.constraint_names) == (d, ("sum", "norm")) == (SUITE[name].dim, ("sum", "norm"))
        torch.testing.assert_close(p.raw_bounds, _t([[lo] * d, [hi] * d]))


@pytest.mark.parametrize("name", list(BOXES))
def test_values_are_botorchs_on_the_same_box(name):
    cls, d, lo, hi = BOXES[name]
    fn = cls(dim=d, bounds=[(lo, hi)] * d)
    p = make_problem(name)
    u = sobol(64, d, seed=2)
    out = p.evaluate(u)
    torch.testing.assert_close(out.objective, fn.evaluate_true(lo + (hi - lo) * u), rtol=1e-12, atol=0)
    assert out.objective.shape == (64,) and out.slacks.shape == (64, 2) and not out.failed.any()


def test_known_unconstrained_minima_are_infeasible():
    # Levy: 0 at x = 1; sum x = 10 > 0 violates the sum constraint, ||x|| = sqrt(10) < 5 does not
    levy = ConstrainedLevy()
    x = _t([[1.0] * 10])
    assert float(levy.evaluate_true(x)[0]) == pytest.approx(0.0, abs=1e-15)
    torch.testing.assert_close(levy.evaluate_slack_true(x)[0], _t([-10.0, 5.0 - 10 ** 0.5]))
    # Styblinski-Tang: -39.166166 d at x = -2.903534; ||x|| = 8.21 > 5 violates the norm constraint
    st = ConstrainedStyblinskiTang()
    x = _t([[-2.903534] * 8])
    assert float(st.evaluate_true(x)[0]) == pytest.approx(-39.166166 * 8, rel=1e-8)
    torch.testing.assert_close(st.evaluate_slack_true(x)[0], _t([8 * 2.903534, 5.0 - 2.903534 * 8 ** 0.5]))
    # Michalewicz, d = 2: BoTorch's listed minimiser and value; the sum constraint (mean x <= pi/3) fails
    m2 = ConstrainedMichalewicz(dim=2)
    x = _t([[2.20290552, 1.57079633]])
    assert float(m2.evaluate_true(x)[0]) == pytest.approx(-1.80130341, abs=1e-7)
    assert float(m2.evaluate_slack_true(x)[0, 0]) < 0


def test_michalewicz_5d_minimum_from_its_separable_terms():
    """Michalewicz is a sum of one-variable terms: the 5-D minimum is the sum of their minima
    (BoTorch's -4.687658), and its minimiser lies outside the feasible half ball."""
    m = ConstrainedMichalewicz()
    xs = np.linspace(0.0, math.pi, 20001)
    best = []
    for i in range(1, 6):
        term = lambda x, i=i: -math.sin(x) * math.sin(i * x * x / math.pi) ** 20  # noqa: E731
        x0 = xs[int(np.argmin([term(x) for x in xs]))]
        r = minimize_scalar(term, bounds=(max(x0 - 1e-3, 0.0), min(x0 + 1e-3, math.pi)), method="bounded",
                            options={"xatol": 1e-12})
        best.append(r.x)
    x = _t([best])
    assert float(m.evaluate_true(x)[0]) == pytest.approx(synthetic.Michalewicz(dim=5)._optimal_value, abs=1e-6)
    s = m.evaluate_slack_true(x)[0]
    assert float(x.mean()) > math.pi / 3 and float(s[0]) < 0


def test_constraints_are_ackley_10s_through_the_unit_cube():
    u = torch.rand(256, 10, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    levy, ackley = make_problem("levy-10d").evaluate(u), make_problem("ackley-10d").evaluate(u)
    torch.testing.assert_close(levy.slacks, ackley.slacks, rtol=1e-12, atol=1e-12)
    # Michalewicz's box [0, pi]: z = -5 + 15 x / pi; at x = pi/3 (z = 0) the sum slack is 0, the norm slack 5
    m = ConstrainedMichalewicz()
    x = _t([[math.pi / 3] * 5, [0.0] * 5, [math.pi / 3 + 0.1] + [math.pi / 3] * 4])
    s = m.evaluate_slack_true(x)
    torch.testing.assert_close(s[0], _t([0.0, 5.0]), atol=1e-12, rtol=0)
    torch.testing.assert_close(s[1], _t([25.0, 5.0 - 5.0 * 5 ** 0.5]))  # z = -5 everywhere
    torch.testing.assert_close(s[2], _t([-1.5 / math.pi, 5.0 - 1.5 / math.pi]))
    # slack >= 0 is feasible: the problem's flag agrees with BoTorch's is_feasible
    p = make_problem("michalewicz-5d")
    uu = sobol(512, 5, seed=1)
    out = p.evaluate(uu)
    assert torch.equal(out.feasible, (out.slacks >= 0).all(-1))
    assert torch.equal(out.feasible, m.is_feasible(p.to_box(uu), noise=False))
    assert 0 < int(out.feasible.sum()) < 512


def _feasible_samples(d: int, n: int, seed: int) -> torch.Tensor:
    """``n x d`` unit-cube points uniform in the feasible half ball ``||z|| <= 5, sum z <= 0``."""
    g = torch.Generator().manual_seed(seed)
    v = torch.randn(n, d, generator=g, dtype=torch.float64)
    z = 5.0 * v / v.norm(dim=-1, keepdim=True) * torch.rand(n, 1, generator=g, dtype=torch.float64) ** (1.0 / d)
    z = torch.where(z.sum(-1, keepdim=True) > 0, -z, z)
    return (z + 5.0) / 15.0


@pytest.mark.parametrize("name", list(BOXES))
def test_reference_optimum_is_feasible_and_unbeaten(name):
    ref = reference_optimum(name)
    p = make_problem(name)
    u = _t([ref.u])
    out = p.evaluate(u)
    assert bool(out.feasible[0]) and float(out.objective[0]) == pytest.approx(ref.value, rel=1e-12, abs=1e-14)
    # the stored box design gives the same value through BoTorch's function directly
    x = _t([[ref.x[c] for c in p.variable_names]])
    assert float(p.function.evaluate_true(x)[0]) == pytest.approx(ref.value, rel=1e-9, abs=1e-12)
    assert ref.scale == pytest.approx(abs(ref.value))
    samples = p.evaluate(_feasible_samples(p.dim, 20000, seed=7))
    assert bool(samples.feasible.all())
    assert float(samples.objective.min()) > ref.value


def test_multimodal_benchmark_config():
    from pathlib import Path

    from wingbo.jobs.benchmark import load_benchmark_config

    cfg = load_benchmark_config(Path(__file__).resolve().parents[2] / "experiments/configs/benchmark_multimodal.toml")
    assert cfg.problems == MULTIMODAL and cfg.seeds == tuple(range(10)) and cfg.budget == 100
    assert {"bo", "bo-grad", "optuna-gp", "cobyqa"} <= {m.method for m in cfg.methods}


@pytest.mark.slow
def test_benchmark_runs_them(tmp_path):
    """``wingbo benchmark`` runs the three problems and scores them against the stored optima."""
    import pandas as pd

    from wingbo.jobs.benchmark import benchmark_config_from_dict, run_benchmark

    cfg = benchmark_config_from_dict({"name": "t", "problems": list(MULTIMODAL), "methods": ["sobol"], "seeds": [0],
                                      "budget": 64, "checkpoints": [64]})
    res = run_benchmark(cfg, tmp_path / "out", progress=False, fsync=False, isolate=False)
    assert res.status == "completed" and not res.failed
    runs = pd.read_csv(tmp_path / "out" / "runs.csv").set_index("problem")
    for name in MULTIMODAL:
        ref = reference_optimum(name)
        row = runs.loc[name]
        if math.isfinite(row.best_objective):
            assert row.regret == pytest.approx((row.best_objective - ref.value) / ref.scale) and row.regret > 0
