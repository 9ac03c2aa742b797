"""BO's model side: the cached posterior and the analytic acquisition on it (the same numbers as
BoTorch's), the scaled bilog of the modelled slacks, the acquisition under hard known
constraints, the trust region while nothing is feasible."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from wingbo.optim.base import ObservedData
from wingbo.optim.bo import BayesianOptimizer, BOConfig
from wingbo.optim.bo.acquisition import HARD_MARGIN, botorch_constraint_bounds, make_acquisition
from wingbo.optim.bo.model import FastPosterior, bilog, fit_gp, slack_scale, training_data
from wingbo.optim.registry import make_optimizer
from wingbo.problems.base import FunctionProblem, Outcome

from tests.optim.test_bo import FAST, Toy, _run


def _model(n: int = 30, k: int = 3, seed: int = 0, **options):
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, 4, dtype=torch.float64, generator=g) * 0.8 + 0.1
    Y = torch.stack([X.sum(-1).sin(), X[:, 0] - X[:, 1] ** 2, X.prod(-1) - 0.01], -1)[:, :k]
    return fit_gp(X, Y, BOConfig(fit_maxiter=30, **options)), g


@pytest.mark.parametrize("k", [1, 3])
def test_fast_posterior_matches_botorch(k):
    model, g = _model(k=k)
    assert FastPosterior.supports(model)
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
    ours = make_acquisition(model, BOConfig(acquisition="logei"), feasibility, [1.0, 1.0], [], [], 0, None,
                            best_f=0.4)
    bounds = botorch_constraint_bounds([1, 2])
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
    y = training_data(d, (0,), False, "bilog-scaled").Y[:, 1]
    assert torch.equal(torch.sign(y), torch.sign(s))
    torch.testing.assert_close(y, bilog(s / slack_scale(s)))
    d2 = ObservedData(1, 1)  # the same slack in other units: the same model targets
    d2.add(torch.zeros(5, 1, dtype=torch.float64), Outcome(torch.ones(5, dtype=torch.float64), 1e-3 * s.unsqueeze(-1),
                                                           torch.zeros(5, dtype=torch.bool)))
    torch.testing.assert_close(training_data(d2, (0,), False, "bilog-scaled").Y[:, 1], y)


def test_scaled_bilog_units_from_the_initial_design_when_asked():
    """``scale_rows``: the slack's unit is the median |s| of the first rows only (the initial
    design), so points gathered at the boundary later do not shrink it."""
    s = torch.tensor([-8.0, 4.0, -2.0, 1e-3, -1e-3, 2e-3], dtype=torch.float64)
    d = ObservedData(1, 1)
    d.add(torch.zeros(6, 1, dtype=torch.float64), Outcome(torch.ones(6, dtype=torch.float64), s.unsqueeze(-1),
                                                          torch.zeros(6, dtype=torch.bool)))
    head = training_data(d, (0,), False, "bilog-scaled", scale_rows=3).Y[:, 1]
    torch.testing.assert_close(head, bilog(s / 4.0))  # median of |-8|, |4|, |-2|
    every = training_data(d, (0,), False, "bilog-scaled").Y[:, 1]
    torch.testing.assert_close(every, bilog(s / slack_scale(s)))
    assert slack_scale(s) < 4.0 / 2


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
    plain = training_data(d, (), True, "none")
    assert not plain.log_objective and plain.n_floored == 0
    torch.testing.assert_close(plain.Y[:, 0], d.objective)
    t = training_data(d, (), True, "none", log_floor=True)
    assert t.log_objective and t.n_floored == 2
    expected = torch.log(torch.tensor([4.0, 5e-4, 0.5, 5e-4, 2.0], dtype=torch.float64))
    torch.testing.assert_close(t.Y[:, 0], expected)
    # a feasible value <= 0: the log would be wrong where it matters, so it stays off
    f = training_data(_data([4.0, 0.0, 0.5], [1.0, 1.0, -1.0]), (), True, "none", log_floor=True)
    assert not f.log_objective and f.n_floored == 0
    # all positive: the plain log, nothing floored
    a = training_data(_data([4.0, 0.5], [1.0, -1.0]), (), True, "none", log_floor=True)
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
    infos = {}
    for floor in (True, False):
        opt = _run(BayesianOptimizer.from_problem(problem, seed=0, **FAST, log_objective_floor=floor), problem, 8)
        assert bool((opt.data.objective == 0).any())
        opt.ask(1)
        infos[floor] = opt.last_ask_info.get("log_objective")
    assert infos[False] == "off (non-positive objective values)"
    assert infos[True].endswith("non-positive values floored")


@pytest.mark.slow  # about 5 s: one SLSQP acquisition optimisation per start
def test_hard_known_constraint_proposals_satisfy_it():
    """The Toy's known constraint x2 >= 0.2 made active: min (x2 - 0)^2 term pulls x2 below 0.2."""

    class Pulled(Toy):
        def _evaluate(self, u, with_gradients):
            out = super()._evaluate(u, with_gradients)
            return Outcome(out.objective + 2.0 * u[:, 2], out.slacks, out.failed)

    p = Pulled()
    opt = _run(BayesianOptimizer.from_problem(p, seed=0, n_init=6, known_handling="hard", **FAST), p, 11)
    bo_rows = opt.data.u[6:]
    assert bool((Toy.known(bo_rows) >= 0).all()), Toy.known(bo_rows)
    assert float(Toy.known(bo_rows).min()) < 0.05  # they do go to the active constraint
    assert HARD_MARGIN > 0


