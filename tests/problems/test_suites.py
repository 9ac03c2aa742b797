"""The benchmark suite: BoTorch's problems wrapped once (values and signs equal BoTorch's own),
SCBO's Ackley, the registry by name, the stored reference optima (they evaluate to what they
say, and two of them lie below BoTorch's quoted figures, as documented)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from wingbo.errors import ConfigError
from wingbo.problems.mo_suites import MO_SUITE
from wingbo.problems.registry import make_problem, parse_problem_list, problem_names, reference_optimum, suite_problem
from wingbo.problems.suites import HOVER_MO, SUITE, BoTorchProblem, ConstrainedAckley, reference_path
from wingbo.sampling import sobol

BOTORCH = {"pressure-vessel": "PressureVessel", "welded-beam": "WeldedBeamSO",
           "tension-compression-string": "TensionCompressionString", "speed-reducer": "SpeedReducer"}
NON_HOVER = [n for n in SUITE if SUITE[n].hover_spec is None]


def test_registry_names_and_errors():
    assert problem_names() == tuple(SUITE) + tuple(HOVER_MO) + tuple(MO_SUITE)  # the MO suite: test_mo_suites.py
    assert {"hover", "hover-10g", "hover-60g", "pressure-vessel", "welded-beam", "tension-compression-string",
            "speed-reducer", "ackley-10d", "levy-10d", "michalewicz-5d",
            "styblinski-tang-8d"} == set(SUITE) and set(HOVER_MO) == {"hover-mo"}
    with pytest.raises(ConfigError, match="unknown problem 'nope'; choose from hover"):
        make_problem("nope")
    with pytest.raises(ConfigError, match="takes no settings"):
        make_problem("welded-beam", n_span=4)
    with pytest.raises(ConfigError, match="named twice"):
        parse_problem_list("hover,hover")
    with pytest.raises(ConfigError, match="no problem named"):
        parse_problem_list(" , ")
    assert parse_problem_list("welded-beam, hover") == ("welded-beam", "hover")
    coarse = make_problem("hover-10g", n_span=4, n_time=8)
    assert coarse.spec.mass_g == 10.0 and coarse.spec.space == "scaling-law" and coarse.spec.n_span == 4


@pytest.mark.parametrize("name", NON_HOVER)
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_problem_shapes_and_gradients(name):
    p = make_problem(name)
    entry = suite_problem(name)
    assert (p.dim, p.n_constraints) == (entry.dim, entry.n_constraints)
    u = sobol(6, p.dim, seed=3)
    out = p.evaluate(u, with_gradients=True)
    assert out.objective.shape == (6,) and out.slacks.shape == (6, p.n_constraints)
    assert out.objective_grad.shape == (6, p.dim) and out.slack_grad.shape == (6, p.n_constraints, p.dim)
    assert set(p.design_columns(u)) == set(p.variable_names)
    if name == "pressure-vessel":  # x1, x2 are declared steps: rounded for objective and slacks alike
        assert torch.all(out.objective_grad[:, :2] == 0) and torch.all(out.slack_grad[:, :, :2] == 0)
    # autograd gradients w.r.t. the unit cube against central differences
    h = 1e-6
    i = 0
    for j in range(p.dim):
        if name == "pressure-vessel" and j < 2:  # a step variable: no derivative to check
            continue
        e = torch.zeros(1, p.dim, dtype=torch.float64)
        e[0, j] = h
        x = u[i:i + 1].clamp(2 * h, 1 - 2 * h)
        hi, lo = p.evaluate(x + e), p.evaluate(x - e)
        g = p.evaluate(x, with_gradients=True)
        fd_s = (hi.slacks - lo.slacks)[0] / (2 * h)
        torch.testing.assert_close(g.slack_grad[0, :, j], fd_s, rtol=1e-4, atol=1e-6 * (1 + fd_s.abs().max()))
        fd = float(hi.objective[0] - lo.objective[0]) / (2 * h)
        assert float(g.objective_grad[0, j]) == pytest.approx(fd, rel=1e-4, abs=1e-6 * (1 + abs(fd)))


@pytest.mark.parametrize("name", list(BOTORCH))
def test_values_and_slacks_are_botorchs_own(name):
    from botorch.test_functions import synthetic

    fn = getattr(synthetic, BOTORCH[name])()
    p = make_problem(name)
    assert isinstance(p, BoTorchProblem)
    torch.testing.assert_close(p.raw_bounds, fn.bounds.double())
    u = sobol(64, p.dim, seed=1)
    x = fn.bounds[0] + (fn.bounds[1] - fn.bounds[0]) * u
    for j, step in p.variable_steps.items():  # declared steps: BoTorch's function on the grid points
        x[:, j] = torch.round(x[:, j] / step) * step
    out = p.evaluate(u)
    ok = ~out.failed
    torch.testing.assert_close(out.objective[ok], fn.evaluate_true(x)[ok], rtol=1e-12, atol=0)
    torch.testing.assert_close(out.slacks[ok], fn.evaluate_slack_true(x)[ok], rtol=1e-12, atol=0)
    # the sign: BoTorch's is_feasible (slack >= 0) and ours agree on every point
    assert torch.equal(out.feasible[ok], fn.is_feasible(x, noise=False)[ok])


def test_scbo_ackley():
    f = ConstrainedAckley()
    assert f.dim == 10 and f.num_constraints == 2
    torch.testing.assert_close(f.bounds, torch.tensor([[-5.0] * 10, [10.0] * 10], dtype=torch.float64))
    x = torch.tensor([[1.0] * 10, [-1.0] * 10, [0.0] * 10], dtype=torch.float64)
    s = f.evaluate_slack_true(x)
    torch.testing.assert_close(s[:, 0], torch.tensor([-10.0, 10.0, 0.0], dtype=torch.float64))
    torch.testing.assert_close(s[:, 1], 5.0 - torch.tensor([10 ** 0.5, 10 ** 0.5, 0.0], dtype=torch.float64))
    assert f.evaluate_true(x)[2].abs() < 1e-12  # Ackley's minimum, feasible
    p = make_problem("ackley-10d")
    assert p.constraint_names == ("sum", "norm")


@pytest.mark.parametrize("name", list(SUITE))
def test_reference_optima_are_stored_and_reproduce(name):
    ref = reference_optimum(name)
    assert ref is not None, f"no reference optimum for {name} ({reference_path(name)})"
    assert ref.command.startswith("python experiments/find_")
    p = make_problem(name)
    out = p.evaluate(torch.as_tensor(ref.u, dtype=torch.float64).reshape(1, -1))
    assert bool(out.feasible[0])
    # hover's file predates the default n_fine = 4 (README: it moves P* at the optimum by 1.1e-7 relative)
    assert float(out.objective[0]) == pytest.approx(ref.value, rel=1e-6 if name == "hover" else 1e-9, abs=1e-12)
    assert ref.scale > 0 and ref.normalised_regret(ref.value) == 0.0
    assert set(ref.active_constraints) <= set(p.constraint_names)
    if name != "hover":
        doc = json.loads(reference_path(name).read_text())
        assert doc["date"] and doc["versions"] and doc["found_by"]
        # cross-checks agree: every candidate the script compared is no better than the reference
        assert all(c["objective"] >= ref.value - 1e-9 * max(abs(ref.value), 1.0) for c in doc["candidates"].values())


def test_botorch_quoted_optima_are_for_other_variants():
    """WeldedBeamSO's 1.728 is for another variant: in BoTorch's own function and bounds the
    project's reference optimum is lower (a feasible point, checked above)."""
    from botorch.test_functions.synthetic import PressureVessel, SpeedReducer, TensionCompressionString, WeldedBeamSO

    # with its declared steps pressure-vessel is Coello Coello's problem: BoTorch's figure, to its digits
    assert reference_optimum("pressure-vessel").value == pytest.approx(PressureVessel._optimal_value, rel=1e-4)
    assert reference_optimum("welded-beam").value < WeldedBeamSO._optimal_value - 0.1
    # the other two agree with BoTorch's figure (to its printed digits)
    assert reference_optimum("speed-reducer").value == pytest.approx(SpeedReducer._optimal_value, rel=1e-7)
    assert reference_optimum("tension-compression-string").value == pytest.approx(0.0126652, rel=1e-5)
    assert reference_optimum("tension-compression-string").value < TensionCompressionString._optimal_value
    ack = reference_optimum("ackley-10d")
    assert abs(ack.value) < 1e-12 and ack.scale == 1.0


