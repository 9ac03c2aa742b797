"""Termination criteria (``wingbo.termination``) and how the runner applies them."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from wingbo.errors import ConfigError
from wingbo.optim.baselines import SobolSearch
from wingbo.problems.base import FunctionProblem
from wingbo.records import read_metadata, read_run
from wingbo.runner import run
from wingbo.termination import Budget, Converged, RunState, Stall, Target, WallTime, parse_stop

INF = math.inf


def state(curve, convergence=None, elapsed=0.0):
    return RunState(len(curve), list(curve), convergence, elapsed)


# ---------------------------------------------------------------------------------------- criteria
def test_budget_target_and_wall_time():
    assert Budget(3).reason(state([INF, INF])) is None
    assert Budget(3).reason(state([INF, INF, 1.0])) == "budget: 3 evaluations"
    assert Target(0.5).reason(state([INF, 0.6])) is None
    assert Target(0.5).reason(state([INF, 0.5])) == "target: best feasible objective 0.5 <= 0.5"
    assert Target(0.5).reason(state([])) is None
    assert WallTime(10).reason(state([1.0], elapsed=9.99)) is None
    assert WallTime(10).reason(state([1.0], elapsed=10.0)).startswith("wall time: 10.0 s >= 10 s")


def test_stall_counts_from_the_last_real_improvement():
    s = Stall(3, rtol=1e-3)
    assert s.reason(state([INF] * 10)) is None  # no feasible point: never a stall
    # improvements at 1 (first feasible) and 3; 1e-4 relative at 4 is below rtol: not an improvement
    curve = [INF, 1.0, 1.0, 0.9, 0.89991, 0.89991]
    assert s.last_improvement(curve) == 3
    assert s.reason(state(curve)) is None  # 2 evaluations since
    curve.append(0.89991)
    assert s.reason(state(curve)).startswith("stall: no improvement of the best feasible objective by more than "
                                             "0.001 (relative) in 3 evaluations (best 0.89991 since evaluation 3)")
    # a negative objective: the tolerance is relative to |best|
    assert Stall(1, 0.1).last_improvement([-1.0, -1.05, -1.2]) == 2


def test_converged_asks_the_optimiser():
    assert Converged().reason(state([1.0])) is None
    assert Converged().reason(state([1.0], convergence="KKT at eval 3")) == "converged: KKT at eval 3"


def test_parse_stop_and_its_errors():
    assert parse_stop(["budget"]) == []
    assert parse_stop(["converged", "stall=30", "target=0.02", "wall=60s", "converged"]) == [
        Converged(), Stall(30, 1e-6), Target(0.02), WallTime(60)]
    assert parse_stop(["stall=10:1e-3"]) == [Stall(10, 1e-3)]
    for bad, words in (("sometimes", "unknown stop rule"), ("target=abc", "'abc' is not a number"),
                       ("stall=2.5", "'2.5' is not an integer"), ("stall=0", "positive integer"),
                       ("wall=-1", "seconds > 0"), ("target", "unknown stop rule")):
        with pytest.raises(ConfigError) as info:
            parse_stop([bad])
        assert str(info.value).startswith(f"--stop {bad!r}: ") and words in str(info.value), str(info.value)


# ---------------------------------------------------------------------------------------- in the runner
def quadratic(x):
    return (x - 0.25).pow(2).sum(-1), (1.0 - x.abs().sum(-1)).unsqueeze(-1)


def problem():
    return FunctionProblem(quadratic, lower=[-1, -1], upper=[1, 1], constraint_names=["l1"], name="quad")


def samples(run_dir):
    df = read_run(run_dir)
    return df[["eval_index", "u0", "u1", "objective", "feasible"]]


class ConvergesAfter(SobolSearch):
    """Sobol search that declares convergence once ``n`` evaluations are told."""

    name = "converges"

    def __init__(self, *a, after=7, **kw):
        super().__init__(*a, **kw)
        self.after = after

    @property
    def convergence(self):
        return f"told {self.n_told} >= {self.after}" if self.n_told >= self.after else None


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_runner_stops_on_a_criterion_and_records_why(tmp_path):
    p = problem()
    ref = run(p, SobolSearch.from_problem(p, seed=0), 40, tmp_path / "full", progress=False, fsync=False)
    assert ref.stop_reason == "budget: 40 evaluations"
    best = read_run(tmp_path / "full")
    target = float(best[best["feasible"]]["objective"].iloc[:12].min())  # reached within 12 evaluations
    s = run(p, SobolSearch.from_problem(p, seed=0), 40, tmp_path / "t", stop=[Target(target)], progress=False,
            fsync=False)
    first = int(best.index[(best["feasible"]) & (best["objective"] <= target)][0])
    assert s.status == "completed" and s.n_evaluations == first + 1 and s.stop_reason.startswith("target:")
    meta = read_metadata(tmp_path / "t")
    assert meta["stop_reason"] == s.stop_reason and meta["stop"] == ["budget=40", f"target={target!r}"]
    pd.testing.assert_frame_equal(samples(tmp_path / "t"), samples(tmp_path / "full").iloc[: first + 1])


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_batches_stop_after_the_whole_batch(tmp_path):
    p = problem()
    s = run(p, ConvergesAfter(p.dim, p.n_constraints, seed=0, after=7), 40, tmp_path / "b", batch_size=3,
            stop=[Converged()], progress=False, fsync=False)
    assert s.n_evaluations == 9 and s.stop_reason == "converged: told 9 >= 7"


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_a_stopped_run_rerun_does_nothing_and_a_larger_budget_extends_it(tmp_path):
    p = problem()
    opt = lambda: ConvergesAfter(p.dim, p.n_constraints, seed=0, after=5)  # noqa: E731
    a = run(p, opt(), 20, tmp_path / "r", stop=[Converged()], progress=False, fsync=False)
    assert a.n_evaluations == 5
    again = run(p, opt(), 20, tmp_path / "r", stop=[Converged()], progress=False, fsync=False)
    assert again.n_new == 0 and again.stop_reason == a.stop_reason
    more = run(p, opt(), 25, tmp_path / "r", progress=False, fsync=False)  # no stop rule: to the budget
    assert more.n_evaluations == 25 and more.stop_reason == "budget: 25 evaluations"
    full = run(p, opt(), 25, tmp_path / "plain", progress=False, fsync=False)
    assert full.n_evaluations == 25
    pd.testing.assert_frame_equal(samples(tmp_path / "r"), samples(tmp_path / "plain"))


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_resume_after_an_interrupt_stops_where_an_uninterrupted_run_does(tmp_path):
    p = problem()
    rule = [Stall(6, 1e-3)]
    ref = run(p, SobolSearch.from_problem(p, seed=1), 200, tmp_path / "ref", stop=rule, progress=False, fsync=False)
    assert ref.stop_reason.startswith("stall:") and ref.n_evaluations < 200

    def interrupt(rows, seen=[]):  # noqa: B006 - a counter
        seen.append(len(rows))
        if sum(seen) == ref.n_evaluations // 2:
            raise KeyboardInterrupt

    cut = run(p, SobolSearch.from_problem(p, seed=1), 200, tmp_path / "cut", stop=rule, progress=False,
              fsync=False, callback=interrupt)
    assert cut.status == "interrupted" and read_metadata(tmp_path / "cut")["stop_reason"] is None
    done = run(p, SobolSearch.from_problem(p, seed=1), 200, tmp_path / "cut", stop=rule, progress=False, fsync=False)
    assert done.stop_reason == ref.stop_reason and done.n_evaluations == ref.n_evaluations
    pd.testing.assert_frame_equal(samples(tmp_path / "cut"), samples(tmp_path / "ref"))


def test_stop_must_hold_criteria(tmp_path):
    p = problem()
    with pytest.raises(TypeError, match="Termination"):
        run(p, SobolSearch.from_problem(p), 3, tmp_path / "x", stop=["converged"], progress=False)
    assert not (tmp_path / "x").exists()
