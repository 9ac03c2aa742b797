"""The epsilon-constraint view of a multi-objective problem, the epsilon-constraint front sweep
on a problem with a known front, and the stored hover fronts."""

import json
import math

import numpy as np
import pytest
import torch

import itertools

from wingbo.optim.front import (best_subset_hypervolume, check_levels, epsilon_constraint_front, front_hypervolumes,
                                reference_point_of)
from wingbo.optim.pareto import hypervolume
from wingbo.problems.base import FunctionProblem, KnownObjective
from wingbo.problems.epsilon import EpsilonConstraintProblem
from wingbo.problems.fronts import front_path, reference_front
from wingbo.problems.hover import HoverProblem
from wingbo.problems.hover_spec import HoverSpec


def _toy(x):
    """f1 = x0, f2 = (1 - x0)^2 + x1^2 on [0, 1]^2; front f2 = (1 - f1)^2; x0 + x1 <= 1.5."""
    return torch.stack([x[:, 0], (1 - x[:, 0]) ** 2 + x[:, 1] ** 2], -1), (1.5 - x.sum(-1)).unsqueeze(-1)


class KnownToy(FunctionProblem):
    """The toy with its first objective declared known (closed-form in the unit cube)."""

    @property
    def known_objectives(self):
        return (KnownObjective(index=0, fn=lambda u: u[..., 0]),)


def toy():
    return KnownToy(_toy, [0, 0], [1, 1], constraint_names=["sum"], objective_names=["f1", "f2"], name="toy")


def test_epsilon_view_has_the_bound_as_a_relative_slack_with_its_gradient():
    view = EpsilonConstraintProblem(toy(), minimise=1, upper={0: 0.5})
    assert view.constraint_names == ("sum", "f1_le") and view.n_objectives == 1 and view.dim == 2
    o = view.evaluate(torch.tensor([[0.25, 0.5], [0.75, 0.0]], dtype=torch.float64), with_gradients=True)
    assert o.objective.tolist() == [0.5625 + 0.25, 0.0625]
    assert o.slacks[:, 1].tolist() == [0.5, -0.5]          # (0.5 - f1) / 0.5
    assert o.feasible.tolist() == [True, False]
    assert o.slack_grad[0, 1].tolist() == [-2.0, 0.0] and o.objective_grad[0].tolist() == [-1.5, 1.0]
    # a bound on a known objective is a known constraint (index after the problem's own)
    (known,) = [k for k in view.known_constraints if k.index == 1]
    assert known.fn(torch.tensor([0.25, 0.0], dtype=torch.float64)).item() == 0.5
    assert EpsilonConstraintProblem(toy(), minimise=0).known_objective.index == 0


def test_epsilon_view_refuses_bad_indices():
    with pytest.raises(ValueError, match="minimise must be an objective index in 0..1, got 2"):
        EpsilonConstraintProblem(toy(), minimise=2)
    with pytest.raises(ValueError, match="upper: objective index 0 is not one of 0..1 other than 0"):
        EpsilonConstraintProblem(toy(), minimise=0, upper={0: 1.0})
    with pytest.raises(ValueError, match="the level of objective 1 must be finite"):
        EpsilonConstraintProblem(toy(), minimise=0, upper={1: math.inf})


def test_sweep_traces_the_known_front_and_its_hypervolume():
    # min f2 s.t. f1 <= level: f2 = (1 - level)^2, a parabola in the level
    front = epsilon_constraint_front(toy(), minimise=1, constrain=0, n_levels=9, n_sobol=64, n_starts=1)
    F = front.front()  # (f2, f1)
    assert np.allclose(F[:, 0], (1 - F[:, 1]) ** 2, atol=1e-6)
    assert F[0, 1] == pytest.approx(0.0, abs=1e-6) and F[-1, 1] == pytest.approx(1.0, abs=1e-6)
    assert np.all(np.diff(F[:, 1]) > 0) and np.all(np.diff(F[:, 0]) < 0)
    assert front.reference_point == pytest.approx([1.1, 1.1], abs=1e-6)
    exact = 1.21 - 1.0 / 3.0  # the box less the area under the parabola
    assert front.hypervolume_points < front.hypervolume_trapezoid < exact < front.hypervolume_upper
    assert front.hypervolume_trapezoid == pytest.approx(exact, rel=5e-3)
    # Richardson's extrapolation over the evenly spaced levels is Simpson's rule: exact for a parabola
    assert front.hypervolume == pytest.approx(exact, rel=1e-6)
    checks = check_levels(toy(), front, [3, 6], seed=5, n_sobol=32, n_starts=2)
    assert all(abs(c["relative_difference"]) < 1e-6 for c in checks)


def test_front_hypervolumes_of_a_staircase_and_the_reference_rule():
    F = np.array([[2.0, 1.0], [1.0, 2.0]])
    assert reference_point_of(F) == pytest.approx([2.1, 2.1])
    hv = front_hypervolumes(F, [3.0, 3.0])
    assert hv["points"] == pytest.approx(3.0) and hv["upper"] == pytest.approx(4.0)
    assert hv["trapezoid"] == pytest.approx(3.5) and hv["hypervolume"] == hv["trapezoid"]  # too few for Richardson
    assert math.isnan(hv["trapezoid_half"])


