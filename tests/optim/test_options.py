"""Optimiser options are type-checked before anything runs (``wingbo.optim.options``)."""

from __future__ import annotations

import json

import pytest

from wingbo.cli import main
from wingbo.errors import OptionError
from wingbo.optim.bo import BayesianOptimizer, BOConfig
from wingbo.optim.options import check_options, describe_type
from wingbo.optim.registry import make_optimizer
from wingbo.problems.base import FunctionProblem

PROBLEM = FunctionProblem(lambda x: (x.sum(-1), x), lower=[0, 0], upper=[1, 1], constraint_names=["a", "b"])


@pytest.mark.parametrize("method, key, value, expected", [
    ("bo", "num_restarts", 1.5, "an integer"),
    ("bo", "n_init", 2.5, "an integer or null"),
    ("bo", "n_init", "abc", "an integer or null"),
    ("bo", "trust_region", "maybe", "true or false"),
    ("bo", "eta", True, "a number"),
    ("bo", "init_design", 3, "a string"),
    ("bo", "without", [1], "a list of strings"),
    ("cand", "n_init", 2.5, "an integer"),
    ("sobol", "scramble", 1, "true or false"),
    ("reference", "n_starts", "2", "an integer"),
])
def test_a_value_of_the_wrong_type_names_option_value_and_type(method, key, value, expected):
    with pytest.raises(OptionError) as info:
        make_optimizer(method, PROBLEM, seed=0, **{key: value})
    assert str(info.value) == f"method {method!r}: option {key}={value!r}: expected {expected}"


def test_values_are_converted_to_the_declared_type():
    opts = check_options(BayesianOptimizer, {"eta": 1, "without": ["polish"], "n_init": None}, "bo")
    assert opts == {"eta": 1.0, "without": ("polish",), "n_init": None}
    assert isinstance(opts["eta"], float)
    opt = make_optimizer("bo", PROBLEM, seed=0, eta=1, n_init=4)
    assert opt.cfg.acquisition.eta == 1.0 and opt.n_init == 4
    with pytest.raises(OptionError, match="unknown option 'etta'"):
        make_optimizer("bo", PROBLEM, seed=0, etta=1)
    assert describe_type(int | None) == "an integer or null"


def test_the_cli_refuses_before_making_a_run_directory(tmp_path, capsys):
    run_dir = tmp_path / "r"
    assert main(["optimize", "--method", "bo", "--option", "num_restarts=1.5", "--budget", "3",
                 "--run-dir", str(run_dir)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["wingbo optimize: error: method 'bo': option num_restarts=1.5: expected an integer"]
    assert not run_dir.exists()


FAST = {"num_restarts": 2, "raw_samples": 32, "warm_fit_maxiter": 10, "n_init": 4}


def test_bo_config_has_at_most_20_options_each_with_a_one_line_docstring():
    import ast
    import inspect

    from wingbo.optim.bo import config

    assert len(BOConfig().options()) <= 20
    tree = ast.parse(inspect.getsource(config))
    for cls in (n for n in tree.body if isinstance(n, ast.ClassDef) and n.name.endswith("Config") and n.name != "BOConfig"):
        body = cls.body
        for i, node in enumerate(body):
            if isinstance(node, ast.AnnAssign):
                doc = body[i + 1]
                assert isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant), node.target.id
                assert doc.value.value.strip() and "\n" not in doc.value.value, node.target.id


def test_a_run_started_under_other_defaults_resumes_with_its_stored_settings(tmp_path):
    # "tr_length_init=0.6" stands for a default of an older version: the run is started with
    # it, but its recorded options ({}) do not say so; run.json's optimiser settings do
    from wingbo.errors import RunConfigError
    from wingbo.optim.registry import make_resumed_optimizer
    from wingbo.records import read_metadata, read_run
    from wingbo.runner import RunOptions, run

    opts = RunOptions(method="bo", config={"options": {}})
    old = make_optimizer("bo", PROBLEM, seed=0, tr_length_init=0.6, **FAST)
    run(PROBLEM, old, 6, tmp_path / "r", progress=False, fsync=False, options=opts)
    stored = read_metadata(tmp_path / "r")["optimizer"]
    with pytest.raises(RunConfigError, match="holds a different run"):
        run(PROBLEM, make_optimizer("bo", PROBLEM, seed=0, **FAST), 8, tmp_path / "r", progress=False,
            fsync=False, options=opts)
    resumed, pinned = make_resumed_optimizer("bo", PROBLEM, 0, FAST, stored)
    assert pinned == {"tr_length_init": 0.6}
    run(PROBLEM, resumed, 8, tmp_path / "r", progress=False, fsync=False, options=opts)
    whole = make_optimizer("bo", PROBLEM, seed=0, tr_length_init=0.6, **FAST)
    run(PROBLEM, whole, 8, tmp_path / "w", progress=False, fsync=False, options=opts)
    cols = ["u0", "u1", "objective"]
    assert read_run(tmp_path / "r")[cols].equals(read_run(tmp_path / "w")[cols])
    # a new run, or settings that match, pin nothing
    assert make_resumed_optimizer("bo", PROBLEM, 0, FAST, None)[1] == {}
    assert make_resumed_optimizer("bo", PROBLEM, 0, {**FAST, "tr_length_init": 0.6}, stored)[1] == {}


@pytest.mark.parametrize("version", [None, 1, 2, 4])
def test_a_run_of_another_format_version_is_refused_in_one_line_naming_it(version):
    from wingbo.errors import RunConfigError
    from wingbo.optim.registry import make_resumed_optimizer

    stored = dict(make_optimizer("bo", PROBLEM, seed=0, **FAST).config())
    if version is None:
        del stored["format_version"]  # the settings of a run from before the format had a version
    else:
        stored["format_version"] = version
    with pytest.raises(RunConfigError) as info:
        make_resumed_optimizer("bo", PROBLEM, 0, FAST, stored)
    assert str(info.value) == (f"this run was written by bo's format version {version or 1}; this wingbo reads "
                               "version 3 only: start a new run")
    opt = make_optimizer("bo", PROBLEM, seed=0, **FAST)
    state = opt.state_dict()
    state["extra"]["format_version"] = version or 1
    with pytest.raises(RunConfigError, match=f"this state was written by bo's format version {version or 1};"):
        make_optimizer("bo", PROBLEM, seed=0, **FAST).load_state_dict(state)


def test_strategy_options_and_without():
    opt = make_optimizer("bo", PROBLEM, seed=0, **{"local-search.after": 0, "without": ["feasibility-step"]})
    assert [s.name for s in opt.strategies] == ["local-search", "step-neighbours", "endgame-exploit"]
    assert opt.strategies[0].cfg.after == 0 and opt.config()["strategies"]["local-search"]["after"] == 0
    with pytest.raises(OptionError, match="option local-search.after='x': expected an integer"):
        make_optimizer("bo", PROBLEM, seed=0, **{"local-search.after": "x"})
    with pytest.raises(OptionError, match="has no strategy \\['polish'\\]"):
        make_optimizer("bo", PROBLEM, seed=0, without=["polish"])
    with pytest.raises(OptionError, match="unknown option 'polish.gap'"):
        make_optimizer("bo", PROBLEM, seed=0, **{"polish.gap": 3})
