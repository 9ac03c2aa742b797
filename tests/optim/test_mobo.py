"""mobo and mobo-grad (``wingbo.optim.mobo``): the known objectives and constraints are exact outputs
of the model, the acquisition's phases, the epsilon-constraint polish reaches the exact front
point, the options, the refusals. (Ask/tell, state round trips, seeds and the runner's resume:
the optimiser contract, ``test_contract.py``, over ``MULTI_OBJECTIVE``.)"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from wingbo.errors import ConfigError, OptionError
from wingbo.optim.mobo.model import build_model, layout_for
from wingbo.optim.mobo.polish import EpsilonView, ObjectivesMemo, exclusive_hypervolumes
from wingbo.optim.pareto import hypervolume
from wingbo.optim.registry import MULTI_OBJECTIVE, make_optimizer, missing_dependency, optimizer_class
from wingbo.optim.slsqp import SLSQPChain
from wingbo.problems.base import FunctionProblem, KnownConstraint, KnownObjective

from tests.optim.test_contract import Quad, QuadMO

FAST = {"num_restarts": 2, "raw_samples": 32, "mc_samples": 16, "acq_maxiter": 5, "warm_fit_maxiter": 10,
        "n_init": 4}


def _circle(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """f1 = x0^2 + x1^2, f2 = (x0 - 1)^2 + (x1 - 1)^2 (front: x0 = x1 = t, f1 = 2 t^2, f2 = 2 (1 - t)^2),
    the constraint x0 + x1 >= 0.4 (slack x0 + x1 - 0.4)."""
    return (torch.stack([x[:, 0] ** 2 + x[:, 1] ** 2, (x[:, 0] - 1) ** 2 + (x[:, 1] - 1) ** 2], -1),
            (x[:, 0] + x[:, 1] - 0.4).unsqueeze(-1))


def _circle_problem() -> FunctionProblem:
    return FunctionProblem(_circle, lower=[0, 0], upper=[1, 1], constraint_names=["sum"], name="circle",
                           objective_names=("f1", "f2"), hypervolume_reference=(2.2, 2.2))


#: the hypervolume of ``_circle``'s exact front at (2.2, 2.2): with f1 = 2 t^2 (t in [0.2, 1]),
#: the integral of (2.2 - 2 (1 - t)^2) 4 t dt, plus the strip 0.2 x 2.2 beyond f1 = 2
CIRCLE_HV = (0.4 + 16 / 3 - 2) - (0.4 * 0.2 ** 2 + 16 / 3 * 0.2 ** 3 - 2 * 0.2 ** 4) + 0.2 * 2.2


def _drive(opt, problem, n: int, q: int = 1) -> None:
    while opt.n_told < n:
        u = opt.ask(min(q, n - opt.n_told))
        opt.tell(u, problem.evaluate(u, with_gradients=opt.wants_gradients))


def test_registry_lists_both_methods_and_refuses_one_objective():
    assert MULTI_OBJECTIVE[:2] == ("mobo", "mobo-grad")
    assert all(optimizer_class(m).multi_objective for m in MULTI_OBJECTIVE if missing_dependency(m) is None)
    for method in ("mobo", "mobo-grad"):
        with pytest.raises(ConfigError, match=rf"^method '{method}' optimises several objectives; problem 'quad3' has "
                                              r"one: choose a single-objective method \(e.g. bo\)$"):
            make_optimizer(method, Quad())


def test_options_are_checked():
    with pytest.raises(OptionError, match=r"^method 'mobo': unknown option 'polish.every'"):
        make_optimizer("mobo", QuadMO(), **{"polish.every": 2})
    with pytest.raises(OptionError, match=r"^method 'mobo-grad': option polish.every='2': expected an integer$"):
        make_optimizer("mobo-grad", QuadMO(), **{"polish.every": "2"})
    with pytest.raises(ValueError, match=r"^polish.every must be >= 1, got 0$"):
        make_optimizer("mobo-grad", QuadMO(), **{"polish.every": 0})
    opt = make_optimizer("mobo-grad", QuadMO(), seed=1, **{"polish.every": 3, "mc_samples": 32})
    assert opt.cfg.mc_samples == 32 and opt.polish.cfg.every == 3 and opt.config()["polish"]["every"] == 3
    assert opt.wants_gradients and not make_optimizer("mobo", QuadMO()).wants_gradients
    assert opt.hypervolume_reference == (3.0, 2.0)  # the problem's


def test_raw_points_around_the_front_reach_optimize_acqf(monkeypatch):
    """``sample_around_front`` hands BoTorch's ``sample_around_best`` (with ``around_front_sigma``)
    to ``optimize_acqf``; off, only ``maxiter``; a sigma <= 0 is refused."""
    import botorch.optim

    from wingbo.optim.mobo.acquisition import optimize
    from wingbo.optim.mobo.config import MOBOConfig

    seen = []

    def fake(acq, bounds, q, num_restarts, raw_samples, sequential, options):
        seen.append(options)
        return torch.full((q, bounds.shape[1]), 0.5, dtype=torch.float64), torch.zeros(q, dtype=torch.float64)

    monkeypatch.setattr(botorch.optim, "optimize_acqf", fake)
    optimize(None, 3, 1, MOBOConfig(sample_around_front=True, around_front_sigma=0.05, acq_maxiter=7))
    optimize(None, 3, 1, MOBOConfig(sample_around_front=False, acq_maxiter=7))
    assert seen == [{"maxiter": 7, "sample_around_best": True, "sample_around_best_sigma": 0.05}, {"maxiter": 7}]
    with pytest.raises(ValueError, match=r"^around_front_sigma must be > 0, got 0.0$"):
        MOBOConfig(around_front_sigma=0.0)


def test_known_objective_and_constraint_are_exact_outputs_of_the_model():
    problem = QuadMO()
    opt = make_optimizer("mobo", problem, seed=0, **{**FAST, "n_init": 6})
    _drive(opt, problem, 6)  # the initial design: one fit below, no acquisition
    lay = opt.layout
    assert lay.n_gp == 2 and lay.modelled_objectives == (0,) and lay.modelled_slacks == (0,)
    assert lay.known_objectives == (1,) and lay.known_slacks == (1,)
    model, gp, lay, _Y = build_model(opt.data, lay, opt.cfg, problem.known_objectives, problem.known_constraints,
                                     None)
    X = torch.rand(5, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        post = model.posterior(X)
    torch.testing.assert_close(post.mean[:, lay.objective_cols[1]], X[:, 0] + 0.5 * X[:, 2], rtol=0, atol=1e-12)
    torch.testing.assert_close(post.mean[:, lay.slack_cols[1]], X[:, 2] - 0.2, rtol=0, atol=1e-12)
    assert float(post.variance[:, [lay.objective_cols[1], lay.slack_cols[1]]].abs().max()) == 0.0
    assert float(post.variance[:, lay.objective_cols[0]].min()) > 0  # the modelled one is a GP's


def test_layout_puts_modelled_outputs_first():
    lay = layout_for(3, 3, [KnownObjective(0, lambda u: u[..., 0])], [KnownConstraint(2, lambda u: u[..., 0])])
    assert lay.n_gp == 4 and lay.objective_cols == (4, 0, 1) and lay.slack_cols == (2, 3, 5)


def test_phases_feasibility_then_hypervolume_improvement():
    """A constraint that no initial point meets: the log probability of feasibility first, qLogNEHVI
    at the problem's reference point once a point is feasible."""

    def narrow(x):
        obj, _ = _circle(x)
        return obj, (0.05 - (x[:, 0] - 0.5).abs() - (x[:, 1] - 0.5).abs()).unsqueeze(-1)

    problem = FunctionProblem(narrow, lower=[0, 0], upper=[1, 1], constraint_names=["diamond"],
                              objective_names=("f1", "f2"), hypervolume_reference=(2.2, 2.2))
    opt = make_optimizer("mobo", problem, seed=0, **{**FAST, "n_init": 3})
    phases = []
    while not bool(opt.data.feasible.any()) and opt.n_told < 12:
        _drive(opt, problem, opt.n_told + 1)
        phases.append(opt.last_ask_info["phase"])
    assert phases[:3] == ["init"] * 3 and set(phases[3:]) == {"feasibility"} and bool(opt.data.feasible.any())
    opt.ask(1)
    assert opt.last_ask_info["phase"] == "hvi" and opt.last_ask_info["ref_point"] == [2.2, 2.2]
    assert math.isfinite(opt.last_ask_info["acq_value"])


