"""bo as a core plus strategies: a user-written strategy through the runner, a preset less one,
and the declared step variables (``wingbo.optim.bo.discrete``)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import pytest
import torch

from wingbo.optim.bo import BayesianOptimizer, BOConfig
from wingbo.optim.bo.discrete import StepGrid
from wingbo.optim.bo.strategies import AskState, Strategy
from wingbo.optim.registry import make_optimizer
from wingbo.problems.base import FunctionProblem, Outcome, Problem
from wingbo.records import read_run
from wingbo.runner import run

FAST = dict(num_restarts=2, raw_samples=32, mc_samples=16, warm_fit_maxiter=10, n_init=4)


def _quad() -> FunctionProblem:
    def fn(x):  # min (x0 - 0.3)^2 + (x1 - 0.6)^2 s.t. x0 + x1 <= 1.2
        return (x[:, 0] - 0.3) ** 2 + (x[:, 1] - 0.6) ** 2, (1.2 - x[:, 0] - x[:, 1]).unsqueeze(-1)

    return FunctionProblem(fn, lower=[0, 0], upper=[1, 1], constraint_names=["sum"])


@dataclass(frozen=True)
class CentreConfig:
    after: int = 5
    """Propose the centre once this many points are told."""


@dataclass
class CentreOnce(Strategy):
    """A user's strategy: once ``after`` points are told, one ask is the cube's centre."""

    cfg: CentreConfig = field(default_factory=CentreConfig)
    name = "centre-once"

    def __post_init__(self) -> None:
        self.done = False

    def wants(self, state: AskState) -> bool:
        return not self.done and state.opt.n_told >= self.cfg.after

    def propose(self, state: AskState):
        self.done = True
        return [torch.full((state.opt.dim,), 0.5, dtype=torch.float64)], [{"phase": "centre"}]

    def state_dict(self, data):
        return {"done": self.done}

    def load_state_dict(self, state, data):
        self.done = bool(state.get("done", False))


@pytest.mark.slow  # three short bo runs through the runner
def test_bo_core_plus_a_user_strategy_runs_through_the_runner_and_resumes(tmp_path):
    problem = _quad()

    def make():
        return BayesianOptimizer(2, 1, seed=0, config=BOConfig.from_options(**FAST), strategies=[CentreOnce()])

    s = run(problem, make(), 8, tmp_path / "a", progress=False, fsync=False)
    assert s.n_evaluations == 8
    df = read_run(tmp_path / "a").sort_values("eval_index")
    phases = [json.loads(i)["phase"] for i in df["ask_info"]]
    assert phases[:4] == ["init"] * 4 and phases[5] == "centre" and phases.count("centre") == 1
    assert df[["u0", "u1"]].iloc[5].tolist() == [0.5, 0.5]
    assert {"tr", "feasibility-tr", "feasibility"} & set(phases[4:])  # the core proposes the rest
    meta = json.loads((tmp_path / "a" / "run.json").read_text())
    assert meta["optimizer"]["strategies"] == {"centre-once": {"after": 5}}
    run(problem, make(), 6, tmp_path / "b", progress=False, fsync=False)  # stopped after the centre
    run(problem, make(), 8, tmp_path / "b", progress=False, fsync=False)  # resumed: its state says done
    cols = ["u0", "u1", "objective"]
    assert read_run(tmp_path / "b").sort_values("eval_index")[cols].reset_index(drop=True).equals(
        df[cols].reset_index(drop=True))


def test_a_preset_less_one_strategy():
    problem = _quad()
    full = make_optimizer("bo", problem, seed=0)
    assert [s.name for s in full.strategies] == ["local-search", "step-neighbours", "endgame-exploit",
                                                 "feasibility-step"]
    less = make_optimizer("bo", problem, seed=0, without=["local-search"])
    assert [s.name for s in less.strategies] == ["step-neighbours", "endgame-exploit", "feasibility-step"]
    assert not full.strategies[1].wants(AskState(full, 1))  # no step variables: never
    grad = make_optimizer("bo-grad", problem, seed=0)
    assert [s.name for s in grad.strategies] == ["polish"] and grad.wants_gradients and grad.n_init == 4
    assert not make_optimizer("bo-grad", problem, seed=0, without=["polish"]).wants_gradients


def test_step_grid_rounds_onto_its_values():
    g = StepGrid({0: 0.25}, 2)
    X = torch.tensor([[0.1, 0.1], [0.13, 0.7], [0.99, 0.3]], dtype=torch.float64)
    assert g.round(X).tolist() == [[0.0, 0.1], [0.25, 0.7], [1.0, 0.3]]
    assert g.free == [1] and bool(g) and not StepGrid({}, 2)
    assert StepGrid({0: 0.3}, 1).round(torch.tensor([[0.99]], dtype=torch.float64)).item() == pytest.approx(0.9)
    with pytest.raises(ValueError, match="step variable 2"):
        StepGrid({2: 0.1}, 2)


class Stepped(Problem):
    """min (x0 - 2.4)^2 + (x1 - 0.3)^2 on [0, 5] x [0, 1], x0 an integer (declared, rounded)."""

    name = "stepped"
    dim = 2
    constraint_names = ("c",)

    @property
    def variable_steps(self):
        return {0: 1.0}

    @property
    def raw_bounds(self):
        return torch.tensor([[0.0, 0.0], [5.0, 1.0]], dtype=torch.float64)

    def _evaluate(self, u, with_gradients):
        x0 = torch.round(5 * u[:, 0])
        f = (x0 - 2.4) ** 2 + (u[:, 1] - 0.3) ** 2
        return Outcome(f, (1.5 - u[:, 1]).unsqueeze(-1), torch.zeros(u.shape[0], dtype=torch.bool))


@pytest.mark.slow  # a short bo run
def test_bo_proposes_only_grid_points_of_declared_step_variables():
    problem = Stepped()
    opt = make_optimizer("bo", problem, seed=0, **FAST)
    assert opt.grid.steps == {0: 0.2} and opt.config()["steps"] == {"0": 0.2}
    phases = []
    while opt.n_told < 9:
        u = opt.ask(1)
        phases.append(opt.last_ask_info["phase"])
        k = u[0, 0] / 0.2
        assert float((k - torch.round(k)).abs()) < 1e-12, u
        opt.tell(u, problem.evaluate(u))
    assert "tr" in phases
    assert float(5 * opt.data.u[opt.data.best_feasible()[0], 0]) == pytest.approx(2.0)


def test_pressure_vessel_declares_its_thicknesses():
    from wingbo.problems.registry import make_problem

    p = make_problem("pressure-vessel")
    assert p.variable_steps == {0: 0.0625, 1: 0.0625} and p.describe()["steps"] == {0: 0.0625, 1: 0.0625}
    u = torch.tensor([[0.0801, 0.0440, 0.8, 0.6]], dtype=torch.float64)
    on = StepGrid.from_problem(p).round(u)
    assert on[0, :2].tolist() == pytest.approx([0.08125, 0.04375], abs=1e-15)
    a, b = p.evaluate(u), p.evaluate(on)  # the problem rounds them for objective and slacks alike
    assert torch.equal(a.objective, b.objective) and torch.allclose(a.slacks, b.slacks, rtol=1e-12)


def test_step_neighbours_start_one_grid_step_from_the_incumbent():
    problem = Stepped()
    opt = make_optimizer("bo", problem, seed=0, **FAST)
    u = torch.tensor([[0.4, 0.2], [0.6, 0.9], [0.0, 0.5], [1.0, 0.1]], dtype=torch.float64)
    opt.tell(u, problem.evaluate(u))  # the incumbent: x0 = 2 (u0 = 0.4)
    sn = opt.strategies[1]
    assert sn.name == "step-neighbours" and sn.wants(AskState(opt, 1))
    opt.trust_region.restarts = 1
    assert sn.propose(AskState(opt, 1)) == ([], [])  # before the second restart: nothing
    opt.trust_region.restarts = 2
    (x,), (info,) = sn.propose(AskState(opt, 1))
    assert x.tolist() == pytest.approx([0.2, 0.2]) and info == {"phase": "local", "chain": 0}
    assert sn.chains[0].x0 == pytest.approx((0.2, 0.2)) and sn.chains[0].radius == 0.05
