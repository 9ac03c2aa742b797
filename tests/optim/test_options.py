"""Optimiser options are type-checked before anything runs (``wingbo.optim.options``)."""

from __future__ import annotations

import pytest

from wingbo.cli import main
from wingbo.errors import OptionError
from wingbo.optim.bo import BOConfig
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
    ("bo", "acquisition", 3, "a string"),
    ("bo", "fit_jitters", ["a"], "a list of numbers"),
    ("cand", "n_init", 2.5, "an integer"),
    ("sobol", "scramble", 1, "true or false"),
    ("reference", "n_starts", "2", "an integer"),
])
def test_a_value_of_the_wrong_type_names_option_value_and_type(method, key, value, expected):
    with pytest.raises(OptionError) as info:
        make_optimizer(method, PROBLEM, seed=0, **{key: value})
    assert str(info.value) == f"method {method!r}: option {key}={value!r}: expected {expected}"


def test_values_are_converted_to_the_declared_type():
    opts = check_options(BOConfig, {"eta": 1, "fit_jitters": [1e-6, 1], "n_init": None}, "bo")
    assert opts == {"eta": 1.0, "fit_jitters": (1e-6, 1.0), "n_init": None}
    assert isinstance(opts["eta"], float)
    opt = make_optimizer("bo", PROBLEM, seed=0, eta=1, n_init=4)
    assert opt.cfg.eta == 1.0 and opt.n_init == 4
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


FAST = {"num_restarts": 2, "raw_samples": 32, "fit_maxiter": 30, "n_init": 4}


def test_a_run_started_under_other_defaults_resumes_with_its_stored_settings(tmp_path):
    # "acquisition='qlogei'" stands for a default of an older version: the run is started with
    # it, but its recorded options ({}) do not say so; run.json's optimiser settings do
    from wingbo.errors import RunConfigError
    from wingbo.optim.registry import make_resumed_optimizer
    from wingbo.records import read_metadata, read_run
    from wingbo.runner import RunOptions, run

    opts = RunOptions(method="bo", config={"options": {}})
    old = make_optimizer("bo", PROBLEM, seed=0, acquisition="qlogei", **FAST)
    run(PROBLEM, old, 6, tmp_path / "r", progress=False, fsync=False, options=opts)
    stored = read_metadata(tmp_path / "r")["optimizer"]
    with pytest.raises(RunConfigError, match="holds a different run"):
        run(PROBLEM, make_optimizer("bo", PROBLEM, seed=0, **FAST), 8, tmp_path / "r", progress=False,
            fsync=False, options=opts)
    resumed, pinned = make_resumed_optimizer("bo", PROBLEM, 0, FAST, stored)
    assert pinned == {"acquisition": "qlogei"}
    run(PROBLEM, resumed, 8, tmp_path / "r", progress=False, fsync=False, options=opts)
    whole = make_optimizer("bo", PROBLEM, seed=0, acquisition="qlogei", **FAST)
    run(PROBLEM, whole, 8, tmp_path / "w", progress=False, fsync=False, options=opts)
    cols = ["u0", "u1", "objective"]
    assert read_run(tmp_path / "r")[cols].equals(read_run(tmp_path / "w")[cols])
    # a new run, or settings that match, pin nothing
    assert make_resumed_optimizer("bo", PROBLEM, 0, FAST, None)[1] == {}
    assert make_resumed_optimizer("bo", PROBLEM, 0, {**FAST, "acquisition": "qlogei"}, stored)[1] == {}


def test_legacy_defaults_are_the_changed_defaults():
    from dataclasses import asdict

    from wingbo.optim.bo.config import LEGACY_DEFAULTS

    now, legacy = asdict(BOConfig()), asdict(BOConfig(**LEGACY_DEFAULTS))
    assert {k for k in now if now[k] != legacy[k]} == set(LEGACY_DEFAULTS)
