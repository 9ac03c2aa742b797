"""The reference optimiser: multi-start SLSQP on autograd gradients (plain and ask/tell)."""

from __future__ import annotations

import io
import math

import pytest
import torch

from wingbo.optim.reference import ReferenceOptimizer, find_reference_optimum
from wingbo.optim.slsqp import GradientMemo, SLSQPChain, select_starts
from wingbo.problems.base import Outcome, Problem

# min sum (x - 0.8)^2 s.t. |x|^2 <= 0.64 in [0, 1]^3: x* = 0.8 * (1, 1, 1) / sqrt(3)
X_STAR = 0.8 / math.sqrt(3.0)
F_STAR = 3.0 * (0.8 - X_STAR) ** 2


class SphereProblem(Problem):
    """A smooth constrained problem on the unit cube with autograd gradients."""

    name = "sphere"
    dim = 3
    constraint_names = ("ball",)

    def _evaluate(self, u: torch.Tensor, with_gradients: bool) -> Outcome:
        x = u.detach().clone().requires_grad_(with_gradients)
        with torch.set_grad_enabled(with_gradients):
            f = (x - 0.8).pow(2).sum(-1)
            s = 0.64 - x.pow(2).sum(-1)
        og = sg = None
        if with_gradients:
            og = torch.autograd.grad(f.sum(), x, retain_graph=True)[0]
            sg = torch.autograd.grad(s.sum(), x)[0].unsqueeze(1)
        return Outcome(f.detach(), s.detach().unsqueeze(-1), torch.zeros(u.shape[0], dtype=torch.bool),
                       objective_grad=og, slack_grad=sg)


def _run(opt, problem, budget, q=1):
    while opt.n_told < budget:
        u = opt.ask(min(q, budget - opt.n_told))
        opt.tell(u, problem.evaluate(u, with_gradients=opt.wants_gradients))
    return opt


def test_plain_function_finds_the_known_optimum():
    res = find_reference_optimum(SphereProblem(), n_sobol=64, n_starts=3, de=True, de_popsize=10, de_maxiter=200)
    assert res.objective == pytest.approx(F_STAR, rel=1e-7)
    assert all(abs(v - X_STAR) < 1e-5 for v in res.u)
    assert res.slacks[0] >= 0.0
    assert res.de is not None and res.de["relative_difference"] == pytest.approx(0.0, abs=1e-3)


def test_ask_tell_finds_the_known_optimum_and_is_deterministic():
    p = SphereProblem()
    a = _run(ReferenceOptimizer.from_problem(p, seed=3, n_init=16, n_starts=2), p, 80)
    b = _run(ReferenceOptimizer.from_problem(p, seed=3, n_init=16, n_starts=2), p, 80)
    assert torch.equal(a.data.u, b.data.u)
    best = a.data.best_feasible()
    assert best is not None and best[1] == pytest.approx(F_STAR, rel=1e-6)
    assert a.wants_gradients


def test_ask_tell_state_round_trip_gives_the_same_next_asks():
    p = SphereProblem()
    a = _run(ReferenceOptimizer.from_problem(p, seed=1, n_init=8, n_starts=2), p, 14)
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)
    buf.seek(0)
    b = ReferenceOptimizer.from_problem(p, seed=1, n_init=8, n_starts=2)
    b.load_state_dict(torch.load(buf, weights_only=False))
    for _ in range(4):
        ua, ub = a.ask(1), b.ask(1)
        assert torch.equal(ua, ub)
        assert a.last_ask_info == b.last_ask_info
        out = p.evaluate(ua, with_gradients=True)
        a.tell(ua, out)
        b.tell(ub, out)


def test_chain_replay_asks_for_the_first_untold_point():
    memo = GradientMemo(3, 1)
    chain = SLSQPChain((0.1, 0.2, 0.3))
    step = chain.replay(memo)
    assert not step.done and step.x is not None and step.x.tolist() == [0.1, 0.2, 0.3]
    step2 = chain.replay(memo, pending=lambda x: True)
    assert step2.x is None and not step2.done and step2.reason == "pending"


def _drive_chain(chain: SLSQPChain, p: Problem, limit: int = 200):
    """Evaluate every point the chain asks for until it ends: (asked points, final step)."""
    memo, asked = GradientMemo(p.dim, 1), []
    for _ in range(limit):
        step = chain.replay(memo)
        if step.done:
            return asked, step
        u = torch.as_tensor(step.x, dtype=torch.float64).reshape(1, -1)
        asked.append(step.x)
        memo.add(u, p.evaluate(u, with_gradients=True))
    raise AssertionError("the chain did not end")


def test_chain_min_step_ends_a_chain_that_would_step_below_it():
    p = SphereProblem()
    x0 = (0.2, 0.3, 0.4)
    asked, step = _drive_chain(SLSQPChain(x0), p)
    assert step.reason.startswith("slsqp status")
    gaps = [min(float(abs(a - b).max()) for b in asked[:i]) for i, a in enumerate(asked) if i]
    assert min(gaps) < 1e-3  # SLSQP's last steps are small ...
    short, step_short = _drive_chain(SLSQPChain(x0, min_step=1e-3), p)
    assert step_short.reason == "step below 0.001"
    # ... and with min_step the chain stops before the first of them, on the same path
    assert len(short) < len(asked)
    assert all((a == b).all() for a, b in zip(short, asked))
    assert all(min(float(abs(a - b).max()) for b in short[:i]) >= 1e-3 for i, a in enumerate(short) if i)


def test_select_starts_prefers_feasible_and_distinct():
    u = torch.tensor([[0.0, 0.0], [0.01, 0.0], [0.5, 0.5], [0.9, 0.9]], dtype=torch.float64)
    obj = torch.tensor([1.0, 0.5, 2.0, 0.1], dtype=torch.float64)
    sl = torch.tensor([[1.0], [1.0], [1.0], [-1.0]], dtype=torch.float64)
    idx = select_starts(u, obj, sl, torch.zeros(4, dtype=torch.bool), k=3)
    assert idx == [1, 2, 3]


def test_hover_cheap_setting_beats_the_paper_design():
    from wingbo.problems.hover import HoverProblem

    res = find_reference_optimum(HoverProblem(), n_sobol=256, n_starts=1, max_evals=300, de=False)
    assert min(res.slacks) >= 0.0
    assert res.objective < 0.0330  # paper's Table 2: 0.03300 W/g; the model's optimum is ~0.02326
