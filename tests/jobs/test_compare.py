"""The optimiser comparison (local backend): config loading, outputs, resume.

A tiny comparison (sobol and random, 2 seeds, a coarse resolution) runs in seconds.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from wingbo.jobs.compare import (CompareConfig, MethodSpec, check_methods, config_from_dict, load_config, load_reference,
                            run_comparison, run_dir_for, run_one)
from wingbo.errors import ConfigError, DependencyError
from wingbo.problems.hover_spec import HoverSpec
from wingbo.records import read_metadata, read_run

pytestmark = pytest.mark.slow  # comparisons in worker processes and a subprocess: the full tier only

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "experiments" / "configs" / "compare_tiny.toml"
DEFAULT = ROOT / "experiments" / "configs" / "compare_default.toml"
# columns that legitimately differ between two runs of the same samples
VOLATILE = ("run_id", "eval_seconds", "ask_seconds", "timestamp")


def tiny(**changes) -> CompareConfig:
    doc = {"name": "t", "budget": 10, "batch_size": 3, "seeds": [0, 1], "reference": 0.05,
           "problem": {"mass_g": 10.0, "n_span": 4, "n_time": 8}, "methods": ["sobol", "random"]}
    doc.update(changes)
    return config_from_dict(doc)


def samples(df: pd.DataFrame) -> pd.DataFrame:
    return df[[c for c in df.columns if c not in VOLATILE]].reset_index(drop=True)


# ---------------------------------------------------------------------------------------- config
def test_config_files_load():
    cfg = load_config(TINY)
    assert [m.label for m in cfg.methods] == ["sobol", "random"] and cfg.seeds == (0, 1)
    assert cfg.problem.n_span == 4 and cfg.budget == 16
    default = load_config(DEFAULT)
    assert default == CompareConfig()  # the built-in default is the documented file
    assert {m.method for m in default.methods} == {"bo", "bo-grad", "cand", "sobol", "random"}


def test_config_validation_names_the_problem():
    with pytest.raises(ConfigError, match="unknown key"):
        config_from_dict({"budgett": 3})
    with pytest.raises(ConfigError, match="labels must be unique"):
        config_from_dict({"methods": ["sobol", "sobol"]})
    with pytest.raises(ConfigError, match="budget must be a positive integer"):
        config_from_dict({"budget": 0})
    with pytest.raises(ConfigError, match="problem.space"):
        config_from_dict({"problem": {"space": "box"}})
    with pytest.raises(ConfigError, match=r"methods\[0\]: unknown key"):
        config_from_dict({"methods": [{"name": "sobol", "optons": {}}]})
    with pytest.raises(ConfigError, match=r"^config: methods\[0\] must be a table or a name, got 5$"):
        config_from_dict({"methods": [5]})  # the source named once
    with pytest.raises(ConfigError, match=r"^config: give seeds or n_seeds, not both$"):
        config_from_dict({"seeds": [0], "n_seeds": 2})
    with pytest.raises(ConfigError, match=r"^config: n_seeds must be a positive integer, got True$"):
        config_from_dict({"n_seeds": True})
    cfg = config_from_dict({"n_seeds": 3, "methods": [{"name": "plain", "method": "sobol",
                                                        "options": {"scramble": False}}]})
    assert cfg.seeds == (0, 1, 2) and cfg.methods[0] == MethodSpec("plain", "sobol", {"scramble": False})
    assert config_from_dict(cfg.to_dict()) == cfg  # round trip (the Ray tasks receive the dict)


def test_unknown_option_fails_before_any_run(tmp_path):
    cfg = tiny(methods=[{"name": "sobol", "options": {"no_such_option": 1}}])
    with pytest.raises(ConfigError, match="no_such_option"):
        run_comparison(cfg, tmp_path / "out", progress=False)
    assert not any((tmp_path / "out").glob("runs/*"))


def test_a_null_option_in_toml_is_none(tmp_path):
    """TOML has no null: an option "null" is None (here bo's ``objective_tail``, whose None turns the
    compression off), in a TOML file as in a dict, and survives the round trip through to_dict."""
    from wingbo.optim.registry import make_optimizer

    f = tmp_path / "c.toml"
    f.write_text('name = "n"\nbudget = 4\nseeds = [0]\nreference = "none"\n[problem]\nn_span = 4\nn_time = 8\n'
                 '[[methods]]\nname = "bo-raw"\nmethod = "bo"\n'
                 'options = {objective_tail = "null", log_objective = false}\n')
    cfg = load_config(f)
    assert cfg.methods[0].options == {"objective_tail": None, "log_objective": False}
    assert config_from_dict(cfg.to_dict()) == cfg
    check_methods(cfg)  # the option's type (float or None) accepts it
    opt = make_optimizer("bo", cfg.problem.build(), seed=0, **cfg.methods[0].options)
    assert opt.cfg.model.objective_tail is None and opt.cfg.model.log_objective is False
    with pytest.raises(ConfigError, match=r"^config: methods\[0\]: options must be a table, got 3$"):
        config_from_dict({"methods": [{"name": "bo", "options": 3}]})


def test_reference_sources(tmp_path):
    assert load_reference(tiny(reference=0.04))[0] == 0.04
    assert load_reference(tiny(reference="none"))[0] is None
    ref, note = load_reference(tiny(reference="auto"))  # not the default problem: never applies
    assert ref is None and "regret omitted" in note
    p = tmp_path / "ref.json"
    p.write_text(json.dumps({"p_star_w_per_g": 0.0312, "design": {}}))
    assert load_reference(tiny(reference=str(p)))[0] == 0.0312
    p.write_text(json.dumps({"p_star_ref": 0.0313}))
    assert load_reference(tiny(reference=str(p)))[0] == 0.0313
    assert HoverSpec().is_default and not HoverSpec(mass_g=10.0).is_default


# ---------------------------------------------------------------------------------------- outputs
@pytest.fixture(scope="module")
def done(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare") / "out"
    cfg = tiny()
    return cfg, out, run_comparison(cfg, out, workers=2, progress=False, fsync=False)


def test_figure_and_tables(done):
    cfg, out, res = done
    assert res.status == "completed" and not res.failed
    for name in ("summary.md", "summary.csv", "runs.csv", "comparison.json", "config.json", "convergence.png",
                 "convergence.svg", "feasible_fraction.png", "time_per_iteration.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for spec, seed in cfg.runs:
        df = read_run(run_dir_for(out, spec.label, seed))
        assert df["eval_index"].tolist() == list(range(cfg.budget))
        assert (df["method"] == spec.method).all() and (df["seed"] == seed).all()
    table = pd.read_csv(out / "summary.csv")
    assert table["label"].tolist() == ["sobol", "random"]
    assert (table["runs"] == 2).all() and (table["completed"] == 2).all()
    per_run = pd.read_csv(out / "runs.csv")
    assert len(per_run) == 4
    # the summary agrees with the records
    for label in ("sobol", "random"):
        bests = []
        for seed in cfg.seeds:
            df = read_run(run_dir_for(out, label, seed))
            feas = df[df["feasible"]]
            bests.append(feas["objective"].min() if len(feas) else math.inf)
        row = table[table["label"] == label].iloc[0]
        finite = [b for b in bests if math.isfinite(b)]
        if finite:
            assert row["best_min"] == pytest.approx(min(finite))
        frac = np.mean([read_run(run_dir_for(out, label, s))["feasible"].mean() for s in cfg.seeds])
        assert row["feasible_fraction"] == pytest.approx(frac)
        assert row["reached_1pct"] <= 2 and "evals_to_0p1pct_median" in row
    md = (out / "summary.md").read_text()
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    assert head[0] == "method" and "regret median" in head and "evals to 1 %" in head and "s/iter" in head
    assert len(lines) == 2 + 2  # header, rule, one row per method
    assert all(len(ln.strip("|").split("|")) == len(head) for ln in lines)
    doc = json.loads((out / "comparison.json").read_text())
    assert doc["reference"]["p_star_ref"] == 0.05 and len(doc["runs"]) == 4
    assert doc["config"] == cfg.to_dict() and doc["invocations"][-1]["status"] == "completed"


def test_rerun_skips_finished_runs(done, tmp_path):
    cfg, out, _ = done
    before = {(s.label, k): read_run(run_dir_for(out, s.label, k)) for s, k in cfg.runs}
    res = run_comparison(cfg, out, progress=False, fsync=False)
    assert res.status == "completed"
    assert [r["action"] for r in res.runs] == ["skipped"] * 4
    for (label, seed), df in before.items():
        pd.testing.assert_frame_equal(read_run(run_dir_for(out, label, seed)), df)


def test_interrupted_and_short_runs_are_resumed(done, tmp_path):
    cfg, ref_out, _ = done
    out = tmp_path / "out"

    # sobol seed 0: a run killed after 4 samples (Ctrl-C inside the runner); random seed 1: a
    # finished run with a smaller budget (extended to the config's)
    def stop(rows, seen=[]):  # noqa: B006 - a counter
        seen.append(len(rows))
        if sum(seen) >= 4:
            raise KeyboardInterrupt

    r = run_one(cfg, "sobol", 0, out, callback=stop, fsync=False)
    assert r["status"] == "interrupted"
    assert read_metadata(run_dir_for(out, "sobol", 0))["status"] == "interrupted"
    # 6: a whole number of batches (an extension continues from a truncated last batch otherwise)
    short = CompareConfig(cfg.methods, cfg.seeds, 6, cfg.batch_size, cfg.problem, cfg.reference, cfg.name)
    assert run_one(short, "random", 1, out, fsync=False)["status"] == "completed"
    assert len(read_run(run_dir_for(out, "random", 1))) == 6

    res = run_comparison(cfg, out, isolate=False, progress=False, fsync=False)
    actions = {(r["label"], r["seed"]): r["action"] for r in res.runs}
    assert actions == {("sobol", 0): "resumed", ("sobol", 1): "started", ("random", 0): "started",
                       ("random", 1): "resumed"}
    assert res.status == "completed"
    for spec, seed in cfg.runs:  # exactly the samples of the uninterrupted comparison
        got, want = read_run(run_dir_for(out, spec.label, seed)), read_run(run_dir_for(ref_out, spec.label, seed))
        assert got["eval_index"].tolist() == list(range(cfg.budget))
        pd.testing.assert_frame_equal(samples(got), samples(want))
    pd.testing.assert_frame_equal(pd.read_csv(out / "summary.csv").drop(columns=[
        "ask_seconds_end", "ask_seconds_mean", "seconds_per_iteration"]),
        pd.read_csv(ref_out / "summary.csv").drop(columns=["ask_seconds_end", "ask_seconds_mean",
                                                           "seconds_per_iteration"]))


def test_a_failed_run_is_reported_and_the_others_go_on(tmp_path):
    cfg = tiny(budget=4)
    out = tmp_path / "out"
    # a foreign run where random seed 0 should go: the runner refuses it
    other = tiny(budget=4, seeds=[7])
    run_one(other, "random", 7, tmp_path / "other", fsync=False)
    (out / "runs").mkdir(parents=True)
    run_dir_for(tmp_path / "other", "random", 7).rename(run_dir_for(out, "random", 0))
    res = run_comparison(cfg, out, isolate=False, progress=False, fsync=False)
    assert res.status == "incomplete"
    assert [(r["label"], r["seed"]) for r in res.failed] == [("random", 0)]
    assert "holds a different run" in res.failed[0]["error"]
    assert sum(r["status"] == "completed" for r in res.runs) == 3
    assert (out / "summary.md").is_file()


def test_no_feasible_point_still_reports(tmp_path):
    # 2 samples at 30 g: no feasible design (3.5 % of the box is feasible); no convergence curve
    cfg = tiny(budget=2, seeds=[0], problem={"n_span": 4, "n_time": 8}, methods=["sobol"])
    res = run_comparison(cfg, tmp_path / "out", isolate=False, progress=False, fsync=False)
    assert res.status == "completed"
    md = (tmp_path / "out" / "summary.md").read_text()
    assert "no feasible point" in md
    assert (tmp_path / "out" / "feasible_fraction.png").is_file()


def test_cli_errors_are_one_line(tmp_path, capsys):
    from wingbo.cli import main

    cfg = tmp_path / "c.toml"
    cfg.write_text('budget = 3\nmethods = ["random"]\n')
    assert main(["compare", "--config", str(cfg), "--out", str(tmp_path / "o"), "--address", "auto"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--backend ray" in err
    cfg.write_text('budget = 3\nmethods = ["simplex"]\n')
    assert main(["compare", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown method 'simplex'" in err


def test_local_backend_does_not_import_ray(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # any import of ray would fail
    cfg = tiny(budget=2, seeds=[0], methods=["random"])
    assert run_comparison(cfg, tmp_path / "out", isolate=False, progress=False, fsync=False).status == "completed"


def test_ray_backend_without_ray_says_how_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(DependencyError, match=r"pip install 'wingbo\[ray\]'"):
        run_comparison(tiny(budget=2), tmp_path / "out", backend="ray", progress=False)
    from wingbo.parallel.ray import RayEvaluator

    with pytest.raises(DependencyError, match=r"pip install 'wingbo\[ray\]'"):
        RayEvaluator().__enter__()


def test_in_process_runs_give_the_same_samples(done, tmp_path):
    cfg, out, _ = done  # the fixture ran in 2 worker processes
    for spec, seed in cfg.runs:  # the runs of run_comparison(..., isolate=False), without its report
        assert run_one(cfg, spec.label, seed, tmp_path / "inproc", fsync=False)["status"] == "completed"
    for spec, seed in cfg.runs:
        pd.testing.assert_frame_equal(samples(read_run(run_dir_for(out, spec.label, seed))),
                                      samples(read_run(run_dir_for(tmp_path / "inproc", spec.label, seed))))


@pytest.mark.slow
def test_script_ctrl_c_and_rerun(tmp_path, pause_hook):
    """The documented script in a subprocess (driver + worker process): Ctrl-C stops it cleanly
    (exit status 130, run marked interrupted), the same command completes it, and the samples
    are those of an uninterrupted comparison."""
    import os
    import signal
    import subprocess

    cfg_file = tmp_path / "c.toml"
    # budget 24: the pause hook, not the run's length, makes the interrupt land mid-run
    cfg_file.write_text('name = "c"\nbudget = 24\nbatch_size = 2\nseeds = [0]\nreference = "none"\n'
                        'methods = ["random"]\n[problem]\nmass_g = 10.0\nn_span = 4\nn_time = 8\n')
    out = tmp_path / "out"
    cmd = [sys.executable, str(ROOT / "experiments" / "compare_optimizers.py"), "--config", str(cfg_file),
           "--out", str(out), "--no-progress"]
    # the worker's runner pauses after 6 recorded evaluations (a hook the test controls: no race with
    # the machine's speed), then Ctrl-C reaches the whole process group (driver and worker)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env={**os.environ, **pause_hook.env(6)})
    assert pause_hook.wait(proc) == ["random-seed0"]
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    meta = read_metadata(out / "runs" / "random-seed0")
    assert meta["status"] == "interrupted" and meta["n_evaluations"] == 6
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "| random |" in p.stdout and "resumed" in p.stderr
    df = read_run(out / "runs" / "random-seed0")
    assert df["eval_index"].tolist() == list(range(24))
    ref = tmp_path / "ref"
    assert run_one(load_config(cfg_file), "random", 0, ref, fsync=False)["status"] == "completed"
    pd.testing.assert_frame_equal(samples(df), samples(read_run(ref / "runs" / "random-seed0")))
