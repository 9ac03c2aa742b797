"""Constrained Bayesian optimisation (BoTorch/GPyTorch) in ask/tell form (determinism and the
state round trip: the optimiser contract, ``test_contract.py``)."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from wingbo.optim.bo import BayesianOptimizer, BOConfig, GradientBayesianOptimizer
from wingbo.optim.bo.acquisition import botorch_constraints
from wingbo.optim.bo.model import FIT_JITTERS, bilog
from wingbo.optim.bo.strategies import AskState
from wingbo.optim.registry import make_optimizer
from wingbo.problems.base import FunctionProblem, KnownConstraint, Outcome, Problem
from wingbo.sampling import sobol

# cheap acquisition settings: the tests check behaviour, not performance
FAST = dict(num_restarts=2, raw_samples=64, mc_samples=32, warm_fit_maxiter=10)


class Toy(Problem):
    """min (x0-1)^2 + (x1-1)^2 + (x2-0.5)^2  s.t.  x0 + x1 <= 1 (modelled), x2 >= 0.2 (known).

    Optimum x* = (0.5, 0.5, 0.5), f* = 0.5. Autograd gradients on request.
    """

    name = "toy"
    dim = 3
    constraint_names = ("sum", "x2")

    @staticmethod
    def known(u: torch.Tensor) -> torch.Tensor:
        return u[..., 2] - 0.2

    @property
    def known_constraints(self):
        return (KnownConstraint(1, self.known),)

    def _evaluate(self, u: torch.Tensor, with_gradients: bool) -> Outcome:
        x = u.detach().clone().requires_grad_(with_gradients)
        with torch.set_grad_enabled(with_gradients):
            f = (x[:, 0] - 1) ** 2 + (x[:, 1] - 1) ** 2 + (x[:, 2] - 0.5) ** 2
            s = torch.stack([1.0 - x[:, 0] - x[:, 1], self.known(x)], -1)
        og = sg = None
        if with_gradients:
            og = torch.autograd.grad(f.sum(), x, retain_graph=True)[0]
            sg = torch.stack([torch.autograd.grad(s[:, j].sum(), x, retain_graph=True)[0] for j in range(2)], 1)
        return Outcome(f.detach(), s.detach(), torch.zeros(u.shape[0], dtype=torch.bool),
                       objective_grad=og, slack_grad=sg)


F_STAR = 0.5


def _run(opt, problem, budget, q=1):
    while opt.n_told < budget:
        u = opt.ask(min(q, budget - opt.n_told))
        opt.tell(u, problem.evaluate(u, with_gradients=opt.wants_gradients))
    return opt


def _best(obj, feasible):
    return float(obj[feasible].min()) if feasible.any() else float("inf")


@pytest.mark.slow  # 3 seeds of BO and Sobol
def test_bo_beats_sobol_at_equal_budget_across_seeds():
    p, budget = Toy(), 15
    bo_regret, sobol_regret = [], []
    for seed in range(3):
        opt = _run(BayesianOptimizer.from_problem(p, seed=seed, n_init=8, **FAST), p, budget)
        bo_regret.append(opt.data.best_feasible()[1] - F_STAR)
        out = p.evaluate(sobol(budget, p.dim, seed=seed))
        sobol_regret.append(_best(out.objective, out.feasible) - F_STAR)
    wins = sum(b < s for b, s in zip(bo_regret, sobol_regret))
    assert wins == 3, (bo_regret, sobol_regret)
    assert sorted(bo_regret)[1] < 0.5 * sorted(sobol_regret)[1]


@pytest.mark.parametrize("trust_region, phase", [(True, "feasibility-tr"), (False, "feasibility")])
def test_all_infeasible_start_uses_the_feasibility_phase(trust_region, phase):
    # feasible only in the box [0.86, 0.94]^2 (0.64 % of the square); by default (SCBO) the
    # feasibility search keeps a trust region around the least-violating point
    def fn(x):
        return x.sum(-1), torch.stack([0.04 - (x[:, 0] - 0.9).abs(), 0.04 - (x[:, 1] - 0.9).abs()], -1)

    p = FunctionProblem(fn, [0, 0], [1, 1], constraint_names=["a", "b"])
    opt = BayesianOptimizer.from_problem(p, seed=0, n_init=5, trust_region=trust_region, **FAST)
    _run(opt, p, 5)
    assert not opt.data.feasible.any()
    u = opt.ask(1)
    assert u.shape == (1, 2) and bool(((u >= 0) & (u <= 1)).all())
    assert opt.last_ask_info["phase"] == phase
    assert opt.last_ask_info["acq_value"] < 0.0  # log probability of feasibility


def test_failed_gp_fit_falls_back_to_sobol_and_records_it(monkeypatch):
    from linear_operator.utils.errors import NotPSDError

    p = Toy()
    opt = _run(BayesianOptimizer.from_problem(p, seed=0, n_init=6, **FAST), p, 6)
    calls = []

    def broken(X, Y, cfg, warm=None):
        calls.append(warm is not None)
        raise NotPSDError("forced failure")

    monkeypatch.setattr("wingbo.optim.bo.proposal.fit_gp", broken)
    u = opt.ask(1)
    info = opt.last_ask_info
    assert info["fallback"] == "sobol" and "NotPSDError" in info["reason"]
    assert info["fit_attempts"] == 1 + len(FIT_JITTERS) == len(calls)
    assert u.shape == (1, 3) and bool(((u >= 0) & (u <= 1)).all())
    opt.tell(u, p.evaluate(u))  # the run goes on
    monkeypatch.undo()
    opt.ask(1)
    assert "fallback" not in opt.last_ask_info


@pytest.mark.slow  # about 3.5 s: a greedy batch of 3 (the contract tests ask batches in the quick tier)
def test_q_points_are_distinct():
    p = Toy()
    opt = _run(BayesianOptimizer.from_problem(p, seed=1, n_init=6, **FAST), p, 6)
    u = opt.ask(3)
    assert u.shape == (3, 3)
    assert torch.cdist(u, u).add(torch.eye(3)).min() > 1e-6
    assert torch.cdist(u, opt.data.u).min() > 1e-8
    assert [i["phase"] for i in opt.last_ask_info["points"]] == ["tr"] * 3


def test_init_design_then_mixed_ask():
    p = Toy()
    opt = BayesianOptimizer.from_problem(p, seed=0, n_init=5, init_design="slhd", **FAST)
    assert torch.equal(opt.initial_design(), opt.initial_design())
    u = opt.ask(4)
    assert opt.last_ask_info["phase"] == "init"
    opt.tell(u, p.evaluate(u))
    u = opt.ask(2)  # one init point left + one BO point
    assert [i["phase"] for i in opt.last_ask_info["points"]][0] == "init"


@pytest.mark.slow  # about 5 s; the quick tier's bo-grad cases are in test_contract.py
def test_gradient_variant_polishes_to_the_optimum_and_resumes():
    p = Toy()
    opt = GradientBayesianOptimizer.from_problem(p, seed=0, n_init=6, **FAST)
    assert opt.wants_gradients and opt.name == "bo-grad"
    _run(opt, p, 14)
    phases = []
    best = opt.data.best_feasible()
    assert best is not None and best[1] - F_STAR < 1e-6
    # state round trip in the middle of a polish chain
    opt2 = GradientBayesianOptimizer.from_problem(p, seed=0, n_init=6, **FAST)
    _run(opt2, p, 8)
    buf = io.BytesIO()
    torch.save(opt2.state_dict(), buf)
    buf.seek(0)
    opt3 = GradientBayesianOptimizer.from_problem(p, seed=0, n_init=6, **FAST)
    opt3.load_state_dict(torch.load(buf, weights_only=False))
    for _ in range(2):
        ua, ub = opt2.ask(1), opt3.ask(1)
        phases.append(opt2.last_ask_info["phase"])
        assert torch.equal(ua, ub)
        out = p.evaluate(ua, with_gradients=True)
        opt2.tell(ua, out)
        opt3.tell(ub, out)
    assert "polish" in phases


def test_sign_convention_and_bilog():
    cons = botorch_constraints([1], [2.0])
    Y = torch.tensor([[0.0, 4.0], [0.0, -4.0]])
    assert cons[0](Y).tolist() == [-2.0, 2.0]  # slack 4 >= 0 feasible -> c <= 0
    y = torch.tensor([-3.0, 0.0, 3.0])
    assert torch.equal(torch.sign(bilog(y)), torch.sign(y))


def test_config_validation_and_options():
    with pytest.raises(ValueError, match="init_design must be one of"):
        BOConfig.from_options(init_design="halton")
    with pytest.raises(ValueError, match="tr_length_min <= tr_length_init"):
        BOConfig.from_options(tr_length_init=1e-3)
    with pytest.raises(TypeError, match="unexpected option 'nonsense'"):
        BayesianOptimizer.from_problem(Toy(), seed=0, nonsense=1)
    cfg = BOConfig.from_options(n_init=7, tr_length_min=0.01, eta=0.1)
    assert (cfg.design.n_init, cfg.trust_region.tr_length_min, cfg.acquisition.eta) == (7, 0.01, 0.1)
    assert BOConfig.from_options(**cfg.options()) == cfg
    assert BayesianOptimizer.from_problem(Toy(), seed=0)._modelled == (0,)  # the known constraint is not modelled


@pytest.mark.slow  # two short bo-grad runs
def test_bo_grad_declares_convergence_at_a_kkt_point_and_the_runner_stops(tmp_path):
    """min (x0 - 0.7)^2 + (x1 - 0.6)^2 + (x2 - 0.2)^2 s.t. x0 + x1 <= 1 in [0, 1]^3: the optimum is
    (0.55, 0.45, 0.2) with the constraint active; FunctionProblem's autograd gradients feed the polish."""
    from wingbo.records import read_metadata
    from wingbo.runner import run
    from wingbo.termination import Converged

    def fn(x):
        f = (x[:, 0] - 0.7) ** 2 + (x[:, 1] - 0.6) ** 2 + (x[:, 2] - 0.2) ** 2
        return f, (1.0 - x[:, 0] - x[:, 1]).unsqueeze(-1)

    problem = FunctionProblem(fn, lower=[0, 0, 0], upper=[1, 1, 1], constraint_names=["sum"])
    opt = make_optimizer("bo-grad", problem, seed=0, n_init=6, **FAST)
    s = run(problem, opt, 80, tmp_path / "c", stop=[Converged()], progress=False, fsync=False)
    assert s.stop_reason.startswith("converged: the polish ended at a KKT point") and s.n_evaluations < 80
    assert "active: constraint 0" in s.stop_reason
    assert s.best_objective == pytest.approx(0.045, rel=1e-6)
    np.testing.assert_allclose(s.best_u, [0.55, 0.45, 0.2], atol=1e-5)
    assert read_metadata(tmp_path / "c")["stop_reason"] == s.stop_reason
    # the same run without the stop rule goes on: the collapsed trust region restarts
    opt2 = make_optimizer("bo-grad", problem, seed=0, n_init=6, **FAST)
    s2 = run(problem, opt2, s.n_evaluations + 3, tmp_path / "d", progress=False, fsync=False)
    assert s2.n_evaluations == s.n_evaluations + 3 and opt2.convergence is None


