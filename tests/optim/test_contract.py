"""The optimiser contract (``wingbo.optim.base``), checked for every registered method.

``OptimizerContract`` runs over one case per method of ``wingbo.optim.registry.METHODS`` on a
small function problem and on the hover problem at a coarse resolution (the multi-objective
methods, ``MULTI_OBJECTIVE``, on two-objective versions of both: ``MO_PROBLEMS``), plus BO variants
(trust region off, qLogNEI): ``ask(n)`` gives ``n x d`` float64 points in ``[0, 1]``; ``tell``
takes failed rows (NaN values); a ``state_dict`` round trip gives bit-identical next asks;
the same seed gives the same asks, another seed others; ``config()`` is JSON; a run
interrupted in the middle of a batch and resumed by the runner records the same samples as
an uninterrupted one. Options keep each case cheap: the budgets reach the model-based phase
of every method, not its performance.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import pandas as pd
import pytest
import torch

from wingbo.optim.registry import METHODS, MULTI_OBJECTIVE, PEERS, make_optimizer, missing_dependency
from wingbo.problems.base import FunctionProblem, KnownConstraint, KnownObjective, Outcome, Problem
from wingbo.records import read_run
from wingbo.runner import run

from tests.helpers import InterruptAfter


# ---------------------------------------------------------------------------------------- problems
def _quad(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """min (x0-1)^2 + (x1-1)^2 + (x2-0.5)^2  s.t.  x0 + x1 <= 1, x2 >= 0.2 (the unit cube)."""
    f = (x[:, 0] - 1) ** 2 + (x[:, 1] - 1) ** 2 + (x[:, 2] - 0.5) ** 2
    return f, torch.stack([1.0 - x[:, 0] - x[:, 1], x[:, 2] - 0.2], -1)


class Quad(FunctionProblem):
    """``_quad`` with autograd gradients on request and its second constraint known in closed form."""

    def __init__(self) -> None:
        super().__init__(_quad, lower=[0, 0, 0], upper=[1, 1, 1], constraint_names=["sum", "x2"], name="quad3")

    @property
    def known_constraints(self) -> tuple[KnownConstraint, ...]:
        return (KnownConstraint(1, lambda u: u[..., 2] - 0.2),)

    def _evaluate(self, u: torch.Tensor, with_gradients: bool) -> Outcome:
        out = super()._evaluate(u, with_gradients)
        if not with_gradients:
            return out
        x = u.detach().clone().requires_grad_(True)  # the box is the unit cube: d/du = d/dx
        f, s = _quad(x)
        og = torch.autograd.grad(f.sum(), x, retain_graph=True)[0]
        sg = torch.stack([torch.autograd.grad(s[:, j].sum(), x, retain_graph=True)[0] for j in range(2)], 1)
        return Outcome(out.objective, out.slacks, out.failed, out.messages, objective_grad=og, slack_grad=sg)


def _quad_mo(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``_quad``'s objective and ``x0 + x2 / 2`` (both minimised), ``_quad``'s constraints."""
    f, s = _quad(x)
    return torch.stack([f, x[:, 0] + 0.5 * x[:, 2]], -1), s


class QuadMO(FunctionProblem):
    """``_quad_mo`` (autograd gradients), its second objective and second constraint known in closed form."""

    def __init__(self) -> None:
        super().__init__(_quad_mo, lower=[0, 0, 0], upper=[1, 1, 1], constraint_names=["sum", "x2"],
                         name="quad3-mo", objective_names=("f", "g"), hypervolume_reference=(3.0, 2.0))

    @property
    def known_constraints(self) -> tuple[KnownConstraint, ...]:
        return (KnownConstraint(1, lambda u: u[..., 2] - 0.2),)

    @property
    def known_objectives(self) -> tuple[KnownObjective, ...]:
        return (KnownObjective(1, lambda u: u[..., 0] + 0.5 * u[..., 2]),)


def _hover() -> Problem:
    from wingbo.problems.hover import HoverProblem

    return HoverProblem(n_span=4, n_time=8)


def _hover_mo() -> Problem:
    from wingbo.problems.hover import HoverProblem

    return HoverProblem(n_span=4, n_time=8, objectives=("power", "tip_radius"))


PROBLEMS: dict[str, Callable[[], Problem]] = {"function": Quad, "hover": _hover}
#: the problems of the multi-objective methods (``MULTI_OBJECTIVE``), under the same case names
MO_PROBLEMS: dict[str, Callable[[], Problem]] = {"function": QuadMO, "hover": _hover_mo}


