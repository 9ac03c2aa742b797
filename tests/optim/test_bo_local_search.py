"""bo's derivative-free local search (``wingbo.optim.bo.strategies.local_search``):
after the trust region's restarts, a COBYQA chain from the best feasible point, replayed on the
told values."""

from __future__ import annotations

import json
import math

import pytest
import torch

from tests.optim.test_bo import FAST
from tests.optim.test_bo_exploit import _quadratic
from tests.optim.test_contract import _saved
from wingbo.optim.bo.strategies import AskState, LocalSearchConfig
from wingbo.optim.slsqp import point_key
from wingbo.optim.registry import make_optimizer
from wingbo.records import read_run
from wingbo.runner import run
from wingbo.sampling import sobol

#: the quadratic's optimum (``_quadratic``: x0 + x1 <= 1 active at (0.55, 0.45, 0.2))
F_STAR = 0.045


def test_local_search_is_validated_and_cobyla_in_bo_not_in_bo_grad():
    with pytest.raises(ValueError, match=r"^solver must be 'cobyla' or 'cobyqa', got 'nelder-mead'$"):
        LocalSearchConfig(solver="nelder-mead")
    with pytest.raises(ValueError, match=r"^need 0 < radius < 0.5, margin >= 0 and rechain >= 0$"):
        LocalSearchConfig(radius=0.5)
    with pytest.raises(ValueError, match=r"^need after >= 0, max_evals >= 1 and patience >= 1$"):
        LocalSearchConfig(patience=0)
    problem = _quadratic()
    ls = make_optimizer("bo", problem).strategies[0]
    assert ls.name == "local-search" and (ls.cfg.solver, ls.cfg.after, ls.cfg.rechain) == ("cobyla", 2, 1e-3)
    assert "local-search" not in [s.name for s in make_optimizer("bo-grad", problem).strategies]


def _start(problem, n: int = 8, **options):
    """A bo optimiser (its local search configured by ``options``) told ``n`` Sobol points."""
    opt = make_optimizer("bo", problem, seed=0, **{f"local-search.{k}": v for k, v in options.items()})
    u = sobol(n, problem.dim, seed=0)
    opt.tell(u, problem.evaluate(u))
    return opt, opt.strategies[0]


def _ask(opt, ls, restarts: int, already=()):
    opt.trust_region.restarts = restarts
    return ls.propose(AskState(opt, 1, list(already)))


def _drive(opt, ls, problem, restarts: int, most: int = 200) -> int:
    """Ask the chains one point at a time and tell it until they propose none; the points told."""
    told = 0
    while told < most:
        pts, infos = _ask(opt, ls, restarts)
        if not pts:
            return told
        assert infos == [{"phase": "local", "chain": len(ls.chains) - 1}]
        u = pts[0].reshape(1, -1)
        opt.tell(u, problem.evaluate(u))
        told += 1
    raise AssertionError(f"the chain did not end within {most} points")


@pytest.mark.slow  # chains to the optimum, replayed at every ask
@pytest.mark.parametrize("solver", ["cobyqa", "cobyla"])
def test_a_chain_converges_onto_the_active_constraint_and_ends(solver):
    problem = _quadratic()
    opt, ls = _start(problem, solver=solver)
    data, cfg = opt.data, ls.cfg
    best0 = data.best_feasible()[1]
    n = _drive(opt, ls, problem, restarts=2)  # after = 2
    best = data.best_feasible()
    # the solvers' models interpolate the exact values: the active constraint to ~1e-12
    assert best0 - F_STAR > 1e-3 and best[1] - F_STAR < 1e-9 * F_STAR
    assert 1.0 - float(data.u[best[0], 0] + data.u[best[0], 1]) >= 0.0  # feasible: the margin holds
    # a chain that improved is followed at once by one from its best; the last one did not improve
    chains = ls.chains
    assert len(chains) >= 2 and all(c.done for c in chains) and chains[-1].end == len(data)
    assert all(c.improved for c in chains[:-1]) and not chains[-1].improved
    assert chains[1].f0 < chains[0].f0 and 0 <= chains[-1].f0 - best[1] <= cfg.rechain * chains[-1].fscale
    assert 0 < n <= len(chains) * cfg.max_evals
    # the best point is the last chain's start or one of its points: a later restart starts none
    assert _drive(opt, ls, problem, restarts=3) == 0 and ls.chains == chains


