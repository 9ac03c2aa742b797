"""The paper's optimiser replica: SLHD + mixture surrogate + CAND (spec CAND_BASELINE.md,
"CAND: choosing the next point")."""

import copy
import math

import pytest
import torch

from wingbo.optim.cand import WEIGHT_CYCLE, CANDOptimizer, perturbation_probability
from wingbo.optim.design import slhd
from wingbo.problems.base import FunctionProblem, Outcome

torch.set_num_threads(1)

# small and fast settings for the tests (the paper: n_init=30, 1000 d candidates per group)
FAST = dict(n_init=8, n_candidates_per_dim=100)


def _problem() -> FunctionProblem:
    """2-D constrained test problem in a non-unit box: minimum of the objective at
    (0.7, 0.2) in unit coordinates, constraint x + 4 y <= 5 (raw) cuts part of the box."""
    def fn(x):
        u0, u1 = x[:, 0] / 10.0, (x[:, 1] + 1.0) / 2.0
        f = (u0 - 0.7) ** 2 + (u1 - 0.2) ** 2 + 0.1 * torch.sin(8 * u0)
        return f, (5.0 - x[:, 0] - 4.0 * x[:, 1]).unsqueeze(-1)
    return FunctionProblem(fn, lower=[0.0, -1.0], upper=[10.0, 1.0], constraint_names=["c"])


def _run(opt, problem, n_iter, batch=1):
    for _ in range(n_iter):
        u = opt.ask(batch)
        opt.tell(u, problem.evaluate(u))
    return opt


def test_perturbation_probability():
    assert perturbation_probability(8) == 0.625  # max(0.1, 5/8), spec
    assert perturbation_probability(5) == 1.0 and perturbation_probability(2) == 1.0
    assert perturbation_probability(100) == 0.1


def test_initial_design_is_slhd_in_order():
    p = _problem()
    opt = CANDOptimizer.from_problem(p, seed=3, **FAST)
    design = slhd(8, 2, torch.Generator().manual_seed(3))
    a = opt.ask(3)
    assert opt.last_ask_info["phase"] == "init"
    b = opt.ask(5)
    assert torch.equal(torch.cat([a, b]), design)
    assert torch.equal(opt.raw_bounds, p.raw_bounds)


def test_candidate_counts_and_perturbation_rate():
    opt = CANDOptimizer(8, seed=0, raw_bounds=torch.stack([torch.zeros(8), torch.full((8,), 100.0)]))
    best = torch.full((8,), 50.0, dtype=torch.float64)
    cand = opt.candidates(best)
    assert cand.shape == (2 * 1000 * 8, 8)  # two groups of 1000 d (16,000 for d = 8)
    group1, group2 = cand[:8000], cand[8000:]
    rate = (group1 != best).double().mean()
    assert abs(float(rate) - 0.625) < 0.02  # P = 0.625 for d = 8
    assert (group2 >= 0).all() and (group2 <= 100).all()
    assert abs(float(group2.mean()) - 50.0) < 1.5  # uniform over the box


def test_sigmas_per_perturbation_and_per_run():
    rb = torch.stack([torch.zeros(3), torch.tensor([100.0, 50.0, 5.0])])
    opt = CANDOptimizer(3, seed=1, raw_bounds=rb, n_candidates_per_dim=4000)
    # spec: {0.1, 0.01, 0.001} * the smallest variable range (5 here)
    assert torch.allclose(opt.sigma_levels, torch.tensor([0.5, 0.05, 0.005], dtype=torch.float64))
    best = torch.tensor([50.0, 25.0, 2.5], dtype=torch.float64)
    delta = opt.candidates(best)[:12000] - best
    # toolbox: a level drawn for each perturbed coordinate of each candidate -> a scale mixture
    pooled = math.sqrt((0.5 ** 2 + 0.05 ** 2 + 0.005 ** 2) / 3)
    assert abs(float(delta.std()) / pooled - 1) < 0.1
    assert abs(float((delta.abs() < 0.015).double().mean()) - (1 + 0.236 + 0.024) / 3) < 0.03
    # per-run: one level per coordinate, drawn once, the same in every ask
    opt2 = CANDOptimizer(3, seed=1, raw_bounds=rb, n_candidates_per_dim=4000, sigma_mode="per_run")
    sig = opt2.run_sigmas
    assert all(float(s) in (0.5, 0.05, 0.005) for s in sig)
    for _ in range(2):
        dl = opt2.candidates(best)[:12000] - best
        assert torch.allclose(dl.std(0), sig, rtol=0.1)
    assert torch.equal(opt2.run_sigmas, sig)