def test_epsilon_levels_hold_with_equality_at_a_bound():
    """A start at the smallest f2 the box allows (f2 = x0 >= 0 at x0 = 0): the level f2 <= 0 is
    met with equality, so the chain lowers f1 = (x1 - 0.3)^2 at x0 = 0 instead of chasing an
    infeasible level."""

    def fn(x):
        return torch.stack([(x[:, 1] - 0.3) ** 2 + 0.1 * (1 - x[:, 0]), x[:, 0]], -1), (x[:, 1] + 1).unsqueeze(-1)

    problem = FunctionProblem(fn, lower=[0, 0], upper=[1, 1], constraint_names=["c"], objective_names=("f1", "f2"))
    x0 = np.array([0.0, 0.9])
    memo, x = ObjectivesMemo(2, 2, 1), x0
    for _ in range(30):
        u = torch.tensor(x[None], dtype=torch.float64)
        memo.add(u, problem.evaluate(u, with_gradients=True))
        step = SLSQPChain(tuple(x0), maxiter=100, ftol=1e-12, margin=1e-6, max_evals=30,
                          scale_slacks=True).replay(EpsilonView(memo, 0, [0.0], x0, 1e-6))
        if step.done:
            break
        x = step.x
    assert step.done and step.best_x[0] == 0.0 and abs(step.best_x[1] - 0.3) < 1e-5


