"""bo's derivative-free local search (``local_search = "cobyqa"``, ``wingbo.optim.bo.local_search``):
after the trust region's restarts, a COBYQA chain from the best feasible point, replayed on the
told values."""

from __future__ import annotations

import copy
import json
import math

import pytest
import torch

from tests.optim.test_bo import FAST
from tests.optim.test_bo_exploit import _quadratic
from tests.optim.test_contract import _saved
from wingbo.optim.base import ObservedData
from wingbo.optim.bo import BOConfig
from wingbo.optim.bo.local_search import LocalSearch
from wingbo.optim.registry import make_optimizer
from wingbo.records import read_run
from wingbo.runner import run
from wingbo.sampling import sobol

#: the quadratic's optimum (``_quadratic``: x0 + x1 <= 1 active at (0.55, 0.45, 0.2))
F_STAR = 0.045


def test_local_search_is_validated_and_cobyla_in_bo_not_in_bo_grad():
    with pytest.raises(ValueError, match=r"^local_search must be one of \('none', 'cobyqa', 'cobyla'\), got 'nelder-mead'$"):
        BOConfig(local_search="nelder-mead")
    with pytest.raises(ValueError, match=r"^need 0 < local_search_radius < 0.5, local_search_margin >= 0 and local_search_rechain >= 0$"):
        BOConfig(local_search="cobyqa", local_search_radius=0.5)
    with pytest.raises(ValueError, match=r"^need local_search_after >= 0, local_search_max_evals >= 1"):
        BOConfig(local_search_patience=0)
    cfg = BOConfig()
    assert (cfg.local_search, cfg.local_search_after, cfg.local_search_rechain) == ("cobyla", 2, 1e-3)
    problem = _quadratic()
    assert make_optimizer("bo", problem).cfg.local_search == "cobyla"
    assert make_optimizer("bo-grad", problem).cfg.local_search == "none"


def _start(problem, n: int = 8) -> ObservedData:
    """``n`` Sobol points of ``problem``, told."""
    data = ObservedData(problem.dim, problem.n_constraints)
    u = sobol(n, problem.dim, seed=0)
    data.add(u, problem.evaluate(u))
    return data


def _drive(ls: LocalSearch, problem, data: ObservedData, restarts: int, most: int = 200,
           length: float = math.inf) -> int:
    """Ask the chains one point at a time (the region's side ``length``) and tell it until they
    propose none; the points told."""
    ls.tell(data.u, problem.evaluate(data.u))
    told = 0
    while told < most:
        pts, infos = ls.next_points(1, [], data, len(data), {}, restarts, length)
        if not pts:
            return told
        assert infos == [{"phase": "local", "chain": len(ls.chains) - 1}]
        u = pts[0].reshape(1, -1)
        out = problem.evaluate(u)
        data.add(u, out)
        ls.tell(u, out)
        told += 1
    raise AssertionError(f"the chain did not end within {most} points")


@pytest.mark.parametrize("solver", ["cobyqa", "cobyla"])
def test_a_chain_converges_onto_the_active_constraint_and_ends(solver):
    problem, cfg = _quadratic(), BOConfig(local_search=solver)
    data = _start(problem)
    best0 = data.best_feasible()[1]
    ls = LocalSearch(problem.dim, problem.n_constraints, cfg)
    n = _drive(ls, problem, data, restarts=2)  # local_search_after = 2
    best = data.best_feasible()
    # the solvers' models interpolate the exact values: the active constraint to ~1e-12
    assert best0 - F_STAR > 1e-3 and best[1] - F_STAR < 1e-9 * F_STAR
    assert 1.0 - float(data.u[best[0], 0] + data.u[best[0], 1]) >= 0.0  # feasible: the margin holds
    # a chain that improved is followed at once by one from its best; the last one did not improve
    chains = ls.chains
    assert len(chains) >= 2 and all(c.done for c in chains) and chains[-1].end == len(data)
    assert all(c.improved for c in chains[:-1]) and not chains[-1].improved
    assert chains[1].f0 < chains[0].f0 and 0 <= chains[-1].f0 - best[1] <= cfg.local_search_rechain * chains[-1].fscale
    assert 0 < n <= len(chains) * cfg.local_search_max_evals
    # the best point is the last chain's start or one of its points: a later restart starts none
    assert _drive(ls, problem, data, restarts=3) == 0 and ls.chains == chains


