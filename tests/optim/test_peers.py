"""The peer adapters (``wingbo.optim.peers``) through the runner: each on a tiny budget, with
records in the same schema as wingbo's own methods, resumed exactly after an interruption and
from the records alone (no checkpoint); batches across generations and chains; a missing
package gives one line saying what to install. (The optimiser contract itself runs over every
peer in ``test_contract.py``.)"""

from __future__ import annotations

import importlib.util
import json

import pandas as pd
import pytest

from wingbo.errors import MethodUnavailableError, OptionError
from wingbo.optim import registry
from wingbo.optim.registry import PEERS, make_optimizer, missing_dependency
from wingbo.problems.registry import make_problem
from wingbo.records import read_run, read_schema
from wingbo.runner import run

from tests.helpers import InterruptAfter, assert_replays_after_load, method_params

#: cheap options per peer (its model-based phase within the tiny budgets)
CHEAP = {"optuna-tpe": {"n_startup_trials": 4}, "optuna-gp": {"n_startup_trials": 4},
         "ax": {"initialization_budget": 4}, "cma": {"popsize": 4}, "cobyqa": {"n_init": 3, "maxfev": 8},
         "cobyla": {"n_init": 3, "maxfev": 8}, "de": {"popsize": 1}, "egobox": {"n_doe": 4},
         "optuna-nsga2": {"population_size": 4}, "pymoo-nsga2": {"pop_size": 4}}
SLOW = {"optuna-gp", "ax"}  # a GP fit per ask (and Ax's import): the full tier
#: the GP peers' runs are short (one or two model-based asks after 4 initial points; Ax's take seconds each,
#: more under load), Ax's one point at a time on a 2-D problem with one constraint (one outcome model less)
BUDGETS = {"optuna-gp": 6, "ax": 5}
BATCH = {"ax": 1}
BUDGET = 10
VOLATILE = ("run_id", "eval_seconds", "ask_seconds", "timestamp", "ask_info")


def _disc():
    from wingbo.problems.base import FunctionProblem

    def fn(x):
        return (x[:, 0] - 0.7) ** 2 + (x[:, 1] - 0.6) ** 2, (0.5 - x[:, 0] * x[:, 1]).unsqueeze(-1)

    return FunctionProblem(fn, [0, 0], [1, 1], ["hyperbola"], ["a", "b"], name="disc")


def params(methods=PEERS):
    return method_params(methods, SLOW)


@pytest.fixture(scope="module")
def problem():
    return make_problem("tension-compression-string")  # 3 variables, 4 constraints


def _run(problem, method, path, evaluator=None, seed=0):
    return run(problem, make_optimizer(method, problem, seed=seed, **CHEAP[method]), BUDGETS.get(method, BUDGET),
               path, batch_size=BATCH.get(method, 2), progress=False, fsync=False, evaluator=evaluator)


def _samples(path):
    df = read_run(path)
    return df[[c for c in df.columns if c not in VOLATILE]].reset_index(drop=True)