def test_exclusive_hypervolumes():
    Y = torch.tensor([[1.0, 3.0], [2.0, 1.5], [3.0, 1.0]], dtype=torch.float64)
    # whole front 6.5; without each point in turn: 5.5, 5.0, 6.0
    assert hypervolume(Y, (4.0, 4.0)) == 6.5
    torch.testing.assert_close(exclusive_hypervolumes(Y, (4.0, 4.0)),
                               torch.tensor([1.0, 1.5, 0.5], dtype=torch.float64), rtol=0, atol=1e-12)


def test_epsilon_chain_reaches_the_exact_front_point():
    """From a feasible point off the front, min f1 s.t. f2 <= f2(x0): SLSQP on the view's gradients
    ends on the front (x0 = x1 = t with 2 (1 - t)^2 = f2(x0))."""
    problem = _circle_problem()
    memo = ObjectivesMemo(2, 2, 1)
    x0 = np.array([0.9, 0.3])
    eps = float(problem.evaluate(torch.tensor(x0[None])).objectives[0, 1])
    x = x0
    for _ in range(40):
        u = torch.tensor(x[None], dtype=torch.float64)
        memo.add(u, problem.evaluate(u, with_gradients=True))
        step = SLSQPChain(tuple(x0), maxiter=100, ftol=1e-12, max_evals=40,
                          scale_slacks=True).replay(EpsilonView(memo, 0, [eps]))
        if step.done:
            break
        x = step.x
    assert step.done
    t = 1 - math.sqrt(eps / 2)
    np.testing.assert_allclose(step.best_x, [t, t], atol=1e-5)
    assert abs(step.best - 2 * t * t) < 1e-8
    end = problem.evaluate(torch.tensor(step.best_x[None]))
    assert float(end.objectives[0, 1]) <= eps and bool(end.slacks.min() >= 0)


def test_mobo_grad_polishes_front_points_onto_the_exact_front():
    """The first chain ends at the exact front point of its level: the told feasible point of least
    f1 with f2 <= eps (to 1e-8) is (t, t), 2 (1 - t)^2 = eps; half the model-phase points are the polish's."""
    problem = _circle_problem()
    opt = make_optimizer("mobo-grad", problem, seed=0, **FAST)
    _drive(opt, problem, 18)
    chains = opt.polish.chains
    assert len(chains) >= 2 and chains[0].done and chains[0].reason.startswith("slsqp status 0")
    assert opt.polish.n_points == (opt.n_told - opt.n_init + 1) // 2
    u, Y, feas = opt.data.u, opt.data.objectives, opt.data.feasible
    eps = chains[0].eps[0]
    within = feas & (Y[:, 1] <= eps + 1e-8)  # the level holds with equality, to SLSQP's tolerance
    best = int(torch.nonzero(within).squeeze(-1)[torch.argmin(Y[within, 0])])
    t = 1 - math.sqrt(eps / 2)
    torch.testing.assert_close(u[best], torch.tensor([t, t], dtype=torch.float64), rtol=0, atol=1e-4)
    assert hypervolume(Y, (2.2, 2.2), feas) > 0.9 * CIRCLE_HV


@pytest.mark.slow  # about 4 s of CPU
def test_mobo_improves_on_its_initial_design():
    problem = _circle_problem()
    opt = make_optimizer("mobo", problem, seed=0, **{**FAST, "acq_maxiter": 50})
    _drive(opt, problem, 16)
    Y, feas = opt.data.objectives, opt.data.feasible
    hv_init = hypervolume(Y[:4], (2.2, 2.2), feas[:4])
    hv = hypervolume(Y, (2.2, 2.2), feas)
    assert hv > hv_init and hv > 0.9 * CIRCLE_HV