def test_kkt_check_on_known_points():
    from wingbo.optim.slsqp import kkt_check

    # min x0 + x1 s.t. slack x0 - 0.5 >= 0 (active at x0 = 0.5) and x1 >= 0 (a bound, active)
    c = kkt_check(np.array([0.5, 0.0]), np.array([1.0, 1.0]), np.array([0.0]), np.array([[1.0, 0.0]]))
    assert c.satisfied(1e-12) and c.active_constraints == (0,) and c.active_bounds == ((1, "lower"),)
    assert c.multipliers == pytest.approx((1.0, 1.0))
    # the wrong side: moving x1 up lowers f, nothing holds it
    c = kkt_check(np.array([0.5, 0.5]), np.array([1.0, -1.0]), np.array([0.0]), np.array([[1.0, 0.0]]))
    assert not c.satisfied(1e-3) and c.residual == pytest.approx(np.sqrt(0.5), rel=1e-9)
    assert c.describe().startswith("stationarity residual 7.1e-01; active: constraint 0")


def _symmetric_toy() -> FunctionProblem:
    """f = (x0 - 0.3)^2 + (x1 - 0.4)^2 + (x2^2 - 0.5)^2 subject to x0 + x1 <= 1: every output's
    x2-partial is exactly 0 on the plane x2 = 0, a saddle (f* = 0 at x2 = 1/sqrt(2))."""

    def fn(x):
        f = (x[:, 0] - 0.3) ** 2 + (x[:, 1] - 0.4) ** 2 + (x[:, 2] ** 2 - 0.5) ** 2
        return f, (1.0 - x[:, 0] - x[:, 1]).unsqueeze(-1)

    return FunctionProblem(fn, lower=[0, 0, 0], upper=[1, 1, 1], constraint_names=["sum"])


