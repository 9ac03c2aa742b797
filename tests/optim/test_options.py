"""Optimiser options are type-checked before anything runs (``wingbo.optim.options``)."""

from __future__ import annotations

import json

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


# ------------------------------------------------------------ runs started before an option existed
def _short(v, limit=120):
    """The runner's rendering of a stored / current value in its refusal message."""
    s = repr(v)
    return s if len(s) <= limit else s[:limit] + "..."


def _refusal(run_dir, stored, now):
    return (f"{run_dir} holds a different run (optimizer: stored {_short(stored)}, now {_short(now)}); "
            "use another run directory")


@pytest.fixture(scope="module")
def before_after_run(tmp_path_factory):
    """A bo run on the disk problem (nothing feasible in its first points) of 5 evaluations, 4 of
    them the initial design, started as the version before ``feasibility_exploit_after`` would
    have: with its "before" value 0, and a ``run.json`` whose ``optimizer`` lacks the key."""
    from tests.optim.test_bo_feasibility_step import _disk
    from wingbo.records import RUN_FILE
    from wingbo.runner import RunOptions, run

    problem, run_dir = _disk(), tmp_path_factory.mktemp("before") / "r"
    opts = RunOptions(method="bo", config={"options": {}})
    run(problem, make_optimizer("bo", problem, seed=0, feasibility_exploit_after=0, **FAST), 5, run_dir,
        progress=False, fsync=False, options=opts)
    meta = json.loads((run_dir / RUN_FILE).read_text())
    del meta["optimizer"]["feasibility_exploit_after"]
    (run_dir / RUN_FILE).write_text(json.dumps(meta))
    return problem, run_dir, opts


def _copy(run_dir, tmp_path):
    import shutil

    shutil.copytree(run_dir, tmp_path / "r")
    return tmp_path / "r"


def test_a_run_started_before_an_option_existed_resumes_with_its_before_value(before_after_run, tmp_path):
    from wingbo.optim.registry import make_resumed_optimizer
    from wingbo.records import read_metadata, read_run
    from wingbo.runner import run

    problem, base, opts = before_after_run
    run_dir = _copy(base, tmp_path)
    stored = read_metadata(run_dir)["optimizer"]
    assert "feasibility_exploit_after" not in stored and BOConfig().feasibility_exploit_after == 10
    resumed, pinned = make_resumed_optimizer("bo", problem, 0, FAST, stored)
    assert pinned == {"feasibility_exploit_after": 0}
    assert resumed.cfg.feasibility_exploit_after == 0
    run(problem, resumed, 7, run_dir, progress=False, fsync=False, options=opts)
    whole = make_optimizer("bo", problem, seed=0, feasibility_exploit_after=0, **FAST)
    run(problem, whole, 7, tmp_path / "w", progress=False, fsync=False, options=opts)
    df, ref = read_run(run_dir), read_run(tmp_path / "w")
    cols = ["u0", "u1", "objective", "slack_disk", "phase"]
    assert df[cols].equals(ref[cols])
    # the value mattered: the second BO ask, the first after the resume, is the feasibility step
    # (with this version's 10 it would wait for ten failed asks)
    assert not df.feasible.iloc[:6].astype(bool).any()
    assert json.loads(df.ask_info.iloc[5])["step"] == "feasibility-exploit"
    assert read_metadata(run_dir)["optimizer"] == stored  # the stored settings stay as they were


def test_a_missing_option_given_with_another_value_is_still_refused(before_after_run, tmp_path):
    from wingbo.errors import RunConfigError
    from wingbo.optim.registry import make_resumed_optimizer
    from wingbo.records import read_metadata
    from wingbo.runner import run

    problem, base, opts = before_after_run
    run_dir = _copy(base, tmp_path)
    stored = read_metadata(run_dir)["optimizer"]
    # given explicitly, the option is not pinned, and 10 is not the behaviour the run started with
    opt, pinned = make_resumed_optimizer("bo", problem, 0, {**FAST, "feasibility_exploit_after": 10}, stored)
    assert pinned == {}
    with pytest.raises(RunConfigError) as info:
        run(problem, opt, 7, run_dir, progress=False, fsync=False, options=opts)
    assert str(info.value) == _refusal(run_dir, stored, opt.config())
    # given at its before value, it resumes
    opt, pinned = make_resumed_optimizer("bo", problem, 0, {**FAST, "feasibility_exploit_after": 0}, stored)
    assert pinned == {}
    assert run(problem, opt, 6, run_dir, progress=False, fsync=False, options=opts).n_evaluations == 6