# ---------------------------------------------------------------------------------------- cases
_BO_FAST = {"num_restarts": 2, "raw_samples": 32, "mc_samples": 16, "warm_fit_maxiter": 10, "n_init": 4}
#: cheap options per method and problem (a method not named here runs with its defaults)
CHEAP: dict[str, dict[str, dict[str, Any]]] = {
    "bo": {"function": _BO_FAST, "hover": _BO_FAST},
    "bo-grad": {"function": {**_BO_FAST, "polish.max_evals": 4}, "hover": {**_BO_FAST, "polish.max_evals": 4}},
    "cand": {"function": {"n_init": 6, "n_candidates_per_dim": 50},
             "hover": {"n_init": 16, "n_candidates_per_dim": 20}},
    "reference": {"function": {"n_init": 8, "n_starts": 2}, "hover": {"n_init": 8, "n_starts": 2}},
    **{m: {p: {"num_restarts": 2, "raw_samples": 32, "mc_samples": 16, "acq_maxiter": 5, "warm_fit_maxiter": 10,
               "n_init": 4}
           for p in ("function", "hover")} for m in ("mobo", "mobo-grad")},
    # peers: their model-based phase after 4 points; Optuna's GP sampler and Ax fit a GP per ask (seconds
    # each), so their contract runs in the initialisation phase and tests/optim/test_peers.py runs their models
    "optuna-tpe": {"function": {"n_startup_trials": 4}},
    "optuna-gp": {"function": {"n_startup_trials": 12}},
    "ax": {"function": {"initialization_budget": 12}},
    "cma": {"function": {"popsize": 4}},
    **{m: {"function": {"n_init": 3, "maxfev": 6}} for m in ("cobyqa", "cobyla")},
    "de": {"function": {"popsize": 1}},
    "egobox": {"function": {"n_doe": 4}},
    "optuna-nsga2": {"function": {"population_size": 4}},
    "pymoo-nsga2": {"function": {"pop_size": 4}},
}
#: points told before the checks: the initial design and one model-based batch
WARM: dict[str, dict[str, int]] = {"bo": {"function": 6, "hover": 6}, "bo-grad": {"function": 6, "hover": 6},
                                   "cand": {"function": 8, "hover": 18},
                                   "reference": {"function": 10, "hover": 10},
                                   **{m: {"function": 6, "hover": 6} for m in ("mobo", "mobo-grad")},
                                   **{m: {"function": 5} for m in PEERS}}

#: methods whose every case is in the full tier: the peers (the quick tier runs each once through
#: tests/optim/test_peers.py) and mobo (seconds per qLogNEHVI ask; mobo-grad's quick cases run the same code)
SLOW_METHODS = set(PEERS) | {"mobo"}

#: budgets of the runner's resume check (at least ``WARM``)
RUNNER_BUDGET: dict[str, int] = {"bo": 6, "bo-grad": 6, "mobo": 6, "mobo-grad": 6}


def _has_hypers(state: dict[str, Any]) -> bool:
    return state["extra"]["hypers"] is not None  # a fitted GP is part of the state


@dataclass(frozen=True)
class Case:
    """One method on one problem with its options; ``warm`` points told before the checks,
    asks of ``q`` points."""

    method: str
    problem: str
    options: dict[str, Any] = field(default_factory=dict)
    warm: int = 4
    q: int = 2
    #: an extra check of the state after the warm-up (method-specific content)
    state_check: Callable[[dict[str, Any]], bool] | None = None

    @property
    def id(self) -> str:
        extra = [f"{k}={v}" for k, v in self.options.items() if k not in CHEAP.get(self.method, {}).get(self.problem, {})]
        return "-".join([self.method, self.problem, *extra])

    def make(self, problem: Problem, seed: int):
        return make_optimizer(self.method, problem, seed=seed, **self.options)

    def new_problem(self) -> Problem:
        return (MO_PROBLEMS if self.method in MULTI_OBJECTIVE else PROBLEMS)[self.problem]()


def _case(method: str, problem: str, **extra: Any) -> Case:
    return Case(method, problem, {**CHEAP.get(method, {}).get(problem, {}), **extra},
                WARM.get(method, {}).get(problem, 4),
                state_check=_has_hypers if method in ("bo", "mobo", "mobo-grad") else None)