def test_weight_cycle_and_batch_points():
    p = _problem()
    opt = _run(CANDOptimizer.from_problem(p, seed=0, **FAST), p, 1, batch=8)
    u = opt.ask(12)
    info = opt.last_ask_info
    assert info["phase"] == "cand" and info["phases"] == ["cand"] * 12
    assert info["w"] == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 0.0]  # period 11
    assert set(info["model_weights"]) == {"rbf", "kriging", "mars"}
    assert math.isclose(sum(info["model_weights"].values()), 1.0)
    # the batch never repeats itself nor an evaluated point (D >= 1e-6 in raw units)
    X = opt.to_space(torch.cat([opt.data.u, u]))
    dist = torch.cdist(X, X) + torch.eye(X.shape[0]) * 1e9
    assert float(dist.min()) >= 1e-6
    opt.tell(u, p.evaluate(u))
    opt.ask(1)
    assert opt.last_ask_info["w"] == WEIGHT_CYCLE[1]  # the cycle continues across asks


def test_same_seed_same_samples_and_different_seed_differs():
    p = _problem()
    a = _run(CANDOptimizer.from_problem(p, seed=5, **FAST), p, 12)
    b = _run(CANDOptimizer.from_problem(p, seed=5, **FAST), p, 12)
    c = _run(CANDOptimizer.from_problem(p, seed=6, **FAST), p, 12)
    assert torch.equal(a.data.u, b.data.u)
    assert not torch.equal(a.data.u, c.data.u)


def test_state_dict_round_trip_is_bit_exact():
    p = _problem()
    opt = _run(CANDOptimizer.from_problem(p, seed=2, mixture="MIX_RcKg", **FAST), p, 10)
    state = copy.deepcopy(opt.state_dict())
    nxt = [opt.ask(1)]
    opt.tell(nxt[0], p.evaluate(nxt[0]))
    nxt.append(opt.ask(2))
    clone = CANDOptimizer.from_problem(p, seed=99, mixture="MIX_RcKg", **FAST)
    clone.load_state_dict(state)
    again = [clone.ask(1)]
    clone.tell(again[0], p.evaluate(again[0]))
    again.append(clone.ask(2))
    assert all(torch.equal(x, y) for x, y in zip(nxt, again))


