"""The runner: budget and batches, failed rows, determinism, Ctrl-C, resume (also after SIGKILL).

Every registered method through the runner: ``tests/optim/test_contract.py``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from wingbo.optim.base import Optimizer
from wingbo.optim.baselines import RandomSearch, SobolSearch
from wingbo.optim.registry import OptionError, make_optimizer
from wingbo.problems.base import FunctionProblem, Outcome
from wingbo.records import CHECKPOINT_FILE, PARTS_DIR, RUN_FILE, read_metadata, read_run
from wingbo.errors import EvaluationError, RunConfigError
from wingbo.runner import run

from tests.helpers import InterruptAfter

HERE = Path(__file__).resolve().parent

# the columns that must agree between runs with the same seed (no run id, no timings)
SAMPLE_COLUMNS = ["eval_index", "iteration", "batch_position", "batch_size", "phase", "x0", "x1", "x2", "u0", "u1",
                  "u2", "objective", "penalized_objective", "slack_disc", "feasible", "failed", "message"]


def toy_fn(x, delay: float = 0.0):
    """A 3-D problem: quadratic objective, one disc constraint, NaN (a failed row) where x0 > 0.8."""
    if delay:
        time.sleep(delay * x.shape[0])
    f = (x - 0.3).pow(2).sum(-1)
    f = torch.where(x[:, 0] > 0.8, torch.full_like(f, float("nan")), f)
    return f, (0.8 - x.pow(2).sum(-1)).unsqueeze(-1)


def toy_problem(delay: float = 0.0) -> FunctionProblem:
    return FunctionProblem(lambda x: toy_fn(x, delay), lower=[-1, -1, -1], upper=[1, 1, 1],
                           constraint_names=["disc"], name="toy")


class LocalSearch(Optimizer):
    """An adaptive toy optimiser: random points first, then perturbations of the best so far,
    with a step length adapted from the told outcomes (so resume must restore data and state)."""

    name = "localsearch"

    def __init__(self, dim, n_constraints=0, seed=0, known_constraints=(), n_init=4):
        super().__init__(dim, n_constraints, seed, known_constraints)
        self.n_init, self.step = n_init, 0.3

    @classmethod
    def from_problem(cls, problem, seed=0, **options):
        return cls(problem.dim, problem.n_constraints, seed=seed, **options)

    def _ask(self, n):
        if self.n_asked < self.n_init:
            self.last_ask_info = {"phase": "init"}
            return torch.rand(n, self.dim, generator=self.generator, dtype=torch.float64)
        best = self.data.best_feasible()
        centre = self.data.u[best[0]] if best else torch.full((self.dim,), 0.5, dtype=torch.float64)
        self.last_ask_info = {"phase": "local", "step": self.step}
        return centre + self.step * torch.randn(n, self.dim, generator=self.generator, dtype=torch.float64)

    def _tell(self, u, outcome):
        self.step *= 0.9 if bool(outcome.feasible.any()) else 1.1

    def _extra_state(self):
        return {"step": self.step}

    def _load_extra_state(self, state):
        self.step = state["step"]


def _run(tmp_path, name, opt_cls=LocalSearch, seed=0, budget=20, batch_size=3, problem=None, **kw):
    problem = problem or toy_problem()
    opt = opt_cls.from_problem(problem, seed=seed)
    return run(problem, opt, budget, tmp_path / name, batch_size=batch_size, progress=False, fsync=False, **kw)


def _samples(run_dir, columns=SAMPLE_COLUMNS):
    return read_run(run_dir)[columns].reset_index(drop=True)


# ---------------------------------------------------------------------------------------- basics
def test_budget_and_batch_truncation(tmp_path):
    s = _run(tmp_path, "a", budget=10, batch_size=4)
    df = read_run(tmp_path / "a")
    assert s.completed and s.n_evaluations == 10 == len(df)
    assert df["eval_index"].tolist() == list(range(10))
    assert df["iteration"].tolist() == [0] * 4 + [1] * 4 + [2] * 2
    assert df["batch_size"].tolist() == [4] * 8 + [2] * 2
    assert df["batch_position"].tolist() == [0, 1, 2, 3, 0, 1, 2, 3, 0, 1]
    assert df["phase"].tolist()[:4] == ["init"] * 4
    assert (df["eval_seconds"] >= 0).all() and (df["ask_seconds"] >= 0).all()
    assert df["run_id"].nunique() == 1 and (df["method"] == "localsearch").all()
    meta = read_metadata(tmp_path / "a")
    assert meta["status"] == "completed" and meta["budget"] == 10 and meta["n_evaluations"] == 10
    assert meta["versions"]["torch"] and meta["problem"]["name"] == "toy"
    assert len(list((tmp_path / "a" / PARTS_DIR).glob("*.parquet"))) == 1  # compacted


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_failed_rows_are_recorded_and_told(tmp_path):
    problem = toy_problem()
    opt = RandomSearch.from_problem(problem, seed=1)
    run(problem, opt, 40, tmp_path / "f", batch_size=5, progress=False, fsync=False)
    df = read_run(tmp_path / "f")
    failed = df["failed"].to_numpy()
    assert failed.any() and not failed.all()
    assert (df.loc[failed, "message"] == "non-finite output (objective = nan)").all()
    assert not df.loc[failed, "feasible"].any()
    assert opt.n_told == 40 and torch.equal(opt.data.failed, torch.tensor(failed))
    np.testing.assert_array_equal(opt.data.u.numpy(), df[["u0", "u1", "u2"]].to_numpy())
    # a whole batch raising inside the function is recorded too
    bad = FunctionProblem(lambda x: 1 / 0, lower=[0, 0], upper=[1, 1], constraint_names=["c"])
    with pytest.raises(EvaluationError, match=r"all 3 evaluations so far failed \(first: ZeroDivisionError"):
        run(bad, SobolSearch.from_problem(bad), 3, tmp_path / "g", progress=False, fsync=False)
    dg = read_run(tmp_path / "g")
    assert dg["failed"].all() and dg["message"].str.contains("ZeroDivisionError").all()
    assert read_metadata(tmp_path / "g")["status"] == "failed"


def test_a_problem_that_always_raises_stops_with_a_clear_error_not_best_nan(tmp_path):
    bad = FunctionProblem(lambda x: 1 / 0, lower=[0, 0], upper=[1, 1], constraint_names=["c"])
    with pytest.raises(EvaluationError) as info:
        run(bad, RandomSearch.from_problem(bad, seed=0), 50, tmp_path / "g", batch_size=4, progress=False,
            fsync=False)
    assert str(info.value) == (f"{tmp_path / 'g'}: all 12 evaluations so far failed (first: ZeroDivisionError: "
                               "division by zero); the problem cannot be evaluated as it stands: fix it, then start a "
                               "new run (the records are kept)")
    assert len(read_run(tmp_path / "g")) == 12  # stopped after 3 batches of 4, not after the budget of 50


@pytest.mark.parametrize("cls", [SobolSearch, RandomSearch, LocalSearch])
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_same_seed_same_samples(tmp_path, cls):
    _run(tmp_path, "a", cls, seed=5)
    _run(tmp_path, "b", cls, seed=5)
    _run(tmp_path, "c", cls, seed=6)
    pd.testing.assert_frame_equal(_samples(tmp_path / "a"), _samples(tmp_path / "b"))
    assert not _samples(tmp_path / "a")[["u0"]].equals(_samples(tmp_path / "c")[["u0"]])


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_sobol_batches_follow_one_sequence(tmp_path):
    _run(tmp_path, "q1", SobolSearch, batch_size=1, budget=12)
    _run(tmp_path, "q5", SobolSearch, batch_size=5, budget=12)
    cols = ["u0", "u1", "u2"]
    pd.testing.assert_frame_equal(_samples(tmp_path / "q1", cols), _samples(tmp_path / "q5", cols))


def test_progress_bar(tmp_path, capsys):
    problem = toy_problem()
    run(problem, SobolSearch.from_problem(problem), 4, tmp_path / "p", progress=True, fsync=False)
    err = capsys.readouterr().err
    assert "4/4" in err and "feasible" in err


# ---------------------------------------------------------------------------------------- Ctrl-C and resume
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_ctrl_c_stops_cleanly_and_resume_matches(tmp_path, capsys):
    ref = _run(tmp_path, "ref")
    s = _run(tmp_path, "x", evaluator=InterruptAfter(8))
    assert s.status == "interrupted" and s.n_evaluations == 7
    assert "to resume" in capsys.readouterr().err
    assert read_metadata(tmp_path / "x")["status"] == "interrupted"
    assert len(read_run(tmp_path / "x")) == 7
    s2 = _run(tmp_path, "x")
    assert s2.completed and s2.resumed and s2.n_new == 13 and s2.n_evaluations == 20
    pd.testing.assert_frame_equal(_samples(tmp_path / "x"), _samples(tmp_path / "ref"))
    assert s2.best_eval_index == ref.best_eval_index and s2.best_objective == ref.best_objective


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_resume_without_checkpoint_replays(tmp_path):
    _run(tmp_path, "ref")
    _run(tmp_path, "x", evaluator=InterruptAfter(11))
    (tmp_path / "x" / CHECKPOINT_FILE).unlink()
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # the replay must reproduce every ask exactly
        _run(tmp_path, "x")
    pd.testing.assert_frame_equal(_samples(tmp_path / "x"), _samples(tmp_path / "ref"))


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_resume_refuses_a_different_run_and_extends_the_budget(tmp_path):
    _run(tmp_path, "x", budget=9)
    with pytest.raises(RunConfigError, match="seed"):
        _run(tmp_path, "x", budget=9, seed=1)
    with pytest.raises(RunConfigError, match="batch_size"):
        _run(tmp_path, "x", budget=9, batch_size=2)
    with pytest.raises(RunConfigError, match="method"):
        _run(tmp_path, "x", SobolSearch, budget=9)
    with pytest.raises(RunConfigError, match="shrink"):
        _run(tmp_path, "x", budget=5)
    with pytest.raises(RunConfigError, match="problem"):
        _run(tmp_path, "x", budget=9, problem=FunctionProblem(toy_fn, lower=[-2, -1, -1], upper=[1, 1, 1],
                                                               constraint_names=["disc"], name="toy"))
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "file.txt").write_text("x")
    with pytest.raises(RunConfigError, match="not a wingbo run"):
        _run(tmp_path, "junk")
    s = _run(tmp_path, "x", budget=15)
    assert s.n_evaluations == 15 and s.n_new == 6
    assert read_metadata(tmp_path / "x")["budget"] == 15
    assert read_run(tmp_path / "x")["eval_index"].tolist() == list(range(15))


class LocalSearchWithStep0(LocalSearch):
    """LocalSearch as a later version: with an option added since, ``step0`` (the first step
    length), whose value before it existed was 0.3."""

    options_before_added = {"step0": 0.3}

    def __init__(self, dim, n_constraints=0, seed=0, known_constraints=(), n_init=4, step0=0.3):
        super().__init__(dim, n_constraints, seed, known_constraints, n_init)
        self.step = self.step0 = step0

    def config(self):
        return {**super().config(), "step0": self.step0}


class LocalSearchWithStep0NoTable(LocalSearchWithStep0):
    options_before_added = {}


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_resume_accepts_an_option_added_since_at_its_before_value_only(tmp_path):
    problem = toy_problem()
    _run(tmp_path, "x", budget=9)  # the older version: its run.json has no step0
    stored = read_metadata(tmp_path / "x")["optimizer"]
    assert "step0" not in stored
    # another value than the one before the option existed, or no such value known: refused,
    # with the message of any other difference
    for opt in (LocalSearchWithStep0.from_problem(problem, seed=0, step0=0.5),
                LocalSearchWithStep0NoTable.from_problem(problem, seed=0)):
        with pytest.raises(RunConfigError) as info:
            run(problem, opt, 15, tmp_path / "x", batch_size=3, progress=False, fsync=False)
        assert str(info.value) == (f"{tmp_path / 'x'} holds a different run (optimizer: stored {stored!r}, "
                                   f"now {opt.config()!r}); use another run directory")
    # the before value excuses a missing entry only: a stored step0 of 0.5 is a difference
    run_json = tmp_path / "x" / RUN_FILE
    text = run_json.read_text()
    meta = json.loads(text)
    meta["optimizer"]["step0"] = 0.5
    run_json.write_text(json.dumps(meta))
    with pytest.raises(RunConfigError, match=r"optimizer: stored .*'step0': 0\.5.*now .*'step0': 0\.3"):
        run(problem, LocalSearchWithStep0.from_problem(problem, seed=0), 15, tmp_path / "x", batch_size=3,
            progress=False, fsync=False)
    run_json.write_text(text)
    # at that value: resumed, exactly as an uninterrupted run
    s = run(problem, LocalSearchWithStep0.from_problem(problem, seed=0), 15, tmp_path / "x", batch_size=3,
            progress=False, fsync=False)
    assert s.n_evaluations == 15 and s.n_new == 6
    assert read_metadata(tmp_path / "x")["optimizer"] == stored
    _run(tmp_path, "w", budget=15)
    assert _samples(tmp_path / "x").equals(_samples(tmp_path / "w"))


def _child(run_dir: str, budget: int, batch_size: int, delay: float) -> None:  # pragma: no cover - subprocess
    problem = toy_problem(delay)
    run(problem, LocalSearch.from_problem(problem, seed=0), budget, run_dir, batch_size=batch_size, progress=False)


@pytest.mark.slow  # a subprocess killed and resumed
def test_resume_after_sigkill_matches_uninterrupted(tmp_path, pause_hook):
    budget, q = 30, 3
    run_dir = tmp_path / "killed"
    code = (f"import sys; sys.path.insert(0, {str(HERE)!r}); import test_runner as t; "
            f"t._child({str(run_dir)!r}, {budget}, {q}, 0.0)")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE.parent), os.environ.get("PYTHONPATH", "")]),
           **pause_hook.env(11)}  # the child pauses after 11 recorded evaluations: SIGKILL it there
    child = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert pause_hook.wait(child) == ["killed"]
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
    n_before = len(read_run(run_dir))
    assert n_before == 11
    assert read_metadata(run_dir)["status"] == "running"  # it never got to say otherwise
    s = _run(tmp_path, "killed", budget=budget, batch_size=q)
    _run(tmp_path, "ref", budget=budget, batch_size=q)
    df = read_run(run_dir)
    assert s.completed and len(df) == budget and df["eval_index"].is_unique
    assert s.n_new == budget - n_before
    pd.testing.assert_frame_equal(_samples(run_dir), _samples(tmp_path / "ref"))


def test_lock_refuses_a_second_writer(tmp_path):
    import fcntl

    _run(tmp_path, "x", budget=3)
    with open(tmp_path / "x" / ".lock", "a+") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(RunConfigError, match="in use"):
            _run(tmp_path, "x", budget=6)


# ---------------------------------------------------------------------------------------- gradients, evaluators
class GradProblem(FunctionProblem):
    """A FunctionProblem that also returns exact gradients w.r.t. the unit cube when asked."""

    def _evaluate(self, u, with_gradients):
        out = super()._evaluate(u, with_gradients)
        if not with_gradients:
            return out
        x, span = self.to_box(u), self.upper - self.lower
        return Outcome(out.objective, out.slacks, out.failed, out.messages,
                       objective_grad=2 * (x - 0.3) * span, slack_grad=(-span).expand(u.shape[0], 1, -1).clone())


def grad_problem():
    return GradProblem(lambda x: ((x - 0.3).pow(2).sum(-1), (1 - x.sum(-1)).unsqueeze(-1)), lower=[-1, -1],
                       upper=[1, 1], constraint_names=["c"], name="quad2")


class GradientRandom(RandomSearch):
    name = "gradrandom"
    wants_gradients = True

    def _tell(self, u, outcome):
        self.last_told = outcome


def test_gradients_are_requested_recorded_and_told(tmp_path):
    problem = grad_problem()
    opt = GradientRandom.from_problem(problem, seed=0)
    run(problem, opt, 4, tmp_path / "g", batch_size=2, progress=False, fsync=False)
    df = read_run(tmp_path / "g")
    x = df[["x0", "x1"]].to_numpy()
    np.testing.assert_allclose(df[["grad_objective_u0", "grad_objective_u1"]].to_numpy(), 4 * (x - 0.3))
    np.testing.assert_allclose(df[["grad_slack_c_u0", "grad_slack_c_u1"]].to_numpy(), -2.0)
    assert opt.last_told.objective_grad is not None and opt.last_told.slack_grad.shape == (2, 1, 2)


def test_plain_callable_evaluator(tmp_path):
    calls = []

    def evaluate_batch(problem, u, with_gradients):
        calls.append(u.shape[0])
        return problem.evaluate(u, with_gradients)

    _run(tmp_path, "c", budget=7, batch_size=3, evaluator=evaluate_batch)
    assert calls == [3, 3, 1] and len(read_run(tmp_path / "c")) == 7


# ---------------------------------------------------------------------------------------- registry
def test_registry_errors():
    problem = toy_problem()
    with pytest.raises(ValueError, match="unknown method"):
        make_optimizer("annealing", problem)
    with pytest.raises(OptionError, match="colour"):
        make_optimizer("sobol", problem, colour="red")
    assert make_optimizer("sobol", problem, seed=4, scramble=False).config() == {
        "name": "sobol", "seed": 4, "scramble": False}