#: every registered method on every problem (the peers on the function problem only: they see nothing but
#: the Problem protocol, and tests/optim/test_peers.py runs them on a suite problem), and BO variants
CASES = [_case(m, p) for m in METHODS for p in PROBLEMS if m not in PEERS or p == "function"]
CASES += [_case("bo", "function", trust_region=False),
          # bo's local search (COBYLA) from the first BO ask on: its replay in the state round trip and the runner's resume
          _case("bo", "function", **{"local-search.after": 0})]


def params(cases: list[Case], also_slow: frozenset[str] = frozenset()) -> list:
    """The cases as pytest params; the hover problem, the BO variants, ``SLOW_METHODS`` and
    ``also_slow`` in the full tier only."""
    def slow(c: Case) -> bool:
        return (c.problem == "hover" or c.method in SLOW_METHODS or c.method in also_slow
                or bool(set(c.options) - set(CHEAP.get(c.method, {}).get(c.problem, {}))))

    def marks(c: Case) -> list:
        why = missing_dependency(c.method)
        return ([pytest.mark.slow] if slow(c) else []) + ([pytest.mark.skip(reason=why)] if why else [])

    return [pytest.param(c, id=c.id, marks=marks(c)) for c in cases]


# ---------------------------------------------------------------------------------------- helpers
def _evaluate(opt, problem: Problem, u: torch.Tensor) -> Outcome:
    return problem.evaluate(u, with_gradients=opt.wants_gradients)


def _advance(opt, problem: Problem, until: int, q: int) -> list[torch.Tensor]:
    """Ask and tell in batches of ``q`` until ``until`` points are told; the asks."""
    asks = []
    while opt.n_told < until:
        u = opt.ask(min(q, until - opt.n_told))
        asks.append(u)
        opt.tell(u, _evaluate(opt, problem, u))
    return asks


def _failed(outcome: Outcome, rows: list[int]) -> Outcome:
    """``outcome`` with ``rows`` failed: NaN values (and gradients), ``failed`` set."""
    idx = torch.as_tensor(rows, dtype=torch.long)

    def nan(t):
        if t is None:
            return None
        t = t.clone()
        t[idx] = float("nan")
        return t

    failed = outcome.failed.clone()
    failed[idx] = True
    msgs = tuple("forced failure" if i in rows else outcome.message(i) for i in range(outcome.n))
    return Outcome(nan(outcome.objective), nan(outcome.slacks), failed, msgs, nan(outcome.penalized),
                   objective_grad=nan(outcome.objective_grad), slack_grad=nan(outcome.slack_grad),
                   objectives=nan(outcome.objectives), objectives_grad=nan(outcome.objectives_grad))


def _without_timings(info: Any) -> Any:
    if isinstance(info, dict):
        return {k: _without_timings(v) for k, v in info.items() if not k.endswith("_seconds")}
    if isinstance(info, list):
        return [_without_timings(v) for v in info]
    return info


def _assert_same(a: Any, b: Any, path: str = "state") -> None:
    """Exact equality of nested states (tensors and arrays bit for bit, NaN equal to NaN)."""
    assert type(a) is type(b), f"{path}: {type(a).__name__} != {type(b).__name__}"
    if isinstance(a, dict):
        assert list(a) == list(b), f"{path}: keys {list(a)} != {list(b)}"
        for k in a:
            _assert_same(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), f"{path}: length {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, torch.Tensor):
        torch.testing.assert_close(a, b, rtol=0, atol=0, equal_nan=True, msg=lambda m: f"{path}: {m}")
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=path)
    elif isinstance(a, float) and math.isnan(a):
        assert math.isnan(b), path
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def _saved(state: dict[str, Any]) -> dict[str, Any]:
    """``state`` after ``torch.save`` and ``torch.load`` (as in a checkpoint)."""
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=False)