def test_richardson_hypervolume_is_exact_for_a_parabolic_front_and_kept_off_a_kinked_one():
    # f1 = (1 - f2)^2 on 9 evenly spaced levels: Simpson's rule integrates a parabola exactly
    b = np.linspace(0.0, 1.0, 9)
    F = np.stack([(1 - b) ** 2, b], -1)
    hv = front_hypervolumes(F, [1.0, 1.0])
    assert hv["hypervolume"] == pytest.approx(1.0 - 1.0 / 3.0, rel=1e-12)
    assert hv["points"] < hv["trapezoid"] < hv["hypervolume"] < hv["upper"]
    # with fewer points, or a kink between the levels (the trapezoid rule then does not converge
    # at second order), the estimate is the trapezoid rule's
    five = front_hypervolumes(F[::2], [1.0, 1.0])
    assert five["hypervolume"] == five["trapezoid"]
    kinked = np.stack([np.maximum(1 - 2 * b, 0.3 * (1 - b)), b], -1)
    hv = front_hypervolumes(kinked, [1.0, 1.0])
    assert hv["hypervolume"] == hv["trapezoid"]


def test_best_subset_hypervolume_is_the_best_choice_of_grid_points():
    b = np.linspace(0.0, 1.0, 9)
    F = np.stack([1 - np.sqrt(b), b], -1)
    ref = [1.1, 1.1]
    best = best_subset_hypervolume(F, ref, [1, 2, 3], n_grid=9)  # the grid is the points themselves
    for k in (1, 2, 3):
        brute = max(hypervolume(torch.as_tensor(F[list(c)]), ref) for c in itertools.combinations(range(9), k))
        assert best[k] == pytest.approx(brute, rel=1e-12)
    assert best[1] < best[2] < best[3] < hypervolume(torch.as_tensor(F), ref)


def test_hover_takes_its_hypervolume_reference_from_the_stored_front():
    spec = HoverSpec(objectives=("power", "tip_radius"))
    doc = json.loads(front_path(spec.objectives).read_text())
    p = HoverProblem(spec)
    assert p.hypervolume_reference == tuple(doc["reference_point"]) and p.max_hypervolume == doc["hypervolume"]
    assert doc["objectives"] == list(p.objective_names) and doc["spec"] == spec.identity()
    assert reference_front(spec).front.shape == (len(doc["designs_u"]), 2)
    for other in (HoverSpec(objectives=("power", "tip_radius"), n_span=4),
                  HoverSpec(objectives=("power", "tip_radius"), mass_g=20.0),
                  HoverSpec(objectives=("tip_radius", "power")), HoverSpec()):
        q = HoverProblem(other)
        assert q.hypervolume_reference is None and q.max_hypervolume is None
    assert HoverProblem(spec, device="cpu", compile=True).max_hypervolume == doc["hypervolume"]


@pytest.mark.parametrize("second", ["tip_radius", "wing_mass", "frequency"])
def test_stored_hover_front_is_monotone_and_its_designs_give_its_values(second):
    spec = HoverSpec(objectives=("power", second))
    front = reference_front(spec)
    F = front.front.numpy()
    assert np.all(np.diff(F[:, 1]) > 0) and np.all(np.diff(F[:, 0]) <= 0)
    o = HoverProblem(spec).evaluate(front.designs_u[::10])
    assert o.feasible.all()
    assert torch.allclose(o.objectives, front.front[::10], rtol=1e-12, atol=0)
    assert front.doc["max_check_relative_difference"] < 1e-6
    assert front.command.startswith("python experiments/compute_reference_fronts.py --objectives ")
    assert HoverProblem(spec).max_hypervolume == front.hypervolume
    # the P* end of every front is the one-objective optimum
    assert F[-1, 0] == pytest.approx(0.0232580700, rel=1e-7)
    doc = front.doc
    assert doc["hypervolume_points"] < doc["hypervolume_trapezoid"] <= doc["hypervolume"] < doc["hypervolume_upper"]
    assert front_hypervolumes(F, front.reference_point)["hypervolume"] == doc["hypervolume"]
    best = [doc["best_hypervolume_of_k_points"][k] for k in ("10", "20", "30", "50", "100")]
    assert all(a < b for a, b in zip(best, best[1:])) and best[-1] < doc["hypervolume"]
    # the reference point: the front's nadir moved out by 10 % of its range
    lo, hi = F.min(0), F.max(0)
    assert front.reference_point == pytest.approx(tuple(hi + 0.1 * (hi - lo)), rel=1e-12)


def test_the_registry_names_the_hover_front_problem():
    from wingbo.problems.registry import make_problem, problem_names, reference_optimum

    p = make_problem("hover-mo")
    assert "hover-mo" in problem_names() and reference_optimum("hover-mo") is None
    assert p.objective_names == ("p_star_w_per_g", "tip_radius_mm")
    assert p.max_hypervolume == reference_front(p.spec).hypervolume
    coarse = make_problem("hover-mo", n_span=4, n_time=8)  # another model: no stored front
    assert coarse.n_objectives == 2 and coarse.max_hypervolume is None
