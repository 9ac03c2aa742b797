"""Fits within a time budget: the planner (``plan_schedule``), the default budget by n and
its record in the model card, progress on stderr, determinism by seed without a budget; and
what ``wingbo surrogates fit`` reports (validation errors, ``--check N``), checked against
independent computations."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import torch

from wingbo.cli.main import main
from wingbo.problems.hover import HoverProblem  # noqa: F401  (the true model of --check)
from wingbo.surrogates import HoverSurrogate, make_surrogate
from wingbo.surrogates.data import read_hover_data
from wingbo.surrogates.gp import GP_BUDGET_RULE, gp_budget_seconds
from wingbo.surrogates.neural import (BUDGET_RULE, MIN_FINISH_STEPS, PLAN_MARGIN, budget_seconds, plan_schedule)


def _run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


# ---------------------------------------------------------------------------------------- the planner
@pytest.mark.parametrize("budget", [5.0, 60.0, 170.0, 520.0])
@pytest.mark.parametrize("step_s", [1e-4, 0.01, 0.2])
@pytest.mark.parametrize("lbfgs", [0, 100])
@pytest.mark.parametrize("lbfgs_step_s", [None, 0.05, 5.0])
def test_the_plan_fits_the_budget(budget, step_s, lbfgs, lbfgs_step_s):
    spent = 0.05 * budget
    plan = plan_schedule(budget, spent, 20, step_s, 30_000, lbfgs, 10, lbfgs_step_s)
    assert plan.estimated_seconds <= PLAN_MARGIN * budget + 1e-9
    assert plan.spent_seconds == spent and plan.budget_seconds == budget
    assert 20 <= plan.adam_steps <= 30_000
    # AdamW's planned steps fit in its own time, and the finish gets the rest
    assert (plan.adam_steps - 20) * step_s <= plan.adam_seconds + 1e-9
    if plan.lbfgs_steps:
        assert lbfgs_step_s is None or plan.finish_seconds >= MIN_FINISH_STEPS * lbfgs_step_s
        assert plan.estimated_seconds == pytest.approx(PLAN_MARGIN * budget)
    else:
        assert plan.finish_seconds == 0.0


def test_a_finish_too_short_to_pay_off_gives_its_time_to_adamw():
    with_finish = plan_schedule(100.0, 0.0, 0, 0.01, 10**9, 100, 10, lbfgs_step_seconds=0.1)
    without = plan_schedule(100.0, 0.0, 0, 0.01, 10**9, 100, 10, lbfgs_step_seconds=10.0)
    assert with_finish.lbfgs_steps == 100 and 4499 <= with_finish.adam_steps <= 4500  # half of 90 s at 10 ms
    assert without.lbfgs_steps == 0 and 8999 <= without.adam_steps <= 9000


def test_without_a_budget_the_step_plan_holds():
    plan = plan_schedule(None, 0.0, 0, 0.0, 1234, 7, 10)
    assert (plan.adam_steps, plan.lbfgs_steps, plan.estimated_seconds) == (1234, 7, None)


def test_the_default_budget_scales_with_n():
    assert budget_seconds(None, 3000) == 170.0 and budget_seconds(None, 10_000) == 520.0
    assert budget_seconds(None, 10**7) == 3600.0
    assert budget_seconds(60, 3000) == 60.0 and budget_seconds(math.inf, 3000) is None
    assert gp_budget_seconds(None, 1000) == 180.0 and gp_budget_seconds(math.inf, 1000) is None


# ---------------------------------------------------------------------------------------- fits
def _smooth(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, 3, dtype=torch.float64, generator=g)
    return X, torch.stack([torch.sin(3 * X[:, 0]) + X[:, 1] ** 2, torch.exp(0.5 * X[:, 2])], -1)


CHEAP = dict(hidden=(8, 8), max_steps=40, batch_size=16, lbfgs_steps=2)


def test_the_card_records_the_budget_and_the_plan():
    X, Y = _smooth(60)
    m = make_surrogate("mlp", **CHEAP).fit(X, Y)
    info = m.card["fit_info"]
    assert info["budget_seconds"] == budget_seconds(None, 60) and info["budget_rule"] == BUDGET_RULE
    assert info["plan"]["budget_seconds"] == info["budget_seconds"]
    assert info["plan"]["estimated_seconds"] <= info["budget_seconds"] and info["threads"] == 1
    m = make_surrogate("mlp", max_seconds=30.0, **CHEAP).fit(X, Y)
    assert m.card["fit_info"]["budget_seconds"] == 30.0 and m.card["fit_info"]["budget_rule"] == "max_seconds"
    gp = make_surrogate("gp", fit_maxiter=5).fit(X, Y)
    assert gp.card["fit_info"]["budget_seconds"] == gp_budget_seconds(None, 60)
    assert gp.card["fit_info"]["budget_rule"] == GP_BUDGET_RULE and gp.card["fit_info"]["planned_iterations"] == 5
    gp = make_surrogate("gp", fit_maxiter=50, max_seconds=1e-6).fit(X, Y)  # the plan's fewest iterations
    assert gp.card["fit_info"]["planned_iterations"] == 10


def test_same_seed_same_model_without_a_budget():
    X, Y = _smooth(60)
    a, b = (make_surrogate("mlp", max_seconds=math.inf, seed=3, **CHEAP).fit(X, Y) for _ in range(2))
    assert torch.equal(a.predict(X).mean, b.predict(X).mean)
    assert a.card["fit_info"]["budget_seconds"] is None and a.card["fit_info"]["steps"] == 40
    c = make_surrogate("mlp", max_seconds=math.inf, seed=4, **CHEAP).fit(X, Y)
    assert not torch.equal(a.predict(X).mean, c.predict(X).mean)


def test_progress_appears_on_stderr_with_the_validation_error(capsys):
    X, Y = _smooth(60)
    make_surrogate("mlp", **CHEAP).fit(X, Y, progress=True)
    err = capsys.readouterr().err
    assert "mlp AdamW" in err and "epoch" in err and "val |err|" in err and "mlp L-BFGS" in err
    make_surrogate("mlp", **CHEAP).fit(X, Y)
    assert capsys.readouterr().err == ""


def test_a_small_budget_plans_a_smaller_network():
    X, Y = _smooth(200)
    m = make_surrogate("mlp", max_seconds=0.3, max_steps=10**6, batch_size=16, lbfgs_steps=0).fit(X, Y)
    info = m.card["fit_info"]
    assert info["plan"]["widths_tried"][0] == [128, 128, 128] and len(info["plan"]["widths_tried"]) >= 2
    assert info["hidden"] == info["plan"]["widths_tried"][-1]


# ---------------------------------------------------------------------------------------- the CLI
_PCT = r"lift ([0-9.e+-]+) % \(p95 ([0-9.e+-]+) %\), power ([0-9.e+-]+) % \(p95 ([0-9.e+-]+) %\)"


def _numbers(line):
    return [float(v) / 100 for v in re.search(_PCT, line).groups()]


def _rel(pred, true, floor):
    return np.abs(pred - true) / np.maximum(np.abs(true), floor)


def test_fit_prints_the_validation_errors_and_the_check(capsys, tiny_dataset, tmp_path):
    path = tmp_path / "m.pt"
    rc, out, err = _run(capsys, "surrogates", "fit", "--dataset", tiny_dataset, "--model", "mlp", "--n", "100",
                        "--option", "hidden=[8,8]", "max_steps=30", "lbfgs_steps=2", "--check", "50",
                        "--check-seed", "7", "--out", path)
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0].startswith(f"{path}: mlp fitted on 100 designs") and "(budget 25 s)" in lines[0]
    assert lines[1].startswith("validation (10 held-out designs), median relative error: lift ")
    assert lines[2].startswith("check (50 fresh uniform designs, seed 7, true model ")
    assert "fitting mlp on 100 designs" in err and "mlp AdamW" in err
    hs = HoverSurrogate.load(path)
    data = read_hover_data(tiny_dataset, n=100)
    # validation: the MLP's seeded split, recomputed here
    val = torch.randperm(100, generator=torch.Generator().manual_seed(0))[:10]
    with torch.no_grad():
        p = hs.predict(data.u[val])
    lift = _rel(p.lift_g.numpy(), data.lift_g[val].numpy(), 0.1)
    power = _rel(p.power_w.numpy(), data.power_w[val].numpy(), 1e-3)
    expect = [np.median(lift), np.quantile(lift, 0.95), np.median(power), np.quantile(power, 0.95)]
    assert np.allclose(_numbers(lines[1]), expect, rtol=5e-3, atol=0)
    # --check: 50 uniform designs of seed 7 through the true model, recomputed here
    u = torch.as_tensor(np.random.default_rng(7).random((50, 8)))
    problem = hs.spec.build("cpu")
    with torch.no_grad():
        cols = problem.output_columns(problem.evaluate_designs(problem.space.from_unit(u)))
        p = hs.predict(u)
    lift = _rel(p.lift_g.numpy(), cols["lift_g"], 0.1)
    power = _rel(p.power_w.numpy(), cols["power_w"], 1e-3)
    expect = [np.median(lift), np.quantile(lift, 0.95), np.median(power), np.quantile(power, 0.95)]
    assert np.allclose(_numbers(lines[2]), expect, rtol=5e-3, atol=0)
    check = hs.model.card["metrics"]["check"]
    assert check["lift"]["median_rel"] == pytest.approx(expect[0], rel=1e-12)
    assert check["power"]["p95_rel"] == pytest.approx(expect[3], rel=1e-12)
    assert hs.model.card["metrics"]["validation"]["n"] == 10


def test_fit_of_a_model_without_a_held_out_split_says_so(capsys, tiny_dataset, tmp_path):
    rc, out, err = _run(capsys, "surrogates", "fit", "--dataset", tiny_dataset, "--model", "rbf", "--n", "40",
                        "--no-progress", "--out", tmp_path / "r.pt")
    assert rc == 0, err
    assert out.splitlines()[1] == "validation: none (the model fits every design); --check N measures it on fresh designs"


def test_check_must_be_positive(capsys, tiny_dataset, tmp_path):
    rc, out, err = _run(capsys, "surrogates", "fit", "--dataset", tiny_dataset, "--model", "rbf", "--check", "0",
                        "--out", tmp_path / "r.pt")
    assert rc == 2 and err.strip() == "wingbo surrogates: error: --check must be >= 1, got 0"