def test_trust_region_while_nothing_is_feasible_is_centred_on_the_least_violation():
    def fn(x):  # feasible only near (0.9, 0.9)
        return x.sum(-1), torch.stack([0.04 - (x[:, 0] - 0.9).abs(), 0.04 - (x[:, 1] - 0.9).abs()], -1)

    p = FunctionProblem(fn, [0, 0], [1, 1], constraint_names=["a", "b"])
    opt = _run(BayesianOptimizer.from_problem(p, seed=0, n_init=5, tr_infeasible=True, **FAST), p, 5)
    assert not opt.data.feasible.any()
    v = opt._violation()
    u = opt.ask(1)
    info = opt.last_ask_info
    assert info["phase"] == "feasibility-tr" and info["tr_length"] == opt.cfg.tr_length_init
    center = opt.data.u[int(torch.argmin(v))]
    assert float((u[0] - center).abs().max()) <= opt.cfg.tr_length_max  # inside a box around it
    opt.tell(u, p.evaluate(u))
    assert opt.trust_region.violation is not None


def test_trust_region_halves_at_once_after_a_non_improving_near_duplicate():
    from wingbo.optim.bo.trust_region import TrustRegion

    cfg = BOConfig(tr_duplicate_tol=1e-5)
    tr = TrustRegion.initial(cfg)
    tr.update(1.0, True, cfg, dim=4)  # the first best
    tr.update(1.0, True, cfg, dim=4)  # a plain failure: 1 of ceil(max(4, d) / q) = 4
    assert (tr.length, tr.failure) == (cfg.tr_length_init, 1)
    tr.update(1.0, True, cfg, dim=4, near_duplicate=True)
    assert (tr.length, tr.failure) == (cfg.tr_length_init / 2, 0)
    tr.update(0.5, True, cfg, dim=4, near_duplicate=True)  # an improvement is a success all the same
    assert (tr.length, tr.success) == (cfg.tr_length_init / 2, 1)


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
        BOConfig(tr_duplicate_tol=0.0)


def test_after_a_restart_the_next_asks_explore_the_whole_box():
    from wingbo.optim.bo.trust_region import TrustRegion

    cfg = BOConfig(tr_restart_explore=2, tr_failure_tol=1, tr_length_init=0.02, tr_length_min=0.01)
    tr = TrustRegion.initial(cfg)
    tr.update(1.0, True, cfg, dim=2)
    tr.update(1.0, True, cfg, dim=2)  # 0.02 -> 0.01
    assert (tr.length, tr.explore) == (0.01, 0)
    tr.update(1.0, True, cfg, dim=2)  # below the minimum: restart
    assert (tr.length, tr.restarts, tr.explore) == (0.02, 1, 2)
    assert TrustRegion.from_state_dict(tr.state_dict(), cfg).explore == 2

    p = Toy()
    opt = _run(BayesianOptimizer.from_problem(p, seed=0, n_init=6, tr_restart_explore=2, **FAST), p, 8)
    opt.trust_region.explore = 2
    phases = []
    for _ in range(3):
        u = opt.ask(1)
        phases.append(opt.last_ask_info["phase"])
        opt.tell(u, p.evaluate(u))
    assert phases == ["explore", "explore", "tr"]
    assert opt.trust_region.explore == 0
    with pytest.raises(ValueError, match="tr_restart_explore must be >= 0"):
        BOConfig(tr_restart_explore=-1)


