"""The cell search on quantised coordinates (``wingbo.optim.quantised``) and bo-grad's use of it.

The toy: minimise q(x0) + 4 (x1 - 0.9)^2 subject to x0 >= x1, where q rounds x0 to the nearest
1/8 (as BoTorch's PressureVessel rounds its thicknesses in the objective only). In cell k
(q = k/8, x0 in [k/8 - 1/16, k/8 + 1/16]) the best is x1 = min(0.9, k/8 + 1/16): cell 5 gives
0.625 + 4 * 0.2125^2 = 0.80563, cell 6 gives 0.75 + 4 * 0.0875^2 = 0.780625 (the optimum, at
x0 = x1 = 0.8125, where round-half-to-even still gives cell 6), cell 7 gives 0.875.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from wingbo.optim.quantised import CellChain, relax_directions
from wingbo.optim.registry import make_optimizer
from wingbo.optim.slsqp import GradientMemo, SLSQPChain
from wingbo.problems.base import FunctionProblem

from tests.optim.test_bo import FAST

F_STAR = 0.75 + 4 * 0.0875 ** 2


def _fn(x):
    q = torch.round(x[:, 0] * 8) / 8
    return q + 4 * (x[:, 1] - 0.9) ** 2, (x[:, 0] - x[:, 1]).unsqueeze(-1)


def _problem():
    return FunctionProblem(_fn, lower=[0, 0], upper=[1, 1], constraint_names=["x0_above_x1"])


def _drive(chain, problem, memo, limit=200):
    """Evaluate what the chain asks for until it ends; the asked points and the last step."""
    asked = []
    for _ in range(limit):
        step = chain.replay(memo)
        if step.x is None:
            return asked, step
        u = torch.as_tensor(step.x).reshape(1, -1)
        memo.add(u, problem.evaluate(u, with_gradients=True))
        asked.append(step.x)
    raise AssertionError("the chain did not end")


def _told_memo(problem, x0):
    memo = GradientMemo(2, 1)
    u = torch.tensor([x0], dtype=torch.float64)
    memo.add(u, problem.evaluate(u, with_gradients=True))
    return memo


def test_relax_directions_follow_the_signs_of_the_slack_partials():
    sg = np.array([[1.0, 0.0, -2.0, 1.0, 0.0],
                   [0.5, 0.0, 0.0, -1.0, 0.0]])
    assert relax_directions(sg, (0, 1, 2, 3, 4)) == (1, 0, -1, 0, 0)
    assert relax_directions(sg, (2,)) == (-1,)


@pytest.mark.parametrize("x0, cell_best", [((0.70, 0.60), F_STAR), ((0.90, 0.85), F_STAR)])
def test_cell_chain_reaches_the_best_cell(x0, cell_best):
    """From cell 6 the edge step frees x1 and SLSQP reaches the optimum; from cell 7 the
    neighbour step crosses into cell 6 and reaches it too. Every asked point varies one
    coordinate (the walks) or only the unquantised one (SLSQP)."""
    problem = _problem()
    memo = _told_memo(problem, x0)
    chain = CellChain(x0, (0,), SLSQPChain(x0, ftol=1e-12, patience=30, min_step=1e-8), h0=1e-3, tol=1e-6)
    asked, step = _drive(chain, problem, memo)
    assert step.done and step.best == pytest.approx(cell_best, abs=2e-5)
    assert step.best >= F_STAR - 1e-12  # never below the true optimum: every point is evaluated
    u = torch.as_tensor(step.best_x).reshape(1, -1)
    out = problem.evaluate(u)
    assert float(out.slacks[0, 0]) >= 0 and float(out.objective[0]) == step.best
    assert step.reason.startswith("neighbours")
    assert 10 < len(asked) < 120


def test_cell_chain_from_cell_6_without_neighbours_stops_in_its_cell():
    """moves = 0: the search ends after the SLSQP step, in the start's cell."""
    problem = _problem()
    x0 = (0.90, 0.85)
    memo = _told_memo(problem, x0)
    chain = CellChain(x0, (0,), SLSQPChain(x0, ftol=1e-12, patience=30, min_step=1e-8), tol=1e-6, moves=0)
    _asked, step = _drive(chain, problem, memo)
    assert step.best == pytest.approx(0.875, abs=1e-9)  # cell 7, x1 = 0.9
    assert step.reason == "neighbours: 0 moves made"


