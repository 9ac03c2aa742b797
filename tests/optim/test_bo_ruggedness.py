"""The ruggedness trigger of bo's local search (``LocalSearchConfig.rugged_noise``,
``local_search.objective_noise_share``): the objective GP's inferred noise share, and the COBYQA
chain it starts."""

from __future__ import annotations

import copy
import json
import math

import pytest
import torch

from wingbo.optim.base import ObservedData
from wingbo.optim.bo import BayesianOptimizer, BOConfig
from wingbo.optim.bo.strategies import AskState, LocalSearch, LocalSearchConfig
from wingbo.optim.bo.strategies.local_search import RUGGED_TEST_EVERY, objective_noise_share
from wingbo.problems.base import FunctionProblem
from wingbo.records import read_run
from wingbo.runner import run
from wingbo.sampling import sobol

DIM = 4


def _problem(ripples: float) -> FunctionProblem:
    """min sum (x - 0.3)^2 + ripples * sum cos(16 pi x) s.t. sum x <= 1.5 in [0, 1]^4: a bowl, and
    with ``ripples`` > 0 a bowl under a ripple of period 1/8 (Ackley-like)."""

    def fn(x):
        f = (x - 0.3).pow(2).sum(-1) + ripples * torch.cos(2 * math.pi * 8 * x).sum(-1)
        return f, (1.5 - x.sum(-1)).unsqueeze(-1)

    return FunctionProblem(fn, lower=[0] * DIM, upper=[1] * DIM, constraint_names=["sum"])


BOWL, RIPPLES = _problem(0.0), _problem(0.1)


def _data(problem: FunctionProblem, n: int) -> ObservedData:
    data = ObservedData(DIM, 1)
    u = sobol(n, DIM, seed=0)
    data.add(u, problem.evaluate(u))
    return data


def test_the_noise_share_tells_ripples_from_a_bowl():
    threshold = 2e-3  # the documented opt-in value
    bowl = [objective_noise_share(_data(BOWL, n)) for n in (20, 40, 70)]
    ripples = [objective_noise_share(_data(RIPPLES, n)) for n in (20, 40, 70)]
    # a smooth objective's misfit dies out as the data grow; the ripples' does not
    assert bowl[0] > bowl[1] > bowl[2] and bowl[1] < threshold
    assert ripples[1] > 4 * threshold and ripples[2] > 10 * ripples[1]
    # at 20 points the two are alike (why the test waits for data: rugged_after)
    assert bowl[0] > threshold and ripples[0] > threshold
    # a function of the told data alone
    assert objective_noise_share(_data(RIPPLES, 40)) == ripples[1]


def test_the_noise_share_is_none_without_data_to_fit():
    assert objective_noise_share(_data(RIPPLES, 2)) is None  # fewer than 3 points
    flat = FunctionProblem(lambda x: (x.new_ones(x.shape[0]), (1.5 - x.sum(-1)).unsqueeze(-1)),
                           lower=[0] * DIM, upper=[1] * DIM, constraint_names=["sum"])
    assert objective_noise_share(_data(flat, 10)) is None  # a constant objective
    data = _data(RIPPLES, 10)
    data.objective[:8] = float("nan")  # 2 finite values left
    assert objective_noise_share(data) is None


def test_the_ruggedness_options_are_validated_and_off_in_bo():
    with pytest.raises(ValueError, match=r"^need 0 < rugged_noise < 1 \(or None\), rugged_after >= 3"):
        LocalSearchConfig(rugged_noise=0.0)
    with pytest.raises(ValueError, match=r"^need 0 < rugged_noise < 1 \(or None\), rugged_after >= 3"):
        LocalSearchConfig(rugged_after=2)
    c = LocalSearchConfig()
    assert (c.rugged_noise, c.rugged_after, c.rugged_radius) == (None, 70, 0.2)


def _rugged(noise: float = 2e-3, after: int = 70) -> dict:
    return {"rugged_noise": noise, "rugged_after": after}