def test_no_chain_before_the_restarts_or_without_a_feasible_point():
    problem = _quadratic()
    cfg = BOConfig(local_search="cobyqa", local_search_after=2)
    data = _start(problem)
    ls = LocalSearch(problem.dim, problem.n_constraints, cfg)
    ls.tell(data.u, problem.evaluate(data.u))
    assert ls.next_points(1, [], data, len(data), {}, restarts=1) == ([], [])
    nowhere = ObservedData(problem.dim, problem.n_constraints)
    u = torch.tensor([[0.9, 0.9, 0.5], [0.8, 0.7, 0.1]], dtype=torch.float64)  # x0 + x1 > 1: infeasible
    nowhere.add(u, problem.evaluate(u))
    ls2 = LocalSearch(problem.dim, problem.n_constraints, cfg)
    ls2.tell(nowhere.u, problem.evaluate(nowhere.u))
    assert ls2.next_points(1, [], nowhere, 2, {}, restarts=5) == ([], []) and not ls2.chains
    for off_cfg in (BOConfig(local_search="none"), BOConfig(trust_region=False)):  # no restarts to start it
        off = LocalSearch(problem.dim, problem.n_constraints, off_cfg)
        off.tell(data.u, problem.evaluate(data.u))
        assert off.next_points(1, [], data, len(data), {}, restarts=5) == ([], []) and not off.memo.rows


def test_the_descent_chain_options_are_validated():
    with pytest.raises(ValueError, match=r"^need 0 < local_search_length <= tr_length_max or None, got 0.0$"):
        BOConfig(local_search_length=0.0)
    with pytest.raises(ValueError, match=r"^need 0 < local_search_length_radius <= 1, got 1.5$"):
        BOConfig(local_search_length_radius=1.5)
    with pytest.raises(ValueError, match=r"^local_search_length_solver must be None, 'cobyqa' or 'cobyla', got 'slsqp'$"):
        BOConfig(local_search_length_solver="slsqp")
    for off in ({"local_search": "none"}, {"trust_region": False}):  # no chain could run
        with pytest.raises(ValueError, match=r"^local_search_length needs local_search \('cobyla' or 'cobyqa'\) and the trust region$"):
            BOConfig(local_search_length=0.4, **off)
    assert BOConfig().local_search_length is None  # off by default


@pytest.mark.parametrize("solver", ["cobyqa", "cobyla"])
def test_a_descent_chain_starts_once_the_region_has_shrunk_at_its_radius(solver):
    problem = _quadratic()
    cfg = BOConfig(local_search_length=0.4, local_search_length_radius=0.5, local_search_length_solver=solver)
    data = _start(problem)
    best0 = data.best_feasible()
    x0 = data.u[best0[0]]
    ls = LocalSearch(problem.dim, problem.n_constraints, cfg)
    ls.tell(data.u, problem.evaluate(data.u))
    # before the restarts (local_search_after = 2) and with the region wider than 0.4: no chain
    assert ls.next_points(1, [], data, len(data), {}, restarts=0, length=0.8) == ([], []) and not ls.chains
    told = _drive(ls, problem, data, restarts=0, length=0.25)
    first = ls.chains[0]
    assert (first.solver, first.radius, first.restarts) == (solver, 0.125, 0)  # 0.5 x the side 0.25
    # the solver's first d points are its start plus the initial radius along each coordinate
    # (COBYQA moves a start nearer a bound than the radius by that distance: here 0.004)
    first_set = data.u[len(data) - told:len(data) - told + problem.dim]
    assert float((first_set - x0).abs().max()) == pytest.approx(0.125, rel=0.05)
    assert all(c.done for c in ls.chains) and data.best_feasible()[1] - F_STAR < 1e-6 * F_STAR
    # at the local_search_after-th restart the chain is the refinement one: local_search, its radius
    ls.chains[-1].improved = True  # (so that the next starts at once; its best is the last start)
    x_best = data.u[data.best_feasible()[0]]
    ls.chains[-1].x0 = tuple((x_best + 0.01).tolist())  # not the best point: a chain may start there
    pts, _ = ls.next_points(1, [], data, len(data), {}, restarts=2, length=0.8)
    last = ls.chains[-1]
    assert pts and (last.solver, last.radius, last.restarts) == ("cobyla", cfg.local_search_radius, 2)
    # the chains' solver and radius survive the state dict
    again = LocalSearch(problem.dim, problem.n_constraints, cfg)
    again.load_state_dict(copy.deepcopy(ls.state_dict()), data)
    assert [(c.solver, c.radius) for c in again.chains] == [(c.solver, c.radius) for c in ls.chains]