def test_cell_chain_replays_exactly_and_waits_on_a_pending_point():
    problem = _problem()
    x0 = (0.70, 0.60)
    memo = _told_memo(problem, x0)
    chain = CellChain(x0, (0,), SLSQPChain(x0))
    first = chain.replay(memo)
    assert first.x is not None and not first.done and first.reason == "edge"
    assert np.array_equal(chain.replay(memo).x, first.x)  # deterministic: the same ask again
    blocked = chain.replay(memo, pending=lambda x: np.array_equal(x, first.x))
    assert blocked.x is None and not blocked.done and blocked.reason == "pending"
    assert first.x[1] == 0.60 and first.x[0] == pytest.approx(0.701)  # the edge walk's first step


def test_cell_chain_whose_start_failed_ends_at_once():
    def fn(x):
        return torch.full((x.shape[0],), math.nan, dtype=x.dtype), (x[:, 0] - x[:, 1]).unsqueeze(-1)

    problem = FunctionProblem(fn, lower=[0, 0], upper=[1, 1], constraint_names=["c"])
    memo = _told_memo(problem, (0.5, 0.4))
    step = CellChain((0.5, 0.4), (0,), SLSQPChain((0.5, 0.4))).replay(memo)
    assert step.done and step.reason == "the start failed" and step.x is None


def test_bo_grad_searches_the_cells_and_resumes_exactly():
    """Without a trust region the cell search starts after the initial design (with one it
    waits for the region's first restart); it reaches the optimum within 100 evaluations, its
    asks name the step, and a checkpoint taken mid-chain resumes to the same asks."""
    problem = _problem()
    opt = make_optimizer("bo-grad", problem, seed=0, n_init=4, trust_region=False, **FAST)
    infos, best = [], math.inf
    state = None
    for i in range(100):
        u = opt.ask(1)
        infos.append(opt.last_ask_info)
        out = problem.evaluate(u, with_gradients=True)
        opt.tell(u, out)
        if float(out.slacks[0, 0]) >= 0:
            best = min(best, float(out.objective[0]))
        if i == 30:
            state = opt.state_dict()
            resumed = make_optimizer("bo-grad", problem, seed=0, n_init=4, trust_region=False, **FAST)
            resumed.load_state_dict(state)
            assert torch.equal(resumed.ask(1), opt.ask(1))
            opt.load_state_dict(state)  # the ask above is pending in opt; go back to the checkpoint
    cells = [i for i in infos if i["phase"] == "polish"]
    assert cells and {i["cell_step"] for i in cells} <= {"edge", "slsqp", "neighbours"}
    assert "edge" in {i["cell_step"] for i in cells}
    assert best == pytest.approx(F_STAR, abs=1e-4)
    assert opt.polish.chains[0].quantised == (0,)


def test_bo_grad_starts_the_cell_search_only_after_the_trust_region_restarted():
    problem = _problem()
    opt = make_optimizer("bo-grad", problem, seed=1, n_init=4, tr_length_init=0.1, tr_length_min=0.05,
                         tr_failure_tol=1, **FAST)
    seen = []
    for _ in range(24):
        u = opt.ask(1)
        seen.append((opt.last_ask_info["phase"], opt.trust_region.restarts))
        opt.tell(u, problem.evaluate(u, with_gradients=True))
    polish = [r for phase, r in seen if phase == "polish"]
    assert polish, seen
    assert all(r >= 1 for r in polish)
    assert any(phase == "tr" for phase, _ in seen)



def test_scaled_slacks_change_nothing_but_the_units():
    """``SLSQPChain(scale_slacks=True)`` on a constraint multiplied by 1e6 takes the same path
    as the unscaled chain on the constraint of size 1 (the unit is the gradient's norm at x0)."""

    def make(factor):
        def fn(x):
            return (x[:, 0] - 0.9) ** 2 + (x[:, 1] - 0.9) ** 2, (factor * (1.0 - x[:, 0] - x[:, 1])).unsqueeze(-1)

        return FunctionProblem(fn, lower=[0, 0], upper=[1, 1], constraint_names=["sum"])

    x0 = (0.2, 0.3)
    paths = []
    for factor, scaled in ((1.0 / math.sqrt(2.0), False), (1e6, True)):
        problem = make(factor)
        memo = _told_memo(problem, x0)
        asked, step = _drive(SLSQPChain(x0, scale_slacks=scaled), problem, memo)
        paths.append(np.array(asked))
        assert step.best == pytest.approx(2 * 0.4 ** 2, rel=1e-6)  # at x = (0.5, 0.5)
    np.testing.assert_allclose(paths[0], paths[1], rtol=0, atol=1e-9)