def test_the_feasibility_region_restarts_at_its_own_floor():
    """While nothing is feasible (the best is None, the violation plays its part) the region
    restarts once its side falls below ``tr_infeasible_length_min``; once a point is feasible
    it halves on down to ``tr_length_min``; ``"hold"`` holds it at the larger floor."""
    from wingbo.optim.bo.trust_region import TrustRegion

    cfg = BOConfig(tr_failure_tol=1, tr_length_init=0.8, tr_infeasible_length_min=0.2)
    tr = TrustRegion.initial(cfg)
    tr.update(None, True, cfg, dim=2, new_violation=1.0)  # the first violation
    lengths = []
    for _ in range(3):  # no improvement in the violation: 0.8 -> 0.4 -> 0.2 -> (0.1) restart
        tr.update(None, True, cfg, dim=2, new_violation=1.0)
        lengths.append(tr.length)
    assert lengths == [0.4, 0.2, 0.8] and tr.restarts == 1
    feasible = TrustRegion.initial(cfg)
    feasible.update(1.0, True, cfg, dim=2)
    for _ in range(3):
        feasible.update(1.0, True, cfg, dim=2)
    assert (feasible.length, feasible.restarts) == (0.1, 0)  # the floor is only the infeasible phase's
    hold = replace(cfg, tr_restart="hold")
    tr = TrustRegion.initial(hold)
    for _ in range(5):
        tr.update(None, True, hold, dim=2, new_violation=1.0)
    assert (tr.length, tr.restarts) == (0.2, 0)
    # the larger of the two floors holds; None leaves only tr_length_min
    big_min = BOConfig(tr_failure_tol=1, tr_length_init=0.8, tr_length_min=0.3, tr_infeasible_length_min=0.1,
                       converge_tr_length=0.5)
    tr = TrustRegion.initial(big_min)
    for _ in range(3):
        tr.update(None, True, big_min, dim=2, new_violation=1.0)
    assert (tr.length, tr.restarts) == (0.8, 1)
    off = BOConfig(tr_failure_tol=1, tr_length_init=0.8, tr_infeasible_length_min=None)
    tr = TrustRegion.initial(off)
    for _ in range(5):
        tr.update(None, True, off, dim=2, new_violation=1.0)
    assert (tr.length, tr.restarts) == (0.05, 0)
    assert BOConfig().tr_infeasible_length_min == 0.1
    with pytest.raises(ValueError, match=r"^need tr_infeasible_length_min > 0 or None, got 0.0$"):
        BOConfig(tr_infeasible_length_min=0.0)


def test_a_stalled_epoch_relocates_and_an_improving_one_resets():
    """``tr_restart="relocate"``: a restart after an epoch that improved the run's best resets
    around the incumbent; after one that did not, the centre goes tabu and the region relocates.
    ``"relocate-always"`` relocates after every epoch; ``"reset"`` never does."""
    from wingbo.optim.bo.trust_region import TrustRegion

    def collapse(tr, cfg, best, center):  # tr_failure_tol 1: 0.02 -> 0.01 -> restart
        for _ in range(2):
            tr.update(best, True, cfg, dim=2, center=center)

    cfg = BOConfig(tr_restart="relocate", tr_failure_tol=1, tr_length_init=0.02, tr_length_min=0.01)
    tr = TrustRegion.initial(cfg)
    tr.update(1.0, True, cfg, dim=2, center=[0.1, 0.1])  # the first epoch begins at 1.0
    tr.update(0.5, True, cfg, dim=2, center=[0.2, 0.2])  # a success
    collapse(tr, cfg, 0.5, [0.2, 0.2])
    assert (tr.restarts, tr.relocate, tr.tabu, tr.epoch_best0) == (1, False, [], 0.5)
    collapse(tr, cfg, 0.5, [0.2, 0.2])  # this epoch did not improve 0.5
    assert (tr.restarts, tr.relocate, tr.tabu) == (2, True, [[0.2, 0.2]])
    tr.begin_epoch(cfg, 7, 0.5)
    assert (tr.epoch_start, tr.epoch_best0, tr.best, tr.relocate) == (7, 0.5, None, False)
    back = TrustRegion.from_state_dict(tr.state_dict(), cfg)
    assert (back.epoch_start, back.epoch_best0, back.tabu, back.relocate) == (7, 0.5, [[0.2, 0.2]], False)

    always = BOConfig(tr_restart="relocate-always", tr_failure_tol=1, tr_length_init=0.02, tr_length_min=0.01)
    tr = TrustRegion.initial(always)
    tr.update(1.0, True, always, dim=2, center=[0.1, 0.1])
    tr.update(0.5, True, always, dim=2, center=[0.2, 0.2])
    collapse(tr, always, 0.5, [0.2, 0.2])
    assert (tr.relocate, tr.tabu) == (True, [[0.2, 0.2]])
    reset = BOConfig(tr_failure_tol=1, tr_length_init=0.02, tr_length_min=0.01)
    tr = TrustRegion.initial(reset)
    for _ in range(3):
        tr.update(1.0, True, reset, dim=2, center=[0.1, 0.1])
    assert (tr.restarts, tr.relocate, tr.tabu) == (1, False, [])
    with pytest.raises(ValueError, match=r"tr_restart must be one of \('reset', 'hold', 'relocate', "
                                         r"'relocate-always'\), got 'jump'"):
        BOConfig(tr_restart="jump")
    with pytest.raises(ValueError, match=r"tr_tabu_radius must be in \(0, 1\), got 0.0"):
        BOConfig(tr_tabu_radius=0.0)