@pytest.mark.slow  # four short runs per peer
@pytest.mark.parametrize("method", params())
def test_peer_runs_records_and_resumes(method, problem, tmp_path):
    problem = _disc() if method == "ax" else problem
    budget = BUDGETS.get(method, BUDGET)
    s = _run(problem, method, tmp_path / "a")
    assert s.completed and s.n_evaluations == budget
    a = read_run(tmp_path / "a")
    assert a["eval_index"].tolist() == list(range(budget)) and (a["method"] == method).all()
    assert all(a["phase"] != ""), "every row names its phase"
    # the records have the schema of any wingbo method on this problem (here: sobol's)
    run(problem, make_optimizer("sobol", problem, seed=0), 4, tmp_path / "ref", progress=False, fsync=False)
    assert read_schema(tmp_path / "a") == read_schema(tmp_path / "ref")
    ref = read_run(tmp_path / "ref")
    assert list(a.columns) == list(ref.columns) and (a.dtypes == ref.dtypes).all()
    meta = json.loads((tmp_path / "a" / "run.json").read_text())
    assert meta["optimizer"]["name"] == method and meta["optimizer"]["seed"] == 0
    # interrupted in the middle of a batch, resumed from the checkpoint: the same samples
    assert _run(problem, method, tmp_path / "b", evaluator=InterruptAfter(budget - 1)).status == "interrupted"
    _run(problem, method, tmp_path / "b")
    pd.testing.assert_frame_equal(_samples(tmp_path / "a"), _samples(tmp_path / "b"), obj=f"{method}: resumed")
    # and from the records alone (checkpoint deleted): the runner replays them into a fresh optimiser
    assert _run(problem, method, tmp_path / "c", evaluator=InterruptAfter(budget - 2)).status == "interrupted"
    (tmp_path / "c" / "checkpoint.pt").unlink()
    _run(problem, method, tmp_path / "c")
    pd.testing.assert_frame_equal(_samples(tmp_path / "a"), _samples(tmp_path / "c"),
                                  obj=f"{method}: replayed from records")


#: the GP peers stay in their initial phase here (the runner test above covers their models)
STARTUP = {"optuna-gp": {"n_startup_trials": 14}, "ax": {"initialization_budget": 14}}


@pytest.mark.parametrize("method", params())
def test_state_round_trip_replays_the_library(method, problem):
    """``load_state_dict`` into a fresh optimiser (the library object rebuilt by replay) gives the
    same next asks, in the middle of a generation / chain / trial batch too."""
    cheap = {**CHEAP[method], **STARTUP.get(method, {})}
    a = make_optimizer(method, problem, seed=3, **cheap)
    for n in (2, 3, 1, 2):
        u = a.ask(n)
        a.tell(u, problem.evaluate(u))
    pending = a.ask(1)  # asked, not told: part of the state
    b = make_optimizer(method, problem, seed=0, **cheap)
    b.load_state_dict(a.state_dict())
    assert_replays_after_load(a, b, problem, pending)


@pytest.mark.parametrize("method", params(["cma", "de", "cobyqa"]))
def test_batches_across_generations_and_chains(method, problem):
    """q larger than what is left of a CMA generation / DE population, and several COBYQA chains at once."""
    opt = make_optimizer(method, problem, seed=1, **CHEAP[method])
    seen = []
    for _ in range(5):
        u = opt.ask(3)
        assert u.shape == (3, 3) and len({tuple(r) for r in u.tolist()}) == 3
        seen.append(opt.last_ask_info)
        opt.tell(u, problem.evaluate(u))
    if method == "cma":
        assert max(i["generation"] for i in seen) >= 2
    if method == "cobyqa":
        assert any("chains" in i for i in seen)


def test_missing_package_is_one_line(monkeypatch, problem):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "optuna" else real(name, *a))
    why = missing_dependency("optuna-tpe")
    assert why is not None and "wingbo[peers]" in why and "\n" not in why
    with pytest.raises(MethodUnavailableError, match=r"needs the optuna package.*pip install"):
        make_optimizer("optuna-tpe", problem)
    assert missing_dependency("cobyqa") is None  # scipy's methods need nothing extra
    assert set(PEERS) <= set(registry.METHODS)


def test_options_are_type_checked(problem):
    with pytest.raises(OptionError, match="popsize"):
        make_optimizer("de", problem, popsize="big")
    with pytest.raises(OptionError, match="unknown option 'nope'"):
        make_optimizer("cobyqa", problem, nope=1)


def test_cma_writes_no_files(problem, tmp_path, monkeypatch):
    """pycma's loggers would write an outcmaes/ folder into the working directory."""
    if missing_dependency("cma"):
        pytest.skip(missing_dependency("cma"))
    monkeypatch.chdir(tmp_path)
    opt = make_optimizer("cma", problem, seed=0, popsize=4)
    for _ in range(9):
        u = opt.ask(1)
        opt.tell(u, problem.evaluate(u))
    assert list(tmp_path.iterdir()) == []