def test_a_missing_option_without_a_before_value_is_still_refused(before_after_run, tmp_path):
    from wingbo.errors import RunConfigError
    from wingbo.optim.bo.config import OPTIONS_BEFORE_ADDED
    from wingbo.optim.registry import make_resumed_optimizer
    from wingbo.records import RUN_FILE, read_metadata
    from wingbo.runner import run

    problem, base, opts = before_after_run
    run_dir = _copy(base, tmp_path)
    # a run from before 6075bc6 (bo-grad's convergence check): no value of it reproduces that
    assert "converge_kkt_tol" not in OPTIONS_BEFORE_ADDED
    meta = json.loads((run_dir / RUN_FILE).read_text())
    del meta["optimizer"]["converge_kkt_tol"]
    (run_dir / RUN_FILE).write_text(json.dumps(meta))
    stored = read_metadata(run_dir)["optimizer"]
    opt, pinned = make_resumed_optimizer("bo", problem, 0, FAST, stored)
    assert pinned == {"feasibility_exploit_after": 0}
    with pytest.raises(RunConfigError) as info:
        run(problem, opt, 7, run_dir, progress=False, fsync=False, options=opts)
    assert str(info.value) == _refusal(run_dir, stored, opt.config())


def test_options_before_added_are_bo_options_with_valid_values():
    from dataclasses import fields

    from wingbo.optim.baselines import SobolSearch
    from wingbo.optim.bo import BayesianOptimizer, GradientBayesianOptimizer
    from wingbo.optim.bo.config import LEGACY_DEFAULTS, OPTIONS_BEFORE_ADDED

    names = {f.name for f in fields(BOConfig)}
    assert set(OPTIONS_BEFORE_ADDED) <= names
    for key, value in OPTIONS_BEFORE_ADDED.items():
        assert getattr(BOConfig(**{key: value}), key) == value
    BOConfig(**OPTIONS_BEFORE_ADDED)  # and all of them at once
    # the defaults before the screens were these options' "off" too
    shared = set(LEGACY_DEFAULTS) & set(OPTIONS_BEFORE_ADDED)
    assert len(shared) == 13 and all(LEGACY_DEFAULTS[k] == OPTIONS_BEFORE_ADDED[k] for k in shared)
    # the classes' hook: the table, and the one config() entry added with known_elimination
    for cls in (BayesianOptimizer, GradientBayesianOptimizer):
        assert dict(cls.options_before_added) == {**OPTIONS_BEFORE_ADDED, "known_eliminated": None}
    assert "known_eliminated" in make_optimizer("bo", PROBLEM, seed=0).config()
    assert dict(SobolSearch.options_before_added) == {}


def test_a_run_from_before_the_suite_options_resumes_with_every_before_value(tmp_path):
    # started between 6075bc6 and a86c408 (2026-12-16): the defaults then (LEGACY_DEFAULTS) and
    # none of the options added since, nor known_eliminated, in its run.json
    from wingbo.optim.bo.config import LEGACY_DEFAULTS, OPTIONS_BEFORE_ADDED
    from wingbo.optim.registry import make_resumed_optimizer
    from wingbo.records import RUN_FILE, read_metadata, read_run
    from wingbo.runner import RunOptions, run

    old = {**LEGACY_DEFAULTS, **OPTIONS_BEFORE_ADDED}
    fast = {**FAST, "mc_samples": 16, "acq_maxiter": 10}  # qLogEI's Monte Carlo: a cheaper one
    opts = RunOptions(method="bo", config={"options": {}})
    run(PROBLEM, make_optimizer("bo", PROBLEM, seed=0, **old, **fast), 5, tmp_path / "r", progress=False,
        fsync=False, options=opts)
    meta = json.loads((tmp_path / "r" / RUN_FILE).read_text())
    for key in [*OPTIONS_BEFORE_ADDED, "known_eliminated"]:
        del meta["optimizer"][key]
    (tmp_path / "r" / RUN_FILE).write_text(json.dumps(meta))
    resumed, pinned = make_resumed_optimizer("bo", PROBLEM, 0, fast, read_metadata(tmp_path / "r")["optimizer"])
    now = BOConfig()
    assert pinned == {k: v for k, v in old.items() if getattr(now, k) != v}
    run(PROBLEM, resumed, 6, tmp_path / "r", progress=False, fsync=False, options=opts)
    run(PROBLEM, make_optimizer("bo", PROBLEM, seed=0, **old, **fast), 6, tmp_path / "w", progress=False,
        fsync=False, options=opts)
    cols = ["u0", "u1", "objective"]
    assert read_run(tmp_path / "r")[cols].equals(read_run(tmp_path / "w")[cols])