def test_a_relocated_region_leaves_the_tabu_ball_and_centres_on_its_own_best():
    """After a relocating restart: one ask in phase ``relocate`` outside every tabu ball (max-norm
    radius ``tr_tabu_radius``), then region asks around the epoch's own best point (not the
    run's incumbent); a state round trip mid-epoch gives the same next asks."""
    p = Toy()
    # the region's own mechanism: no local-search chain after its restarts
    opt = BayesianOptimizer.from_problem(p, seed=0, n_init=6, tr_restart="relocate-always", tr_failure_tol=1,
                                         tr_length_init=0.1, tr_length_min=0.05, local_search="none", **FAST)
    _run(opt, p, 6)
    while not opt.trust_region.relocate:
        _run(opt, p, opt.n_told + 1)
    incumbent = opt.data.best_feasible()
    u = opt.ask(1)
    assert opt.last_ask_info["phase"] == "relocate"
    tabu = torch.tensor(opt.trust_region.tabu, dtype=torch.float64)  # search cube (x2 eliminated)
    assert float((opt._to_search(u) - tabu).abs().amax(-1).min()) >= opt.cfg.tr_tabu_radius - 1e-6
    opt.tell(u, p.evaluate(u))
    assert opt.trust_region.epoch_start == len(opt.data) - 1
    for _ in range(3):
        _run(opt, p, opt.n_told + 1)
        assert opt.last_ask_info["phase"] == "tr"
    row = opt._region_center()[0]
    assert row >= opt.trust_region.epoch_start and row != incumbent[0]
    twin = BayesianOptimizer.from_problem(p, seed=0, n_init=6, tr_restart="relocate-always", tr_failure_tol=1,
                                          tr_length_init=0.1, tr_length_min=0.05, local_search="none", **FAST)
    twin.load_state_dict(opt.state_dict())
    a, b = opt.ask(1), twin.ask(1)
    assert torch.equal(a, b)


@pytest.mark.parametrize("restart", ["reset", "relocate"])
def test_a_run_that_goes_on_after_convergence_relocates_when_asked(restart):
    """bo-grad, ``converge_restart``: once convergence is declared (a KKT point, its region
    collapsed), "reset" reopens the region around the KKT point; "relocate" makes the KKT point
    tabu and relocates, and the relocated epoch's next chain starts from the epoch's best point."""
    from wingbo.optim.registry import make_optimizer

    p = Toy()
    opt = make_optimizer("bo-grad", p, seed=0, converge_restart=restart, **FAST)
    while opt.convergence is None and opt.n_told < 40:
        _run(opt, p, opt.n_told + 1)
    assert opt.convergence is not None
    kkt = opt.data.u[opt._kkt["eval_index"]]
    u = opt.ask(1)
    opt.tell(u, p.evaluate(u, with_gradients=True))
    tr = opt.trust_region
    if restart == "reset":
        assert (opt.last_ask_info["phase"], tr.tabu, tr.epoch_start) == ("tr", [], 0)
        return
    assert opt.last_ask_info["phase"] == "relocate"
    assert tr.tabu == [opt._to_search(kkt).tolist()] and tr.epoch_start == len(opt.data) - 1  # search cube
    n_chains = len(opt.polish.chains)
    while len(opt.polish.chains) == n_chains and opt.n_told < 80:
        row, value, _ = opt._region_center()  # before the ask that may start a chain
        _run(opt, p, opt.n_told + 1)
    assert len(opt.polish.chains) == n_chains + 1
    assert value is not None and row >= tr.epoch_start and row != opt._kkt["eval_index"]
    assert opt.polish.chains[-1].x0 == tuple(opt.data.u[row].tolist())
    with pytest.raises(ValueError, match="converge_restart must be 'reset' or 'relocate', got 'jump'"):
        BOConfig(converge_restart="jump")


