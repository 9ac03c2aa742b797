"""Multi-objective runs: the baselines on several objectives, the runner's hypervolume and log10
hypervolume regret, run.json's hypervolume measure, ``summarize_run`` and ``runs_table``."""

import math

import numpy as np
import pytest
import torch

from wingbo.cli.runs import runs_table
from wingbo.optim.pareto import hypervolume, log_hypervolume_regret
from wingbo.optim.registry import MULTI_OBJECTIVE, make_optimizer
from wingbo.problems.base import FunctionProblem
from wingbo.records import front_hypervolume, objective_matrix, read_metadata, read_run, summarize_run
from wingbo.runner import run


def _two_objectives(x):
    """f1 = x0, f2 = (1 - x0)^2 + x1^2; one constraint x0 + x1 <= 1.5."""
    return torch.stack([x[:, 0], (1 - x[:, 0]) ** 2 + x[:, 1] ** 2], -1), (1.5 - x.sum(-1)).unsqueeze(-1)


def toy(max_hv: float | None = 1.21 - 1.0 / 3.0):
    p = FunctionProblem(_two_objectives, [0, 0], [1, 1], constraint_names=["sum"], objective_names=["f1", "f2"],
                        hypervolume_reference=[1.1, 1.1], name="toy-mo")
    p.max_hypervolume = max_hv  # the box less the area under f2 = (1 - f1)^2
    return p


def test_the_baselines_are_multi_objective_and_ask_what_they_ask_on_one_objective():
    assert {"sobol", "random"} <= set(MULTI_OBJECTIVE)
    one = FunctionProblem(lambda x: (x[:, 0], torch.zeros(x.shape[0], 0)), [0, 0], [1, 1])
    for method in ("sobol", "random"):
        mo = make_optimizer(method, toy(), seed=3)
        assert mo.n_objectives == 2
        assert torch.equal(mo.ask(5), make_optimizer(method, one, seed=3).ask(5))


@pytest.mark.parametrize("method", ["sobol", "random"])
def test_a_multi_objective_run_reports_its_hypervolume_and_regret(tmp_path, method):
    problem = toy()
    summary = run(problem, make_optimizer(method, problem, seed=1), 24, tmp_path / "r", progress=False)
    df = read_run(tmp_path / "r")
    Y = objective_matrix(df, ("f1", "f2"))
    assert Y.shape == (24, 2) and np.array_equal(Y[:, 0], df["objective"].to_numpy())
    expected = hypervolume(torch.tensor(Y), (1.1, 1.1), torch.tensor(df["feasible"].to_numpy()))
    assert 0 < expected < problem.max_hypervolume
    assert summary.hypervolume == pytest.approx(expected, rel=1e-12)
    assert summary.log_hypervolume_regret == pytest.approx(log_hypervolume_regret(expected, problem.max_hypervolume))
    meta = read_metadata(tmp_path / "r")
    assert meta["hypervolume_reference"] == [1.1, 1.1] and meta["max_hypervolume"] == problem.max_hypervolume
    s = summarize_run(tmp_path / "r")
    assert s["objectives"] == ["f1", "f2"] and s["hypervolume"] == summary.hypervolume
    assert s["log_hypervolume_regret"] == summary.log_hypervolume_regret
    table, bad = runs_table([tmp_path / "r"])
    assert not bad and table["hypervolume"].tolist() == [summary.hypervolume]


def test_the_progress_bar_shows_the_hypervolume_and_its_regret(tmp_path, capsys):
    problem = toy()
    summary = run(problem, make_optimizer("sobol", problem, seed=1), 24, tmp_path / "r", progress=True)
    err = capsys.readouterr().err
    regret = log_hypervolume_regret(summary.hypervolume, problem.max_hypervolume)
    assert f"HV {summary.hypervolume:.5g}, log10 regret {regret:.3g}" in err
    # resumed with a larger budget, the bar starts from the recorded front
    more = run(problem, make_optimizer("sobol", problem, seed=1), 26, tmp_path / "r", progress=True)
    assert more.hypervolume >= summary.hypervolume
    assert f"HV {more.hypervolume:.5g}" in capsys.readouterr().err


def test_without_a_known_maximum_the_regret_is_nan_and_one_objective_runs_have_no_hypervolume(tmp_path):
    problem = toy(max_hv=None)
    summary = run(problem, make_optimizer("sobol", problem), 8, tmp_path / "mo", progress=False)
    assert summary.hypervolume >= 0 and math.isnan(summary.log_hypervolume_regret)
    assert read_metadata(tmp_path / "mo")["max_hypervolume"] is None
    one = FunctionProblem(lambda x: (x[:, 0], torch.zeros(x.shape[0], 0)), [0, 0], [1, 1])
    single = run(one, make_optimizer("sobol", one), 4, tmp_path / "one", progress=False)
    assert math.isnan(single.hypervolume) and math.isnan(single.log_hypervolume_regret)
    assert "hypervolume_reference" not in read_metadata(tmp_path / "one")
    s = summarize_run(tmp_path / "one")
    assert s["objectives"] == [] and math.isnan(s["hypervolume"])


def test_front_hypervolume_counts_only_feasible_finite_rows():
    import pandas as pd

    df = pd.DataFrame({"objective_a": [1.0, 2.0, 0.5, np.nan], "objective_b": [2.0, 1.0, 0.5, 0.0],
                       "feasible": [True, True, False, False]})
    hv, regret = front_hypervolume(df, ["a", "b"], [3.0, 3.0], 10.0)
    assert hv == pytest.approx(3.0) and regret == pytest.approx(math.log10(7.0))
    assert all(math.isnan(v) for v in front_hypervolume(df, ["a", "b"], None))
    empty, no_regret = front_hypervolume(df.iloc[:0], ["a", "b"], [3.0, 3.0])
    assert empty == 0.0 and math.isnan(no_regret)