def _opt(problem, n: int, rugged: dict | None, **options):
    """bo with only the local search (its trigger ``rugged``), told ``n`` Sobol points of ``problem``."""
    opt = BayesianOptimizer(DIM, 1, seed=0, config=BOConfig.from_options(**options),
                            strategies=[LocalSearch(LocalSearchConfig(**(rugged or {})))])
    if n:
        u = sobol(n, DIM, seed=0)
        opt.tell(u, problem.evaluate(u))
    return opt, opt.strategies[0]


def _ask(opt, ls, restarts: int = 0):
    opt.trust_region.restarts = restarts
    return ls.propose(AskState(opt, 1))


def test_a_rugged_objective_starts_a_cobyqa_chain_at_the_test_and_a_bowl_does_not():
    trig = _rugged(after=40)
    opt, ls = _opt(RIPPLES, 40, trig)
    data = opt.data
    x0 = data.u[data.best_feasible()[0]]
    pts, infos = _ask(opt, ls)
    chain = ls.chains[0]
    assert ls.rugged_shares[40] >= trig["rugged_noise"]
    assert (chain.solver, chain.radius, chain.x0) == ("cobyqa", 0.2, tuple(x0.tolist()))
    assert infos == [{"phase": "local", "chain": 0}]
    # COBYQA's first interpolation point: its start moved by the initial radius in one coordinate
    step = (pts[0] - x0).abs()
    assert int((step > 1e-12).sum()) == 1 and 0.0 < float(step.max()) <= 0.2 + 1e-12
    # the chain survives on the data alone: a fresh search from the state asks the same
    fresh_opt, fresh = _opt(RIPPLES, 40, trig)
    fresh.load_state_dict(copy.deepcopy(ls.state_dict(data)), fresh_opt.data)
    (again,), _ = _ask(fresh_opt, fresh)
    assert torch.equal(again, pts[0]) and fresh.chains == ls.chains and not fresh.rugged_shares

    bowl_opt, smooth = _opt(BOWL, 40, trig)
    assert _ask(bowl_opt, smooth) == ([], [])
    assert not smooth.chains and smooth.rugged_shares[40] < trig["rugged_noise"]


@pytest.mark.parametrize("case", ["between turns", "before after", "off", "after the restarts"])
def test_the_test_runs_only_on_its_turns(case):
    n = {"between turns": 40 + RUGGED_TEST_EVERY - 1, "before after": 39}.get(case, 40)
    opt, ls = _opt(RIPPLES, n, None if case == "off" else _rugged(after=40))
    pts, _ = _ask(opt, ls, restarts=2 if case == "after the restarts" else 0)
    assert not ls.rugged_shares  # no fit
    if case == "after the restarts":  # the refinement chain (after = 2), untested
        assert pts and (ls.chains[0].solver, ls.chains[0].radius) == ("cobyla", ls.cfg.radius)
    else:
        assert pts == [] and not ls.chains


@pytest.mark.slow  # two short bo runs
def test_a_bo_run_hands_a_rugged_objective_to_the_chain_and_resumes_exactly(tmp_path):
    def make():
        return _opt(RIPPLES, 0, _rugged(after=15), n_init=12, num_restarts=2, raw_samples=64, mc_samples=32,
                    warm_fit_maxiter=10)[0]

    run(RIPPLES, make(), 26, tmp_path / "full", progress=False, fsync=False)
    df = read_run(tmp_path / "full")
    infos = [json.loads(a) for a in df["ask_info"]]
    tested = [i for i, a in enumerate(infos) if "rugged_noise" in a]
    assert tested and tested[0] == 15 and all((i - 15) % RUGGED_TEST_EVERY == 0 for i in tested)
    assert infos[15]["rugged_noise"] >= 2e-3 and infos[15]["phase"] == "local"
    assert all(a["phase"] != "local" for a in infos[:15])
    # interrupted inside the chain and resumed: the same samples
    run(RIPPLES, make(), 19, tmp_path / "cut", progress=False, fsync=False)
    run(RIPPLES, make(), 26, tmp_path / "cut", progress=False, fsync=False)
    cut = read_run(tmp_path / "cut")
    ucols = [c for c in df.columns if c.startswith("u") and c[1:].isdigit()]
    assert torch.equal(torch.tensor(cut[ucols].to_numpy()), torch.tensor(df[ucols].to_numpy()))
    assert list(cut["phase"]) == list(df["phase"])