@pytest.mark.parametrize("fixed_noise", [1e-4, 1e-6, 1e-8, 1e-10])
def test_a_fixed_noise_below_gpytorchs_floor_takes_effect(fixed_noise):
    """GPyTorch rounds a fixed noise below 1e-6 (float64) up to 1e-6; ``fit_gp`` lowers that floor
    so the GP's standardised noise is ``fixed_noise`` itself, for every output."""
    g = torch.Generator().manual_seed(0)
    X = torch.rand(20, 2, dtype=torch.float64, generator=g)
    Y = torch.stack([X.sum(-1), 100 * (X ** 2).sum(-1)], -1)
    model = fit_gp(X, Y, BOConfig(fixed_noise=fixed_noise, fit_maxiter=5))
    noise = model.likelihood.noise.reshape(2, -1)
    assert torch.allclose(noise, torch.full_like(noise, fixed_noise), rtol=1e-9, atol=0)


def _smooth_and_noisy(n: int = 100):
    """``n x 2`` points; outputs: a smooth function, and x0 plus Gaussian noise of std 0.1."""
    g = torch.Generator().manual_seed(0)
    X = torch.rand(n, 2, dtype=torch.float64, generator=g)
    noisy = X[:, 0] + 0.1 * torch.randn(n, dtype=torch.float64, generator=g)
    return X, torch.stack([X.sum(-1).sin(), noisy], -1)


def test_inferred_noise_is_the_floor_for_a_smooth_output_and_the_noise_for_a_noisy_one():
    """``infer_noise="always"``: each output's noise (standardised) is fitted, bounded below by the
    floor. The smooth output is interpolated (its noise at the floor); the noisy one's noise is
    the noise's share of its variance (0.01 / 0.093 ~ 0.11 here), and its lengthscale in x1, a
    coordinate it does not depend on, is long: the cold start at 1e-2 does not end in the
    short-lengthscale fit that interpolates the noise (a cold start at 1e-6 did: x1's
    lengthscale at its lower bound, 0.025)."""
    X, Y = _smooth_and_noisy()
    model = fit_gp(X, Y, BOConfig(infer_noise="always"))
    noise = model.likelihood.noise.detach().reshape(-1)
    assert noise[0] < 1e-8
    share = 0.01 / Y[:, 1].var()
    assert 0.5 * share < noise[1] < 2.0 * share
    ls = model.covar_module.lengthscale.detach().reshape(2, -1)
    assert ls[1, 1] > 1.0