@pytest.mark.parametrize("solver, model_points", [("cobyqa", 7), ("cobyla", 4)])  # 2 d + 1, d + 1 (d = 3)
@pytest.mark.parametrize("max_evals, patience, reason", [(5, 30, "max_evals"), (60, 3, "patience")])
def test_a_chain_ends_after_max_evals_or_patience(max_evals, patience, reason, solver, model_points):
    problem = _quadratic()
    cfg = BOConfig(local_search=solver, local_search_max_evals=max_evals, local_search_patience=patience)
    data = _start(problem)
    ls = LocalSearch(problem.dim, problem.n_constraints, cfg)
    ls.tell(data.u, problem.evaluate(data.u))
    while not (ls.chains and ls.chains[0].done):
        pts, _ = ls.next_points(1, [], data, len(data), {}, 2)
        if not pts:
            break
        u = pts[0].reshape(1, -1)
        out = problem.evaluate(u)
        data.add(u, out)
        ls.tell(u, out)
    first = ls.chains[0]
    assert first.done and first.reason == reason
    if reason == "max_evals":
        assert first.end - 8 == max_evals  # 8: the Sobol points before the chain
    else:  # at least the solver's interpolation points, then 3 without a better one
        assert LocalSearch(3, 1, cfg).n_model_points(cfg.local_search) == model_points
        assert model_points + patience <= first.end - 8 < max_evals


def test_a_chain_waits_on_its_pending_point_and_resumes_from_the_state():
    problem, cfg = _quadratic(), BOConfig(local_search="cobyqa")
    data = _start(problem)
    ls = LocalSearch(problem.dim, problem.n_constraints, cfg)
    ls.tell(data.u, problem.evaluate(data.u))
    for _ in range(9):  # into the chain: past COBYQA's 2 d + 1 interpolation points
        (x,), _ = ls.next_points(1, [], data, len(data), {}, 2)
        out = problem.evaluate(x.reshape(1, -1))
        data.add(x.reshape(1, -1), out)
        ls.tell(x.reshape(1, -1), out)
    (x,), _ = ls.next_points(1, [], data, len(data), {}, 2)
    from wingbo.optim.slsqp import point_key

    # asked, not told: the chain waits (BO fills the batch) instead of asking it twice
    assert ls.next_points(1, [], data, len(data), {point_key(x.numpy())}, 2) == ([], [])
    assert ls.next_points(1, [x], data, len(data), {}, 2) == ([], [])
    state = _saved(ls.state_dict())  # a checkpoint's round trip
    fresh = LocalSearch(problem.dim, problem.n_constraints, cfg)
    fresh.load_state_dict(state, data)
    (y,), _ = fresh.next_points(1, [], data, len(data), {}, 2)
    assert torch.equal(x, y) and fresh.chains == ls.chains


@pytest.mark.slow  # a short bo run
def test_bo_hands_the_asks_to_the_chain_after_a_restart_and_resumes(tmp_path):
    problem = _quadratic()
    # local_search_after = 0: the chain starts at the first BO ask with a feasible point
    opt = make_optimizer("bo", problem, seed=0, n_init=8, **FAST, local_search="cobyqa", local_search_after=0,
                         local_search_max_evals=12)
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