@pytest.mark.parametrize("nudge", [0.01, 0.0])
def test_polish_chain_starts_off_a_symmetry_plane(nudge):
    """A chain whose start lies on a plane where every partial in x2 is exactly 0 is moved
    ``nudge`` off it first (its first ask, with ``nudged`` in the ask info) and reaches the
    optimum; without the nudge SLSQP never moves x2 and ends at the slice's saddle."""
    problem = _symmetric_toy()
    opt = make_optimizer("bo-grad", problem, seed=0, **{"polish.nudge": nudge})
    polish, data = opt.strategies[0], opt.data

    def tell(u):
        opt.tell(u, problem.evaluate(u, with_gradients=True))

    tell(torch.tensor([[0.5, 0.5, 0.0], [0.9, 0.9, 0.5], [0.1, 0.2, 0.0]], dtype=torch.float64))
    asked, infos = [], []
    for _ in range(60):
        points, info = polish.propose(AskState(opt, 1))
        if not points:
            break
        asked.append(points[0])
        infos.append(info[0])
        tell(points[0].reshape(1, 3))
    chain = polish.chains[0]
    assert chain.done and len(polish.chains) == 1
    best = data.best_feasible()
    if nudge:
        assert chain.nudged == (2,) and chain.x0 == (0.5, 0.5, 0.01)
        assert asked[0].tolist() == [0.5, 0.5, 0.01] and infos[0]["nudged"] == [2]
        assert all("nudged" not in i for i in infos[1:])
        assert best[1] == pytest.approx(0.0, abs=1e-7)
        assert float(data.u[best[0], 2]) == pytest.approx(2 ** -0.5, abs=1e-3)
    else:
        assert chain.nudged == () and chain.x0 == (0.5, 0.5, 0.0)
        assert all(float(u[2]) == 0.0 for u in asked)  # the chain never left the plane
        assert best[1] == pytest.approx(0.25, abs=1e-7)


def test_polish_nudge_must_be_below_half():
    from wingbo.optim.bo.strategies import PolishConfig

    with pytest.raises(ValueError, match=r"0 <= nudge < 0.5"):
        PolishConfig(nudge=0.5)
