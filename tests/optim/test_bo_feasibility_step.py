"""bo's feasibility-phase model step (``feasibility_exploit_every``): the GP's most feasible
point, ``wingbo.optim.bo.acquisition.posterior_mean_most_feasible``, proposed in place of the
probability of feasibility's maximiser while no feasible point is known."""

from __future__ import annotations

import json

import pytest
import torch

from tests.optim.test_bo import FAST
from wingbo.optim.bo.config import ModelConfig
from wingbo.optim.bo.strategies import FeasibilityStepConfig
from wingbo.optim.bo.acquisition import posterior_mean_most_feasible
from wingbo.optim.bo.model import fit_gp
from wingbo.optim.registry import make_optimizer
from wingbo.problems.base import FunctionProblem
from wingbo.records import read_run
from wingbo.runner import run

CENTRE = (0.75, 0.7)


def _disk_slack(x: torch.Tensor) -> torch.Tensor:
    """``n x 2`` -> ``n``: >= 0 inside the disk of radius 0.12 about ``CENTRE``."""
    return 0.12 - (x - torch.tensor(CENTRE, dtype=x.dtype)).norm(dim=-1)


def _disk() -> FunctionProblem:
    """min x0 + x1 s.t. the point lies in a disk of radius 0.12 about (0.75, 0.7) in [0, 1]^2: a
    feasible region of 4.5 % of the box, which a small initial design misses."""

    def fn(x):
        return x[:, 0] + x[:, 1], _disk_slack(x).unsqueeze(-1)

    return FunctionProblem(fn, lower=[0, 0], upper=[1, 1], constraint_names=["disk"])


def _model(X: torch.Tensor):
    Y = torch.stack([X.sum(-1), _disk_slack(X)], -1)
    return fit_gp(X, Y, ModelConfig()), Y


def test_the_most_feasible_point_lies_inside_a_region_the_data_surround():
    # a 7 x 7 grid: the disk is covered, its centre is not a sample
    g = torch.linspace(0.05, 0.95, 7, dtype=torch.float64)
    X = torch.cartesian_prod(g, g)
    model, Y = _model(X)
    worst = X[int(torch.argmin(Y[:, 1]))]
    x = posterior_mean_most_feasible(model, torch.zeros(2, dtype=torch.float64), torch.ones(2, dtype=torch.float64),
                                     [worst], [], X, [], [float(Y[:, 1].std())], margin=0.1)
    assert x is not None
    # predicted feasible by a tenth of the slack's spread, and truly inside the disk
    post = model.posterior(x.reshape(1, 1, -1)).mean.detach().reshape(-1)
    assert float(post[1]) / float(Y[:, 1].std()) == pytest.approx(0.1, abs=1e-6)
    assert float(_disk_slack(x.unsqueeze(0))) > 0


def test_the_step_walks_the_violation_down_from_outside_the_data():
    # samples only in the lower-left quarter: every one infeasible
    X = torch.quasirandom.SobolEngine(2, scramble=True, seed=3).draw(20, dtype=torch.float64) * 0.5
    model, Y = _model(X)
    least = X[int(torch.argmax(Y[:, 1]))]
    x = posterior_mean_most_feasible(model, torch.zeros(2, dtype=torch.float64), torch.ones(2, dtype=torch.float64),
                                     [least], [], X, [], [float(Y[:, 1].std())], margin=0.1)
    assert x is not None
    assert float(_disk_slack(x.unsqueeze(0))) > float(Y[:, 1].max())  # less violated than every sample


def test_without_modelled_slacks_there_is_no_step():
    X = torch.rand(10, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    model = fit_gp(X, X.sum(-1, keepdim=True), ModelConfig())
    assert posterior_mean_most_feasible(model, torch.zeros(2, dtype=torch.float64), torch.ones(2, dtype=torch.float64),
                                        [X[0]], [], X, [], [], margin=0.1) is None


@pytest.mark.slow  # one short bo run each
@pytest.mark.parametrize("seed,after", [(0, 0), (1, 1)])  # seed 1: a feasibility phase of 4 asks
def test_the_step_alternates_in_the_feasibility_phase_only(tmp_path, seed, after):
    problem = _disk()
    opt = make_optimizer("bo", problem, seed=seed, n_init=4, **FAST, **{"feasibility-step.after": after})
    run(problem, opt, 20, tmp_path / "r", progress=False, fsync=False)
    df = read_run(tmp_path / "r")
    rows = [(r.phase, json.loads(r.ask_info).get("step")) for r in df.itertuples() if r.phase != "init"]
    infeasible = [step for phase, step in rows if phase.startswith("feasibility")]
    assert "feasibility-exploit" in infeasible
    # the first `after` asks are the probability of feasibility's, then every second is the step
    rest = len(infeasible) - after
    assert infeasible == ["acquisition"] * after + ["acquisition", "feasibility-exploit"] * (rest // 2) + \
        ["acquisition"] * (rest % 2)
    assert all(step != "feasibility-exploit" for phase, step in rows if not phase.startswith("feasibility"))
    assert df.feasible.astype(bool).any()


def test_the_defaults_take_the_optimum_step_after_ten_failed_asks_in_bo_only():
    problem = _disk()
    step = next(s for s in make_optimizer("bo", problem, seed=0).strategies if s.name == "feasibility-step")
    assert (step.cfg.every, step.cfg.after, step.cfg.margin) == (2, 10, 0.1)
    assert "feasibility-step" not in [s.name for s in make_optimizer("bo-grad", problem, seed=0).strategies]
    with pytest.raises(ValueError, match=r"need every >= 1, after >= 0 and margin > 0"):
        FeasibilityStepConfig(margin=0)


def test_the_optimum_step_tries_the_constrained_mean_optimum_first(tmp_path, monkeypatch):
    import wingbo.optim.bo.strategies.model_steps as bo_module

    calls = []
    real_feas = bo_module.posterior_mean_most_feasible

    def optimum(*args, **kw):
        calls.append("optimum")
        return None  # as when the posterior-mean feasible set is empty: the most feasible point follows

    def most_feasible(*args, **kw):
        calls.append("most-feasible")
        return real_feas(*args, **kw)

    monkeypatch.setattr(bo_module, "posterior_mean_optimum", optimum)
    monkeypatch.setattr(bo_module, "posterior_mean_most_feasible", most_feasible)
    problem = _disk()
    opt = make_optimizer("bo", problem, seed=0, n_init=4, **FAST, without=["endgame-exploit"],
                         **{"feasibility-step.every": 1, "feasibility-step.after": 0})
    run(problem, opt, 6, tmp_path / "r", progress=False, fsync=False)
    assert calls[:2] == ["optimum", "most-feasible"]
