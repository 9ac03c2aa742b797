"""The multi-objective suite (``wingbo.problems.mo_suites``): each problem's objectives and slacks are
BoTorch's (WeldedBeam's slacks turned to ">= 0 feasible"), its gradients are the finite
differences', its reference point is BoTorch's, and each stored front is feasible, non-dominated,
reproduces its hypervolume and dominates a dense quasi-random search."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from wingbo.optim.pareto import hypervolume, pareto_mask
from wingbo.problems.mo_suites import MO_SUITE, BoTorchMOProblem, stored_front
from wingbo.problems.registry import make_problem, problem_names, reference_optimum, suite_problem

#: name: (dim, objectives, constraints)
SHAPES = {"constrained-branin-currin": (2, 2, 1), "disc-brake": (4, 2, 4), "welded-beam-mo": (4, 2, 4),
          "osy": (6, 2, 6), "vehicle-safety": (5, 3, 0)}
NAMES = list(SHAPES)


def _u(d: int, n: int, seed: int = 0) -> torch.Tensor:
    return torch.quasirandom.SobolEngine(d, scramble=True, seed=seed).draw(n, dtype=torch.float64)


def test_the_registry_names_the_suite():
    assert problem_names()[-5:] == tuple(NAMES) == tuple(MO_SUITE)
    for name, (d, k, m) in SHAPES.items():
        p = make_problem(name)
        assert isinstance(p, BoTorchMOProblem)
        assert (p.dim, p.n_objectives, p.n_constraints) == (d, k, m)
        assert (suite_problem(name).dim, suite_problem(name).n_constraints) == (d, m)
        assert reference_optimum(name) is None  # its reference is max_hypervolume


@pytest.mark.parametrize("name", NAMES)
def test_objectives_and_slacks_are_botorchs(name):
    p = make_problem(name)
    f = p.function
    u = _u(p.dim, 32)
    x = f.bounds[0] + (f.bounds[1] - f.bounds[0]) * u
    out = p.evaluate(u)
    torch.testing.assert_close(out.objectives, f.evaluate_true(x), rtol=1e-12, atol=0)
    torch.testing.assert_close(out.objective, out.objectives[:, 0], rtol=0, atol=0)
    if p.n_constraints:
        sign = -1.0 if name == "welded-beam-mo" else 1.0  # BoTorch's WeldedBeam keeps pymoo's G <= 0
        torch.testing.assert_close(out.slacks, sign * f.evaluate_slack_true(x), rtol=1e-12, atol=0)
    assert bool(out.feasible.any()) and not bool(out.failed.any())
    assert p.hypervolume_reference == tuple(float(v) for v in f._ref_point)


def test_welded_beam_slacks_are_feasible_where_pymoo_says_so():
    """The classic welded-beam optimum (h, l, t, b) = (0.2444, 6.2187, 8.2915, 0.2444) (cost 2.38, its
    shear, bending and buckling limits active) is feasible within rounding; the thinnest beam is not."""
    p = make_problem("welded-beam-mo")
    lo, hi = p.function.bounds
    x = torch.tensor([[0.2444, 6.2187, 8.2915, 0.2444]], dtype=torch.float64)
    out = p.evaluate((x - lo) / (hi - lo))
    assert float(out.slacks.min()) > -1e-3 and out.objectives[0, 0].item() == pytest.approx(2.381, abs=2e-3)
    far = p.evaluate(torch.tensor([[0.0, 0.0, 0.0, 0.0]], dtype=torch.float64))  # the thinnest beam breaks
    assert not bool(far.feasible[0])


@pytest.mark.parametrize("name", NAMES)
def test_gradients_are_the_finite_differences(name):
    p = make_problem(name)
    u = torch.full((1, p.dim), 0.37, dtype=torch.float64) + 0.05 * torch.arange(p.dim, dtype=torch.float64)
    out = p.evaluate(u, with_gradients=True)
    assert out.objectives_grad.shape == (1, p.n_objectives, p.dim)
    h = 1e-6
    for j in range(p.dim):
        e = torch.zeros_like(u)
        e[0, j] = h
        hi, lo = p.evaluate(u + e), p.evaluate(u - e)
        fd = (hi.objectives - lo.objectives) / (2 * h)
        torch.testing.assert_close(out.objectives_grad[:, :, j], fd, rtol=1e-5, atol=1e-7)
        if p.n_constraints:
            torch.testing.assert_close(out.slack_grad[:, :, j], (hi.slacks - lo.slacks) / (2 * h), rtol=1e-5,
                                       atol=1e-7)


@pytest.mark.parametrize("name", NAMES)
def test_max_hypervolume_is_the_largest_known(name):
    p = make_problem(name)
    front = stored_front(name)
    assert front is not None, f"{name}: no stored front; run experiments/find_mo_fronts.py"
    botorch_hv = getattr(p.function, "_max_hv", None)
    assert front.botorch_max_hv == botorch_hv
    assert p.max_hypervolume == max(front.hypervolume, botorch_hv or -math.inf)
    if botorch_hv is not None:  # the check of the front procedure: within 1 % of BoTorch's value
        assert abs(front.hypervolume / botorch_hv - 1) < 1e-2
    assert p.max_hypervolume_source in (front.command, f"BoTorch's {type(p.function).__name__}._max_hv")


@pytest.mark.parametrize("name", NAMES)
def test_stored_front_is_feasible_non_dominated_and_reproduces_its_hypervolume(name):
    p = make_problem(name)
    front = stored_front(name)
    assert front.reference_point == p.hypervolume_reference
    assert front.command.startswith(f"python experiments/find_mo_fronts.py --problems {name} ")
    Y = torch.tensor(front.front, dtype=torch.float64)
    out = p.evaluate(torch.tensor(front.designs_u, dtype=torch.float64))
    assert bool(out.feasible.all())
    torch.testing.assert_close(out.objectives, Y, rtol=1e-12, atol=0)
    assert bool(pareto_mask(Y).all()) and bool((Y < torch.tensor(p.hypervolume_reference)).all())
    assert hypervolume(Y, p.hypervolume_reference) == pytest.approx(front.stored_hypervolume, rel=1e-12)
    # the stored points are a spread subset of the computed front: their hypervolume is a little below its
    assert 0.995 * front.hypervolume < front.stored_hypervolume <= front.hypervolume


@pytest.mark.parametrize("name", NAMES)
def test_stored_front_dominates_a_dense_search(name):
    """2^12 scrambled Sobol points reach less hypervolume than the stored front (and not nothing)."""
    p = make_problem(name)
    out = p.evaluate(_u(p.dim, 4096, seed=1))
    hv = hypervolume(out.objectives, p.hypervolume_reference, out.feasible)
    assert 0.0 < hv < stored_front(name).hypervolume
    assert np.isfinite(hv)