@pytest.mark.parametrize("k", [1, 2])
def test_fast_posterior_matches_botorch_with_inferred_noise(k):
    """The cached posterior reads one noise per output (inferred) as well as one per point (fixed)."""
    X, Y = _smooth_and_noisy(40)
    model = fit_gp(X, Y[:, :k] if k == 1 else Y, BOConfig(infer_noise="always", fit_maxiter=30))
    assert FastPosterior.supports(model)
    T = torch.rand(7, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    post = model.posterior(T.unsqueeze(-2))
    mean, var = FastPosterior(model)(T)
    np.testing.assert_allclose(mean.numpy(), post.mean.detach().reshape(7, k).numpy(), rtol=1e-9, atol=1e-10)
    # GPyTorch clamps a variance below gpytorch.settings.min_variance (1e-10 in float64) up to
    # it: the interpolated smooth output's variance is below that
    np.testing.assert_allclose(var.numpy(), post.variance.detach().reshape(7, k).numpy(), rtol=1e-6, atol=1.01e-10)


def test_inferred_noise_min_is_checked():
    with pytest.raises(ValueError, match=r"inferred_noise_min must be > 0, got 0"):
        BOConfig(inferred_noise_min=0)
    with pytest.raises(ValueError, match=r"infer_noise must be one of \('never', 'always', 'endgame', 'slacks'\), got 'yes'"):
        BOConfig(infer_noise="yes")
    with pytest.raises(ValueError, match="endgame_noise fixes the noise that infer_noise infers: give one of them"):
        BOConfig(infer_noise="endgame", endgame_noise=1e-8)


def test_slacks_mode_infers_the_slacks_noise_and_keeps_the_objectives_fixed():
    """``infer_noise="slacks"``: the objective (column 0) keeps ``fixed_noise`` even where it is
    noisy; each slack's noise is fitted as with "always". One output only: a fixed-noise GP."""
    X, Y = _smooth_and_noisy()
    Y3 = torch.stack([Y[:, 1], Y[:, 1], Y[:, 0]], -1)
    model = fit_gp(X, Y3, BOConfig(infer_noise="slacks", fixed_noise=1e-6))
    noise = model.likelihood.noise.detach().reshape(-1)
    assert noise[0] == pytest.approx(1e-6, rel=1e-6)
    share = 0.01 / Y[:, 1].var()
    assert 0.5 * share < noise[1] < 2.0 * share
    assert noise[2] < 1e-8
    from gpytorch.likelihoods import FixedNoiseGaussianLikelihood
    assert isinstance(fit_gp(X, Y[:, :1], BOConfig(infer_noise="slacks")).likelihood, FixedNoiseGaussianLikelihood)


@pytest.mark.parametrize("k", [1, 3])
def test_fast_posterior_matches_botorch_with_a_linear_mean(k):
    """``gp_mean="linear"``: the cached posterior adds the trend ``c + x w`` (on the normalised
    inputs) at the training and the test points, as GPyTorch's ``LinearMean``."""
    model, g = _model(k=k, gp_mean="linear")
    assert type(model.mean_module).__name__ == "LinearMean" and FastPosterior.supports(model)
    assert model.mean_module.weights.abs().max() > 0  # fitted, not left at the start
    T = torch.rand(11, 4, dtype=torch.float64, generator=g) * 1.4 - 0.2  # inside and outside the data
    post = model.posterior(T.unsqueeze(-2))
    mean, var = FastPosterior(model)(T)
    np.testing.assert_allclose(mean.numpy(), post.mean.detach().reshape(11, k).numpy(), rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(var.numpy(), post.variance.detach().reshape(11, k).numpy(), rtol=1e-6, atol=1e-12)


def test_a_linear_mean_extrapolates_a_linear_slack_and_the_constant_mean_reverts():
    """Far from the data (a corner of the cube the data never came near) the linear-mean GP
    follows a linear output; the constant-mean GP falls back towards its constant."""
    g = torch.Generator().manual_seed(3)
    X = torch.rand(25, 3, dtype=torch.float64, generator=g) * 0.4  # the data in [0, 0.4]^3
    w = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    Y = (X @ w - 0.3).unsqueeze(-1)
    far = torch.tensor([[1.0, 0.0, 1.0]], dtype=torch.float64)
    truth = float(far @ w - 0.3)  # 1.2, far above anything seen (at most 0.2 + 0.0 + 0.2 - 0.3)
    lin = FastPosterior(fit_gp(X, Y, BOConfig(gp_mean="linear")))(far)[0].item()
    const = FastPosterior(fit_gp(X, Y, BOConfig()))(far)[0].item()
    assert abs(lin - truth) < 1e-3 * abs(truth)
    assert abs(const - truth) > 0.1


@pytest.mark.slow  # 2.6 s; the linear mean's fits and posterior have quick tests above
def test_a_linear_mean_bo_run_depends_on_its_seed_alone():
    """Another global RNG state, the same asks: the linear mean's fits, like every fit, run
    under the optimiser's own seed."""
    problem = Toy()
    asks = []
    for global_seed in (0, 1):
        torch.manual_seed(global_seed)
        opt = make_optimizer("bo", problem, seed=4, n_init=6, gp_mean="linear", **FAST)
        _run(opt, problem, 12)
        asks.append(opt.ask(1))
    assert torch.equal(asks[0], asks[1])


def test_gp_mean_is_checked():
    with pytest.raises(ValueError, match=r"gp_mean must be one of \('constant', 'linear'\), got 'quadratic'"):
        BOConfig(gp_mean="quadratic")