def test_hover_reference_is_the_projects_file():
    ref = reference_optimum("hover")
    doc = json.loads(reference_path("hover").read_text())
    assert reference_path("hover").name == "reference_optimum.json"
    assert ref.value == doc["p_star_ref"] and ref.active_constraints == ("lift", "reynolds")
    for name in ("hover-10g", "hover-60g"):
        r = reference_optimum(name)
        assert "lift" in r.active_constraints and math.isfinite(r.value)


def test_failed_rows_are_marked():
    """A BoTorch function returning a non-finite value marks the row failed (NaN outcomes)."""
    from botorch.test_functions.synthetic import TensionCompressionString

    class Broken(TensionCompressionString):
        def _evaluate_true(self, X):
            f = super()._evaluate_true(X)
            return torch.where(X[..., 0] > 0.5, torch.full_like(f, float("nan")), f)

    p = BoTorchProblem(Broken(), "broken")
    out = p.evaluate(torch.tensor([[0.1, 0.5, 0.5], [0.9, 0.5, 0.5]], dtype=torch.float64), with_gradients=True)
    assert out.failed.tolist() == [False, True] and out.message(1) == "non-finite output"
    assert torch.isnan(out.slacks[1]).all() and torch.isnan(out.objective_grad[1]).all()
    assert np.isfinite(out.objective_grad[0].numpy()).all()