# ---------------------------------------------------------------------------------------- the contract
@pytest.mark.parametrize("case", params(CASES))
class TestOptimizerContract:
    """The contract of ``wingbo.optim.base.Optimizer``, for one case (method, problem, options)."""

    def test_ask_shape_and_range(self, case):
        problem = case.new_problem()
        opt = case.make(problem, seed=0)
        with pytest.raises(ValueError):
            opt.ask(0)
        sizes = iter((1, case.q, 3))
        while opt.n_told <= case.warm:  # through the initial design (and a mixed batch) into the model phase
            n = next(sizes, 1)
            u = opt.ask(n)
            assert u.shape == (n, problem.dim) and u.dtype == torch.float64
            assert bool(torch.isfinite(u).all()) and bool(((u >= 0) & (u <= 1)).all())
            assert isinstance(opt.last_ask_info, dict) and "phase" in opt.last_ask_info
            opt.tell(u, _evaluate(opt, problem, u))
        assert opt.n_asked == opt.n_told == len(opt.data)

    def test_tell_accepts_failed_rows(self, case):
        problem = case.new_problem()
        opt = case.make(problem, seed=0)
        u = opt.ask(case.q)
        opt.tell(u, _failed(_evaluate(opt, problem, u), list(range(case.q))))  # a whole batch failed
        while opt.n_told < case.warm:  # one failed row in every further batch
            u = opt.ask(case.q)
            assert u.shape == (case.q, problem.dim) and bool(((u >= 0) & (u <= 1)).all())
            opt.tell(u, _failed(_evaluate(opt, problem, u), [0]))
        assert int(opt.data.failed.sum()) == case.q + (opt.n_told - case.q) // case.q
        u = opt.ask(1)
        assert u.shape == (1, problem.dim) and bool(torch.isfinite(u).all()) and bool(((u >= 0) & (u <= 1)).all())

    def test_state_round_trip_gives_identical_next_asks(self, case):
        problem = case.new_problem()
        a = case.make(problem, seed=2)
        _advance(a, problem, case.warm, case.q)
        state = a.state_dict()
        if case.state_check is not None:
            assert case.state_check(state)
        b = case.make(problem, seed=3)  # the seed comes from the state too
        b.load_state_dict(_saved(state))
        for n in (case.q, 1):
            ua, ub = a.ask(n), b.ask(n)
            assert torch.equal(ua, ub)
            assert _without_timings(a.last_ask_info) == _without_timings(b.last_ask_info)
            out = _evaluate(a, problem, ua)
            a.tell(ua, out)
            b.tell(ub, out)
        _assert_same(a.state_dict(), b.state_dict())

    def test_same_seed_same_asks_other_seed_other_asks(self, case):
        problem = case.new_problem()
        a, b, c = case.make(problem, seed=5), case.make(problem, seed=5), case.make(problem, seed=6)
        asks_a = _advance(a, problem, case.warm, case.q)
        asks_b = _advance(b, problem, case.warm, case.q)
        assert all(torch.equal(x, y) for x, y in zip(asks_a, asks_b)) and len(asks_a) == len(asks_b)
        assert not torch.equal(asks_a[0], c.ask(case.q))

    def test_config_is_json(self, case):
        problem = case.new_problem()
        opt = case.make(problem, seed=4)
        for cfg in (opt.config(), (_advance(opt, problem, case.q, case.q), opt.config())[1]):
            text = json.dumps(cfg, allow_nan=False)
            assert json.loads(text) == cfg
            assert cfg["name"] == opt.name == case.method and cfg["seed"] == 4


# the function problem is enough for the runner's resume
# (bo's in the full tier: 5 s, and bo-grad's runs the same resume code in the quick tier)
@pytest.mark.parametrize("case", params([c for c in CASES if c.problem == "function"], frozenset({"bo"})))
def test_runner_resumes_exactly(case, tmp_path):
    """Through the runner: the same seed records the same samples, and so does a run
    interrupted in the middle of its last batch and resumed from its checkpoint."""
    problem = case.new_problem()
    budget, q = max(RUNNER_BUDGET.get(case.method, 8), case.warm), case.q
    cols = ["eval_index", "iteration", "batch_position", "u0", "u1", "u2", "objective", "slack_sum", "slack_x2",
            "failed"] + ([f"objective_{n}" for n in problem.objective_names] if problem.n_objectives > 1 else [])

    def go(name, evaluator=None):
        return run(problem, case.make(problem, 0), budget, tmp_path / name, batch_size=q, progress=False,
                   fsync=False, evaluator=evaluator)

    def samples(name):
        return read_run(tmp_path / name)[cols].reset_index(drop=True)

    go("a")
    go("b")
    a = samples("a")
    assert len(a) == budget
    pd.testing.assert_frame_equal(a, samples("b"), obj=f"{case.id}: same seed")
    s = go("c", evaluator=InterruptAfter(budget))  # the last batch half recorded
    assert s.status == "interrupted"
    go("c")
    pd.testing.assert_frame_equal(a, samples("c"), obj=f"{case.id}: interrupted + resumed")
