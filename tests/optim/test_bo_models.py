"""BO's model side: the cached posterior and the analytic acquisition on it (the same numbers as
BoTorch's), the scaled bilog of the modelled slacks, the acquisition under hard known
constraints, the trust region while nothing is feasible."""

from __future__ import annotations


import numpy as np
import pytest
import torch

from wingbo.optim.base import ObservedData
from wingbo.optim.bo import BayesianOptimizer
from wingbo.optim.bo.acquisition import make_acquisition
from wingbo.optim.bo.config import AcquisitionConfig, ModelConfig, TrustRegionConfig
from wingbo.optim.bo.model import FastPosterior, bilog, fit_gp, slack_scale, training_data
from wingbo.optim.registry import make_optimizer
from wingbo.problems.base import FunctionProblem, Outcome

from tests.optim.test_bo import FAST, Toy, _run


def _model(n: int = 30, k: int = 3, seed: int = 0, **options):
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, 4, dtype=torch.float64, generator=g) * 0.8 + 0.1
    Y = torch.stack([X.sum(-1).sin(), X[:, 0] - X[:, 1] ** 2, X.prod(-1) - 0.01], -1)[:, :k]
    return fit_gp(X, Y, ModelConfig(**options)), g


@pytest.mark.parametrize("k", [1, 3])
def test_fast_posterior_matches_botorch(k):
    model, g = _model(k=k)
    T = torch.rand(11, 4, dtype=torch.float64, generator=g)
    post = model.posterior(T.unsqueeze(-2))
    mean, var = FastPosterior(model)(T)
    np.testing.assert_allclose(mean.numpy(), post.mean.detach().reshape(11, k).numpy(), rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(var.numpy(), post.variance.detach().reshape(11, k).numpy(), rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("feasibility", [False, True])
def test_fast_analytic_acquisition_matches_botorch(feasibility):
    from botorch.acquisition.analytic import LogConstrainedExpectedImprovement, LogProbabilityOfFeasibility

    model, g = _model(k=3)
    T = torch.rand(9, 1, 4, dtype=torch.float64, generator=g)
    ours = make_acquisition(model, AcquisitionConfig(), feasibility, [1.0, 1.0], [], [], 0, None,
                            best_f=0.4)
    bounds = {1: (0.0, None), 2: (0.0, None)}  # our slack >= 0 in the analytic functions' form
    ref = (LogProbabilityOfFeasibility(model, bounds) if feasibility else
           LogConstrainedExpectedImprovement(model, 0.4, 0, bounds, maximize=False))
    a, b = ours(T).detach(), ref(T).detach()
    np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-6, atol=1e-8)
    # and its gradient (what the optimiser of the acquisition follows)
    X = T.clone().requires_grad_(True)
    ours(X).sum().backward()
    Xr = T.clone().requires_grad_(True)
    ref(Xr).sum().backward()
    np.testing.assert_allclose(X.grad.numpy(), Xr.grad.numpy(), rtol=1e-5, atol=1e-8)


def test_scaled_bilog_is_unit_free_and_keeps_the_sign():
    s = torch.tensor([-3e4, -10.0, 0.0, 5.0, 2e3], dtype=torch.float64)
    d = ObservedData(1, 1)
    d.add(torch.zeros(5, 1, dtype=torch.float64), Outcome(torch.ones(5, dtype=torch.float64), s.unsqueeze(-1),
                                                          torch.zeros(5, dtype=torch.bool)))
    y = training_data(d, (0,), False).Y[:, 1]
    assert torch.equal(torch.sign(y), torch.sign(s))
    torch.testing.assert_close(y, bilog(s / slack_scale(s)))
    d2 = ObservedData(1, 1)  # the same slack in other units: the same model targets
    d2.add(torch.zeros(5, 1, dtype=torch.float64), Outcome(torch.ones(5, dtype=torch.float64), 1e-3 * s.unsqueeze(-1),
                                                           torch.zeros(5, dtype=torch.bool)))
    torch.testing.assert_close(training_data(d2, (0,), False).Y[:, 1], y)


def _data(objective, slack):
    d = ObservedData(1, 1)
    n = len(objective)
    d.add(torch.zeros(n, 1, dtype=torch.float64),
          Outcome(torch.tensor(objective, dtype=torch.float64), torch.tensor(slack, dtype=torch.float64)[:, None],
                  torch.zeros(n, dtype=torch.bool)))
    return d


def test_log_floor_keeps_the_log_when_only_infeasible_values_are_not_positive():
    # slack < 0: infeasible; the zero and the negative value are floored at 1e-3 x 0.5
    d = _data([4.0, 0.0, 0.5, -2.0, 2.0], [1.0, -1.0, -1.0, -1.0, 1.0])
    t = training_data(d, (), True)
    assert t.log_objective and t.n_floored == 2
    expected = torch.log(torch.tensor([4.0, 5e-4, 0.5, 5e-4, 2.0], dtype=torch.float64))
    torch.testing.assert_close(t.Y[:, 0], expected)
    # a feasible value <= 0: the log would be wrong where it matters, so it stays off
    f = training_data(_data([4.0, 0.0, 0.5], [1.0, 1.0, -1.0]), (), True)
    assert not f.log_objective and f.n_floored == 0
    # all positive: the plain log, nothing floored
    a = training_data(_data([4.0, 0.5], [1.0, -1.0]), (), True)
    assert a.log_objective and a.n_floored == 0
    torch.testing.assert_close(a.Y[:, 0], torch.log(torch.tensor([4.0, 0.5], dtype=torch.float64)))


def test_bo_reports_the_floored_log_in_its_ask_info():
    class ZeroBelow(Toy):  # the objective is 0 wherever x0 < 0.3 (infeasible there, as on the wing at f = 0)
        def _evaluate(self, u, with_gradients):
            out = super()._evaluate(u, with_gradients)
            zero = u[:, 0] < 0.3
            slacks = out.slacks.clone()
            slacks[zero, 0] = -1.0
            return Outcome(torch.where(zero, torch.zeros_like(out.objective), out.objective.abs() + 0.1), slacks,
                           out.failed)

    problem = ZeroBelow()
    opt = _run(BayesianOptimizer.from_problem(problem, seed=0, **FAST), problem, 8)
    assert bool((opt.data.objective == 0).any())
    opt.ask(1)
    assert opt.last_ask_info["log_objective"].endswith("non-positive values floored")


def test_trust_region_while_nothing_is_feasible_is_centred_on_the_least_violation():
    def fn(x):  # feasible only near (0.9, 0.9)
        return x.sum(-1), torch.stack([0.04 - (x[:, 0] - 0.9).abs(), 0.04 - (x[:, 1] - 0.9).abs()], -1)

    p = FunctionProblem(fn, [0, 0], [1, 1], constraint_names=["a", "b"])
    opt = _run(BayesianOptimizer.from_problem(p, seed=0, n_init=5, **FAST), p, 5)
    assert not opt.data.feasible.any()
    v = opt._violation()
    u = opt.ask(1)
    info = opt.last_ask_info
    assert info["phase"] == "feasibility-tr" and info["tr_length"] == opt.cfg.trust_region.tr_length_init
    center = opt.data.u[int(torch.argmin(v))]
    assert float((u[0] - center).abs().max()) <= opt.cfg.trust_region.tr_length_max  # inside a box around it
    opt.tell(u, p.evaluate(u))
    assert opt.trust_region.violation is not None


def test_trust_region_halves_at_once_after_a_non_improving_near_duplicate():
    from wingbo.optim.bo.trust_region import TrustRegion

    cfg = TrustRegionConfig(tr_duplicate_tol=1e-5)
    tr = TrustRegion(cfg.tr_length_init)
    tr.update(cfg, 4, 1.0, True)  # the first best
    tr.update(cfg, 4, 1.0, True)  # a plain failure: 1 of ceil(max(4, d) / q) = 4
    assert (tr.length, tr.failure) == (cfg.tr_length_init, 1)
    tr.update(cfg, 4, 1.0, True, near_duplicate=True)
    assert (tr.length, tr.failure) == (cfg.tr_length_init / 2, 0)
    tr.update(cfg, 4, 0.5, True, near_duplicate=True)  # an improvement is a success all the same
    assert (tr.length, tr.success) == (cfg.tr_length_init / 2, 1)
    assert TrustRegion.from_state_dict(tr.state_dict()) == tr


def test_near_duplicate_is_measured_against_the_earlier_points():
    p = Toy()
    opt = _run(BayesianOptimizer.from_problem(p, seed=0, n_init=6, **FAST), p, 6)  # default tol 1e-4
    last = opt.data.u[-1:]
    opt.tell(last + 1e-5, p.evaluate(last + 1e-5))
    assert opt._near_duplicate(opt.data.u[-1:], ["tr"])
    assert not opt._near_duplicate(opt.data.u[-1:], ["init"])
    far = torch.full((1, p.dim), 0.123456, dtype=torch.float64)
    opt.tell(far, p.evaluate(far))
    assert not opt._near_duplicate(far, ["tr"])
    off = _run(BayesianOptimizer.from_problem(p, seed=0, n_init=6, tr_duplicate_tol=None, **FAST), p, 6)
    off.tell(last + 1e-7, p.evaluate(last + 1e-7))
    assert not off._near_duplicate(off.data.u[-1:], ["tr"])
    with pytest.raises(ValueError, match="tr_duplicate_tol must be > 0"):
        TrustRegionConfig(tr_duplicate_tol=0.0)


def test_the_feasibility_region_restarts_at_its_own_floor():
    """While nothing is feasible (the best is None, the violation plays its part) the region
    restarts once its side falls below ``tr_infeasible_length_min``; once a point is feasible
    it halves on down to ``tr_length_min``."""
    from wingbo.optim.bo.trust_region import TrustRegion

    cfg = TrustRegionConfig(tr_failure_tol=1, tr_length_init=0.8, tr_infeasible_length_min=0.2)
    tr = TrustRegion(0.8)
    tr.update(cfg, 2, None, True, new_violation=1.0)  # the first violation
    lengths = []
    for _ in range(3):  # no improvement in the violation: 0.8 -> 0.4 -> 0.2 -> (0.1) restart
        tr.update(cfg, 2, None, True, new_violation=1.0)
        lengths.append(tr.length)
    assert lengths == [0.4, 0.2, 0.8] and tr.restarts == 1
    feasible = TrustRegion(0.8)
    for _ in range(4):
        feasible.update(cfg, 2, 1.0, True)
    assert (feasible.length, feasible.restarts) == (0.1, 0)  # the floor is only the infeasible phase's
    # the larger of the two floors holds; None leaves only tr_length_min
    big_min = TrustRegionConfig(tr_failure_tol=1, tr_length_init=0.8, tr_length_min=0.3, tr_infeasible_length_min=0.1)
    tr = TrustRegion(0.8)
    for _ in range(3):
        tr.update(big_min, 2, None, True, new_violation=1.0)
    assert (tr.length, tr.restarts) == (0.8, 1)
    off = TrustRegionConfig(tr_failure_tol=1, tr_length_init=0.8, tr_infeasible_length_min=None)
    tr = TrustRegion(0.8)
    for _ in range(5):
        tr.update(off, 2, None, True, new_violation=1.0)
    assert (tr.length, tr.restarts) == (0.05, 0)
    with pytest.raises(ValueError, match=r"^tr_infeasible_length_min must be > 0 \(or None\), got 0.0$"):
        TrustRegionConfig(tr_infeasible_length_min=0.0)


@pytest.mark.slow  # a bo-grad run to convergence and on
def test_a_run_that_goes_on_after_convergence_relocates():
    """bo-grad: once convergence is declared (a KKT point, its region collapsed), the KKT point
    goes tabu and the region relocates, and the relocated epoch's next chain starts from the
    epoch's best point."""
    p = Toy()
    opt = make_optimizer("bo-grad", p, seed=0, **FAST)
    polish = opt.strategies[0]
    while opt.convergence is None and opt.n_told < 40:
        _run(opt, p, opt.n_told + 1)
    assert opt.convergence is not None
    kkt = opt.data.u[polish.kkt["eval_index"]]
    u = opt.ask(1)
    opt.tell(u, p.evaluate(u, with_gradients=True))
    tr = opt.trust_region
    assert opt.last_ask_info["phase"] == "relocate"
    assert tr.tabu == [opt._to_search(kkt).tolist()] and tr.epoch_start == len(opt.data) - 1  # search cube
    n_chains = len(polish.chains)
    while len(polish.chains) == n_chains and opt.n_told < 80:
        row, value, _ = opt._region_center()  # before the ask that may start a chain
        _run(opt, p, opt.n_told + 1)
    assert len(polish.chains) == n_chains + 1
    assert value is not None and row >= tr.epoch_start and row != polish.kkt["eval_index"]
    assert polish.chains[-1].x0 == tuple(opt.data.u[row].tolist())


@pytest.mark.parametrize("fixed_noise", [1e-4, 1e-6, 1e-8, 1e-10])
def test_a_fixed_noise_below_gpytorchs_floor_takes_effect(fixed_noise):
    """GPyTorch rounds a fixed noise below 1e-6 (float64) up to 1e-6; ``fit_gp`` lowers that floor
    so the GP's standardised noise is ``fixed_noise`` itself, for every output."""
    g = torch.Generator().manual_seed(0)
    X = torch.rand(20, 2, dtype=torch.float64, generator=g)
    Y = torch.stack([X.sum(-1), 100 * (X ** 2).sum(-1)], -1)
    model = fit_gp(X, Y, ModelConfig(fixed_noise=fixed_noise))
    noise = model.likelihood.noise.reshape(2, -1)
    assert torch.allclose(noise, torch.full_like(noise, fixed_noise), rtol=1e-9, atol=0)


def test_a_converged_region_restarts_while_budget_remains():
    """Below tr_length_min the region restarts at tr_length_init (the data kept): a converged
    region never stops the search; only a confirmation (bo-grad's KKT check) collapses, and the
    next ask reopens it (relocated away from the KKT point)."""
    from wingbo.optim.bo.trust_region import TrustRegion

    cfg = TrustRegionConfig(tr_failure_tol=1, tr_length_init=0.04, tr_length_min=0.01)
    tr = TrustRegion(0.04)
    lengths = []
    for _ in range(7):
        tr.update(cfg, 2, 1.0, True)  # no improvement: 0.04 -> 0.02 -> 0.01 -> restart, twice
        lengths.append(tr.length)
    assert lengths == [0.04, 0.02, 0.01, 0.04, 0.02, 0.01, 0.04] and tr.restarts == 2 and not tr.collapsed
    tr.confirm(0.02)
    tr.update(cfg, 2, 1.0, True)
    tr.update(cfg, 2, 1.0, True)
    assert tr.collapsed and tr.restarts == 2
    tr.reopen(cfg, [0.5, 0.5])
    assert not tr.collapsed and tr.length == 0.04 and tr.relocate and tr.tabu == [[0.5, 0.5]]