def test_state_round_trip_with_validation_groups():
    # m > 50: random validation groups; the permutation is drawn in tell and stored
    p = _problem()
    opt = CANDOptimizer.from_problem(p, seed=4, mixture="MIX_RcKg", **FAST)
    u = opt.ask(8)
    opt.tell(u, p.evaluate(u))
    extra = torch.rand(45, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    opt.tell(extra, p.evaluate(extra))
    assert len(opt.data) == 53 and opt._cv_perm is not None
    state = copy.deepcopy(opt.state_dict())
    first = opt.ask(1)
    clone = CANDOptimizer.from_problem(p, seed=4, mixture="MIX_RcKg", **FAST)
    clone.load_state_dict(state)
    assert torch.equal(clone.ask(1), first)


def test_short_run_improves_on_initial_design():
    p = _problem()
    opt = _run(CANDOptimizer.from_problem(p, seed=0, **FAST), p, 1, batch=8)
    best_init = float(opt.penalized_values().min())
    _run(opt, p, 14)
    F = opt.penalized_values()
    assert float(F.min()) < best_init - 0.01
    assert bool(opt.data.feasible[int(torch.argmin(F))])


def test_penalised_targets_and_failed_rows():
    opt = CANDOptimizer(2, n_constraints=1, seed=0, **FAST)
    nan = float("nan")
    out = Outcome(objective=torch.tensor([1.0, 2.0, nan, 0.5], dtype=torch.float64),
                  slacks=torch.tensor([[0.1], [-0.2], [nan], [0.3]], dtype=torch.float64),
                  failed=torch.tensor([False, False, True, False]),
                  penalized=torch.tensor([nan, nan, nan, 7.0], dtype=torch.float64))
    opt.tell(torch.rand(4, 2, dtype=torch.float64), out)
    F = opt.penalized_values()
    # generic exterior penalty where the problem gives none; the problem's own where finite;
    # failed rows: the worst finite value
    assert torch.allclose(F, torch.tensor([1.0, 2.0 + 1000 * 0.04, 42.0, 7.0], dtype=torch.float64))


def test_fallback_before_enough_data_and_config():
    p = _problem()
    opt = CANDOptimizer.from_problem(p, seed=0, **FAST)
    u = opt.ask(10)  # 8 initial points + 2 that cannot come from a surrogate yet
    assert opt.last_ask_info["phase"] == "init+fallback" and opt.last_ask_info["fallback"] == "uniform"
    assert u.shape == (10, 2) and ((u >= 0) & (u <= 1)).all()
    cfg = opt.config()
    assert cfg["mixture"] == "MIX_RcKgM" and cfg["mixture_models"] == ["rbf", "kriging", "mars"]
    assert cfg["space"] == "raw" and cfg["corrected_weights"] is False and cfg["n_init"] == 8
    assert CANDOptimizer(2, **FAST).config()["raw_bounds"] == [[0.0, 0.0], [1.0, 1.0]]


def test_unit_space_option_and_validation():
    p = _problem()
    opt = _run(CANDOptimizer.from_problem(p, seed=0, space="unit", **FAST), p, 1, batch=8)
    u = opt.ask(1)
    assert ((u >= 0) & (u <= 1)).all()
    assert torch.allclose(opt.sigma_levels, torch.tensor([0.1, 0.01, 0.001], dtype=torch.float64))
    with pytest.raises(ValueError):
        CANDOptimizer(2, n_init=4)
    with pytest.raises(ValueError):
        CANDOptimizer(8, n_init=12)  # SLHD needs 2 d points
    with pytest.raises(ValueError):
        CANDOptimizer(2, raw_bounds=torch.tensor([[0.0, 1.0], [1.0, 1.0]]), **FAST)
    with pytest.raises(ValueError):
        CANDOptimizer(2, mixture="MIX_RcM", **FAST)


class _BowlStub:
    """Surrogate stand-in whose prediction is lowest exactly at ``centre``."""

    def __init__(self, centre):
        self.centre = centre

    def predict(self, X):
        from wingbo.surrogates import Prediction

        return Prediction((X - self.centre).pow(2).sum(-1, keepdim=True))  # the Surrogate interface: q x 1


def test_candidates_at_evaluated_points_are_excluded():
    d = 8
    opt = CANDOptimizer(d, seed=0, n_init=2 * d)
    u = torch.rand(d + 3, d, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    obj = torch.arange(d + 3, dtype=torch.float64)  # point 0 is the best
    opt.tell(u, Outcome(obj, torch.zeros(d + 3, 0, dtype=torch.float64), torch.zeros(d + 3, dtype=torch.bool)))
    best = opt.to_space(u)[0]
    state = opt.generator.get_state()
    copies = int((opt.candidates(best) == best).all(-1).sum())  # unperturbed: 0.375^8 per candidate
    assert copies > 0
    opt.generator.set_state(state)
    # w = 1: pure surrogate criterion, minimal at the best point itself -> must be excluded
    x = opt._cand_step(_BowlStub(best), 1.0, torch.empty(0, d, dtype=torch.float64))
    dist = torch.cdist(x[None], opt.to_space(opt.data.u), compute_mode="donot_use_mm_for_euclid_dist")
    assert float(dist.min()) >= 1e-6