def test_a_wide_chain_is_followed_at_once_by_a_fine_one_from_the_best_point():
    with pytest.raises(ValueError, match=r"^need 0 < local_search_wide_radius < 0.5 or None, got 0.5$"):
        BOConfig(local_search_wide_radius=0.5)
    assert BOConfig().local_search_wide_radius is None  # off by default
    problem = _quadratic()
    cfg = BOConfig(local_search_wide_radius=0.2)
    data = _start(problem)
    x0 = data.u[data.best_feasible()[0]]
    ls = LocalSearch(problem.dim, problem.n_constraints, cfg)
    ls.tell(data.u, problem.evaluate(data.u))
    pts, _ = ls.next_points(1, [], data, len(data), {}, restarts=2)
    first = ls.chains[0]
    assert (first.wide, first.radius, first.x0) == (True, 0.2, tuple(x0.tolist()))
    # COBYLA's first step from its start: the initial radius along the first coordinate
    assert float((pts[0] - x0).abs().max()) == pytest.approx(0.2)
    first.done, first.improved = True, False  # ended without a gain: the fine chain still follows
    pts, _ = ls.next_points(1, [], data, len(data), {}, restarts=2)
    fine = ls.chains[1]
    assert pts and (fine.wide, fine.radius, fine.x0) == (False, cfg.local_search_radius, first.x0)
    assert float((pts[0] - x0).abs().max()) == pytest.approx(cfg.local_search_radius)
    _drive(ls, problem, data, restarts=2)
    assert all(c.done for c in ls.chains) and data.best_feasible()[1] - F_STAR < 1e-9 * F_STAR
    assert [c.wide for c in ls.chains] == [True] + [False] * (len(ls.chains) - 1)
    # the last chain did not improve: no more chains at this restart, nor from its points at a later one
    assert _drive(ls, problem, data, restarts=2) == 0 and _drive(ls, problem, data, restarts=3) == 0
    again = LocalSearch(problem.dim, problem.n_constraints, cfg)
    again.load_state_dict(copy.deepcopy(ls.state_dict()), data)
    assert [(c.wide, c.radius) for c in again.chains] == [(c.wide, c.radius) for c in ls.chains]
    # the defaults: every chain at local_search_radius, none wide
    plain = LocalSearch(problem.dim, problem.n_constraints, BOConfig())
    data2 = _start(problem)
    _drive(plain, problem, data2, restarts=2)
    assert all(not c.wide and c.radius == BOConfig().local_search_radius for c in plain.chains)


def test_a_wide_chain_ends_at_its_own_maximum_and_the_fine_one_at_the_common_one():
    with pytest.raises(ValueError, match=r"^need local_search_wide_max_evals >= 1 or None, got 0$"):
        BOConfig(local_search_wide_max_evals=0)
    assert BOConfig().local_search_wide_max_evals is None  # local_search_max_evals for every chain
    problem = _quadratic()
    cfg = BOConfig(local_search_wide_radius=0.2, local_search_wide_max_evals=5, local_search_max_evals=9,
                   local_search_patience=100, local_search_rechain=1.0)  # no follow-up after the fine chain
    data = _start(problem)
    ls = LocalSearch(problem.dim, problem.n_constraints, cfg)
    ls.tell(data.u, problem.evaluate(data.u))
    chains, best_after_wide = [], None
    while len(chains) < 30:
        pts, infos = ls.next_points(1, [], data, len(data), {}, restarts=2)
        if not pts:
            break
        if infos[0]["chain"] == 1 and best_after_wide is None:
            best_after_wide = tuple(data.u[data.best_feasible()[0]].tolist())
        chains.append(infos[0]["chain"])
        u = pts[0].reshape(1, -1)
        out = problem.evaluate(u)
        data.add(u, out)
        ls.tell(u, out)
    # the wide chain's 5 points (its own maximum), then the fine chain's 9 (the common one), then none
    assert chains == [0] * 5 + [1] * 9
    assert [(c.wide, c.reason) for c in ls.chains] == [(True, "max_evals"), (False, "max_evals")]
    assert ls.chains[1].x0 == best_after_wide and ls.chains[1].radius == cfg.local_search_radius
