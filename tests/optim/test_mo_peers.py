"""The multi-objective peers (``optuna-tpe``, ``optuna-gp``, ``optuna-nsga2``, ``pymoo-nsga2``) on
problems of several objectives: the library is told every objective and the constraints in its
own sign, failed points are told as failures, a state round trip replays the library, and a run
through the runner records every objective and resumes exactly after a Ctrl-C and from the records."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import torch

from wingbo.errors import ConfigError
from wingbo.optim.registry import MULTI_OBJECTIVE, make_optimizer, optimizer_class
from wingbo.problems.base import Outcome
from wingbo.problems.registry import make_problem
from wingbo.records import read_run
from wingbo.runner import run

from tests.helpers import InterruptAfter, assert_replays_after_load, method_params

MO_PEERS = ("optuna-tpe", "optuna-gp", "optuna-nsga2", "pymoo-nsga2")
#: cheap options: each peer's model (or its second generation) within the tiny budgets
CHEAP = {"optuna-tpe": {"n_startup_trials": 4}, "optuna-gp": {"n_startup_trials": 4},
         "optuna-nsga2": {"population_size": 4}, "pymoo-nsga2": {"pop_size": 4}}
VOLATILE = ("run_id", "eval_seconds", "ask_seconds", "timestamp", "ask_info")


def params(methods=MO_PEERS, slow=("optuna-gp",)):
    return method_params(methods, slow)


@pytest.fixture(scope="module")
def problem():
    return make_problem("constrained-branin-currin")  # 2 variables, 2 objectives, 1 constraint


def _advance(opt, problem, sizes):
    us, outs = [], []
    for n in sizes:
        u = opt.ask(n)
        out = problem.evaluate(u)
        opt.tell(u, out)
        us.append(u)
        outs.append(out)
    return torch.cat(us), outs


def test_the_registry_names_the_multi_objective_peers(problem):
    assert set(MO_PEERS) <= set(MULTI_OBJECTIVE)
    for m in MO_PEERS:
        assert optimizer_class(m).multi_objective is True
    with pytest.raises(ConfigError, match="optuna-nsga2"):
        make_optimizer("cma", problem)  # a single-objective peer is refused, naming the MO methods


@pytest.mark.parametrize("method", params(("optuna-tpe", "optuna-gp", "optuna-nsga2"), slow=()))
def test_optuna_is_told_every_objective_and_the_constraints(method, problem):
    opt = make_optimizer(method, problem, seed=1, **{**CHEAP[method], "n_startup_trials": 8}
                         if method != "optuna-nsga2" else CHEAP[method])
    u, outs = _advance(opt, problem, (3, 3, 2))
    trials = opt.lib.trials
    assert len(trials) == 8 and opt.lib.directions == [opt.optuna.study.StudyDirection.MINIMIZE] * 2
    objectives = torch.cat([o.objectives for o in outs])
    slacks = torch.cat([o.slacks for o in outs])
    for i, t in enumerate(trials):
        assert [t.params["u0"], t.params["u1"]] == u[i].tolist()
        assert t.values == objectives[i].tolist()
        assert list(t.constraints.values()) == (-slacks[i]).tolist()  # Optuna's sign: <= 0 feasible


@pytest.mark.parametrize("method", params())
def test_a_failed_point_is_told_as_a_failure(method, problem):
    opt = make_optimizer(method, problem, seed=0, **CHEAP[method])
    u = opt.ask(4)
    out = problem.evaluate(u)
    idx = torch.tensor([1])
    objectives, slacks, failed = out.objectives.clone(), out.slacks.clone(), out.failed.clone()
    objectives[idx], slacks[idx], failed[idx] = math.nan, math.nan, True
    opt.tell(u, Outcome(objectives[:, 0], slacks, failed, objectives=objectives))
    if method.startswith("optuna"):
        states = [t.state.name for t in opt.lib.trials]
        assert states == ["COMPLETE", "FAIL", "COMPLETE", "COMPLETE"]
    else:  # pymoo: the failed point ranks last, with finite values worse than every told one
        F, G = opt.lib.pop.get("F"), opt.lib.pop.get("G")
        assert np.isfinite(F).all() and np.isfinite(G).all()
        bad = [i for i, x in enumerate(opt.lib.pop.get("X")) if np.allclose(x, u[1].numpy())]
        assert bad and (G[bad[0]] > np.delete(G, bad[0], axis=0).max()).all()
    nxt = opt.ask(2)  # the library goes on
    assert nxt.shape == (2, 2) and bool(((nxt >= 0) & (nxt <= 1)).all())


@pytest.mark.parametrize("method", params())
def test_state_round_trip_replays_the_library(method, problem):
    a = make_optimizer(method, problem, seed=3, **CHEAP[method])
    _advance(a, problem, (2, 3, 1))
    pending = a.ask(1)  # asked, not told: part of the state
    b = make_optimizer(method, problem, seed=0, **CHEAP[method])
    b.load_state_dict(a.state_dict())
    assert_replays_after_load(a, b, problem, pending)


def test_pymoo_generations_follow_nsga2(problem):
    """pymoo-nsga2's second generation is offspring of the first: its points differ from them and
    the survivors are the first generation's best by Deb's constrained domination."""
    opt = make_optimizer("pymoo-nsga2", problem, seed=2, pop_size=6)
    u0, _ = _advance(opt, problem, (4, 2))  # one generation, in two batches
    assert opt.last_ask_info == {"phase": "initial", "generation": 0}
    u1 = opt.ask(6)
    assert opt.last_ask_info == {"phase": "nsga2", "generation": 1}
    assert not any(torch.equal(a, b) for a in u1 for b in u0)
    # a batch asked while some of the generation is untold: the generation grows by further offspring
    opt.tell(u1[:5], problem.evaluate(u1[:5]))
    more = opt.ask(3)
    assert opt.last_ask_info["generation"] == 1
    assert len({tuple(r) for r in torch.cat([u0, u1, more]).tolist()}) == 15  # no point asked twice
    rest = torch.cat([u1[5:], more])
    opt.tell(rest, problem.evaluate(rest))
    last = opt.ask(3)  # the grown generation's other offspring (pymoo's ask gave six)
    assert opt.last_ask_info["generation"] == 1
    opt.tell(last, problem.evaluate(last))  # the grown generation, told completely, goes to pymoo
    opt.ask(1)
    assert opt.last_ask_info == {"phase": "nsga2", "generation": 2}


def _run(problem, method, path, evaluator=None, budget=10):
    return run(problem, make_optimizer(method, problem, seed=0, **CHEAP[method]), budget, path, batch_size=3,
               progress=False, fsync=False, evaluator=evaluator)


def _samples(path):
    df = read_run(path)
    return df[[c for c in df.columns if c not in VOLATILE]].reset_index(drop=True)


@pytest.mark.slow  # three short runs per peer
@pytest.mark.parametrize("method", params())
def test_runs_record_every_objective_and_resume(method, problem, tmp_path):
    assert _run(problem, method, tmp_path / "a").completed
    a = read_run(tmp_path / "a")
    u = torch.as_tensor(a[["u0", "u1"]].to_numpy())
    out = problem.evaluate(u)
    np.testing.assert_allclose(a[["objective_branin", "objective_currin"]].to_numpy(), out.objectives.numpy())
    assert (a["objective"] == a["objective_branin"]).all()
    assert _run(problem, method, tmp_path / "b", evaluator=InterruptAfter(8)).status == "interrupted"
    _run(problem, method, tmp_path / "b")
    pd.testing.assert_frame_equal(_samples(tmp_path / "a"), _samples(tmp_path / "b"), obj=f"{method}: resumed")
    assert _run(problem, method, tmp_path / "c", evaluator=InterruptAfter(7)).status == "interrupted"
    (tmp_path / "c" / "checkpoint.pt").unlink()
    _run(problem, method, tmp_path / "c")
    pd.testing.assert_frame_equal(_samples(tmp_path / "a"), _samples(tmp_path / "c"),
                                  obj=f"{method}: replayed from records")


@pytest.mark.slow  # the hover model, coarse
@pytest.mark.parametrize("method", params(("optuna-nsga2", "pymoo-nsga2"), slow=()))
def test_hover_power_and_tip_radius(method, tmp_path):
    from wingbo.problems.hover import HoverProblem

    problem = HoverProblem(n_span=4, n_time=8, objectives=("power", "tip_radius"))
    s = run(problem, make_optimizer(method, problem, seed=0, **CHEAP[method]), 8, tmp_path / "h", batch_size=4,
            progress=False, fsync=False)
    assert s.completed
    df = read_run(tmp_path / "h")
    assert {"objective_p_star_w_per_g", "objective_tip_radius_mm"} <= set(df.columns)
    assert (df["objective_tip_radius_mm"] > 0).all()