def test_no_chain_before_the_restarts_or_without_a_feasible_point():
    problem = _quadratic()
    opt, ls = _start(problem, solver="cobyqa")
    assert _ask(opt, ls, restarts=1) == ([], [])
    nowhere = make_optimizer("bo", problem, seed=0)
    u = torch.tensor([[0.9, 0.9, 0.5], [0.8, 0.7, 0.1]], dtype=torch.float64)  # x0 + x1 > 1: infeasible
    nowhere.tell(u, problem.evaluate(u))
    ls2 = nowhere.strategies[0]
    assert _ask(nowhere, ls2, restarts=5) == ([], []) and not ls2.chains
    off = make_optimizer("bo", problem, seed=0, trust_region=False)  # no restarts to start it
    off.tell(u, problem.evaluate(u))
    assert not off.strategies[0].wants(AskState(off, 1))


@pytest.mark.parametrize("solver, model_points", [("cobyqa", 7), ("cobyla", 4)])  # 2 d + 1, d + 1 (d = 3)
@pytest.mark.parametrize("max_evals, patience, reason", [(5, 30, "max_evals"), (60, 3, "patience")])
def test_a_chain_ends_after_max_evals_or_patience(max_evals, patience, reason, solver, model_points):
    problem = _quadratic()
    opt, ls = _start(problem, solver=solver, max_evals=max_evals, patience=patience)
    while not (ls.chains and ls.chains[0].done):
        pts, _ = _ask(opt, ls, 2)
        if not pts:
            break
        u = pts[0].reshape(1, -1)
        opt.tell(u, problem.evaluate(u))
    first = ls.chains[0]
    assert first.done and first.reason == reason
    if reason == "max_evals":
        assert first.end - 8 == max_evals  # 8: the Sobol points before the chain
    else:  # at least the solver's interpolation points, then 3 without a better one
        assert model_points + patience <= first.end - 8 < max_evals


def test_a_chain_waits_on_its_pending_point_and_resumes_from_the_state():
    problem = _quadratic()
    opt, ls = _start(problem, solver="cobyqa")
    for _ in range(9):  # into the chain: past COBYQA's 2 d + 1 interpolation points
        (x,), _ = _ask(opt, ls, 2)
        opt.tell(x.reshape(1, -1), problem.evaluate(x.reshape(1, -1)))
    (x,), _ = _ask(opt, ls, 2)
    # asked, not told: the chain waits (BO fills the batch) instead of asking it twice
    opt._pending[point_key(x.numpy())] = "local"
    assert _ask(opt, ls, 2) == ([], [])
    opt._pending.clear()
    assert _ask(opt, ls, 2, already=[x]) == ([], [])
    state = _saved(ls.state_dict(opt.data))  # a checkpoint's round trip
    fresh_opt, _ = _start(problem, n=0, solver="cobyqa")
    fresh_opt.data.load_state_dict(opt.data.state_dict())
    fresh = fresh_opt.strategies[0]
    fresh.load_state_dict(state, fresh_opt.data)
    (y,), _ = _ask(fresh_opt, fresh, 2)
    assert torch.equal(x, y) and fresh.chains == ls.chains


@pytest.mark.slow  # a short bo run
def test_bo_hands_the_asks_to_the_chain_after_a_restart_and_resumes(tmp_path):
    problem = _quadratic()
    # after = 0: the chain starts at the first BO ask with a feasible point
    opt = make_optimizer("bo", problem, seed=0, n_init=8, **FAST, **{"local-search.solver": "cobyqa",
                         "local-search.after": 0, "local-search.max_evals": 12})
    run(problem, opt, 30, tmp_path / "r", progress=False, fsync=False)
    df = read_run(tmp_path / "r")
    phases = list(df["phase"])
    first = phases.index("local")
    assert phases[:8] == ["init"] * 8 and phases[first:first + 12] == ["local"] * 12
    chains = [json.loads(a)["chain"] for a, ph in zip(df["ask_info"], phases) if ph == "local"]
    assert chains[:12] == [0] * 12 and chains == sorted(chains)  # chain 0 ended at max_evals
    assert set(phases[8:]) <= {"local", "tr", "feasibility-tr"}
    feasible = df[df["feasible"]]
    start = feasible[feasible["phase"] == "init"]["objective"].min()
    chain_best = feasible[feasible["phase"] == "local"]["objective"].min()
    assert math.isfinite(start) and F_STAR <= chain_best < start  # the chain descended from BO's best
