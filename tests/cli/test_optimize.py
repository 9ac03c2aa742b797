"""``wingbo optimize`` and ``wingbo runs``: one-line errors, a tiny run, resume, the summary table."""

from __future__ import annotations

import json

import pytest

from wingbo.cli import main
from wingbo.cli.optimize import parse_option
from wingbo.cli.common import CommandError
from wingbo.records import read_metadata, read_run
from wingbo.space import COLUMNS


def _one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("argv, words", [
    (["--budget", "0"], ["--budget", ">= 1"]),
    (["--batch-size", "-2"], ["--batch-size"]),
    (["--seed", "-1"], ["--seed"]),
    (["--method", "annealing"], ["unknown --method", "sobol"]),
    (["--method", "sobol", "--option", "scramble"], ["KEY=VALUE"]),
    (["--method", "sobol", "--option", "colour=red"], ["colour", "sobol"]),
    (["--method", "sobol", "--option", "1x=2"], ["not a valid option name"]),
])
def test_argument_errors_are_one_line(tmp_path, capsys, argv, words):
    rc = main(["optimize", *argv, "--run-dir", str(tmp_path / "r"), "--no-progress"])
    assert rc == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("wingbo optimize: error:")
    for w in words:
        assert w in line


def test_argparse_errors_are_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["optimize", "--budget", "many"])
    assert exc.value.code == 2
    line = _one_line(capsys.readouterr().err)
    assert "--budget" in line and "invalid int value" in line


def test_parse_option():
    assert parse_option("n_init=10") == ("n_init", 10)
    assert parse_option("eta=1e-3") == ("eta", 1e-3)
    assert parse_option("polish=true") == ("polish", True)
    assert parse_option("polish=False") == ("polish", False)
    assert parse_option("fixed_noise=null") == ("fixed_noise", None)
    assert parse_option("fit_jitters=[1e-6, 1e-4]") == ("fit_jitters", [1e-6, 1e-4])
    assert parse_option("acquisition=qlognei") == ("acquisition", "qlognei")
    with pytest.raises(CommandError):
        parse_option("=3")


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_tiny_sobol_run_resume_and_runs_table(tmp_path, capsys):
    run_dir = tmp_path / "sob"
    rc = main(["optimize", "--method", "sobol", "--budget", "8", "--seed", "2", "--run-dir", str(run_dir),
               "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0
    df = read_run(run_dir)
    assert len(df) == 8 and df["eval_index"].tolist() == list(range(8))
    assert (df["method"] == "sobol").all() and (df["seed"] == 2).all()
    for c in (*COLUMNS, "p_star_w_per_g", "lift_g", "power_w", "power_aero_w", "power_inertial_w", "reynolds",
              "slack_lift", "slack_re", "penalized_objective", "feasible", "failed", "message", "run_id"):
        assert c in df.columns, c
    assert "paper Table 2" in out and "p_star_w_per_g" in out
    meta = read_metadata(run_dir)
    assert meta["status"] == "completed" and meta["config"]["options"] == {}

    # a different method on the same run directory is refused; a larger budget extends it
    assert main(["optimize", "--method", "random", "--run-dir", str(run_dir), "--no-progress"]) == 2
    assert "was run with --method 'sobol'" in _one_line(capsys.readouterr().err)
    assert main(["optimize", "--run-dir", str(run_dir), "--budget", "4", "--no-progress"]) == 2
    assert "shrink" in _one_line(capsys.readouterr().err)
    assert main(["optimize", "--run-dir", str(run_dir), "--mass-g", "20", "--no-progress"]) == 2
    assert "--mass-g" in _one_line(capsys.readouterr().err)
    assert main(["optimize", "--run-dir", str(run_dir), "--budget", "10", "--quiet"]) == 0
    capsys.readouterr()
    assert len(read_run(run_dir)) == 10

    # a second run, then the summary table over both (a parent folder is expanded)
    assert main(["optimize", "--method", "random", "--budget", "5", "--run-dir", str(tmp_path / "rnd"),
                 "--quiet"]) == 0
    capsys.readouterr()
    assert main(["runs", str(tmp_path)]) == 0
    table = capsys.readouterr().out
    assert "sobol" in table and "random" in table and "10/10" in table and "5/5" in table
    assert "best P* [W/g]" in table and "s/iter" in table
    assert main(["runs", str(run_dir), "--format", "json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["method"] == "sobol" and rows[0]["evaluations"] == 10


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_runs_table_with_a_finished_and_an_interrupted_run(tmp_path, capsys):
    """A run stopped by its budget next to one still going (no stop reason) lists both (the
    column of reasons mixes text and None, which pandas turns into NaN)."""
    from tests.helpers import InterruptAfter
    from wingbo import HoverProblem, make_optimizer, run

    problem = HoverProblem(n_span=4, n_time=8)
    run(problem, make_optimizer("sobol", problem, seed=0), budget=3, run_dir=tmp_path / "done", progress=False)
    summary = run(problem, make_optimizer("sobol", problem, seed=1), budget=6, run_dir=tmp_path / "cut",
                  evaluator=InterruptAfter(3), progress=False)
    assert summary.status == "interrupted"
    assert main(["runs", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    done = next(ln for ln in lines if ln.strip().startswith("done"))
    cut = next(ln for ln in lines if ln.strip().startswith("cut"))
    assert done.split()[-1] == "budget" and done.split()[-2] == "completed"
    assert cut.split()[-1] == "-" and cut.split()[-2] == "interrupted" and "2/6" in cut


def test_runs_rejects_a_folder_without_runs(tmp_path, capsys):
    assert main(["runs", str(tmp_path)]) == 2
    assert "not a wingbo run directory" in _one_line(capsys.readouterr().err)
    assert main(["runs", str(tmp_path / "missing")]) == 2
    assert "no such directory" in _one_line(capsys.readouterr().err)


def test_run_dir_that_is_not_a_run_is_refused(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "notes.txt").write_text("mine")
    assert main(["optimize", "--method", "sobol", "--budget", "2", "--run-dir", str(tmp_path / "x")]) == 2
    assert "not a wingbo run directory" in _one_line(capsys.readouterr().err)


def test_default_run_dir_under_runs_root(tmp_path, capsys):
    assert main(["optimize", "--method", "random", "--budget", "2", "--runs-root", str(tmp_path / "runs"),
                 "--quiet"]) == 0
    made = list((tmp_path / "runs").iterdir())
    assert len(made) == 1 and made[0].name.startswith("random-s0-")
    assert len(read_run(made[0])) == 2


@pytest.mark.parametrize("method", ["bo", "cand"])
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_n_init_is_one_option_name_for_every_method(method, tmp_path, capsys):
    run_dir = tmp_path / method
    assert main(["optimize", "--method", method, "--n-init", "16", "--budget", "16", "--run-dir", str(run_dir),
                 "--no-progress", "--quiet", "--n-span", "4", "--n-time", "8"]) == 0
    meta = read_metadata(run_dir)
    assert meta["config"]["options"] == {"n_init": 16} and meta["optimizer"]["n_init"] == 16
    assert (read_run(run_dir)["phase"] == "init").all()
    capsys.readouterr()
    assert main(["optimize", "--method", "sobol", "--n-init", "3", "--budget", "3", "--run-dir",
                 str(tmp_path / "s")]) == 2
    assert "n_init" in capsys.readouterr().err and not (tmp_path / "s").exists()


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_a_corrupt_checkpoint_is_one_warning_line_and_the_run_resumes(tmp_path, capsys):
    run_dir = tmp_path / "r"
    args = ["optimize", "--method", "random", "--run-dir", str(run_dir), "--no-progress", "--quiet",
            "--n-span", "4", "--n-time", "8"]
    assert main([*args, "--budget", "3"]) == 0
    (run_dir / "checkpoint.pt").write_bytes(b"garbage")
    capsys.readouterr()
    assert main([*args, "--budget", "5"]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("wingbo optimize: warning: ") and "replaying the records" in err[0]
    assert read_run(run_dir)["eval_index"].tolist() == list(range(5))


@pytest.mark.slow  # about 2.5 s: several short runs through the CLI (termination tests are quick)
def test_stop_rules_on_the_command_line(tmp_path, capsys):
    run_dir = tmp_path / "s"
    base = ["optimize", "--method", "random", "--run-dir", str(run_dir), "--no-progress", "--mass-g", "10",
            "--n-span", "4", "--n-time", "8"]
    assert main([*base, "--budget", "40", "--stop", "target=1e9"]) == 0  # the first feasible sample meets it
    out = capsys.readouterr().out
    meta = read_metadata(run_dir)
    n = meta["n_evaluations"]
    assert n < 40 and meta["stop_reason"].startswith("target:") and "stopped: target: best feasible" in out
    assert meta["stop"] == ["budget=40", "target=1000000000.0"]
    assert main(base) == 0  # a rerun keeps the stored rules: nothing to do
    assert read_metadata(run_dir)["n_evaluations"] == n
    assert main([*base, "--budget", "40"]) == 0  # --budget extends to the budget
    meta = read_metadata(run_dir)
    assert meta["n_evaluations"] == 40 and meta["stop_reason"] == "budget: 40 evaluations"
    capsys.readouterr()
    assert main(["optimize", "--method", "random", "--stop", "sometimes", "--run-dir", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("wingbo optimize: error: --stop 'sometimes': unknown stop rule")
    assert not (tmp_path / "x").exists()


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_a_run_started_under_other_defaults_resumes_with_them_and_says_so(tmp_path, capsys):
    run_dir = tmp_path / "r"
    args = ["optimize", "--method", "bo", "--n-init", "3", "--run-dir", str(run_dir), "--no-progress",
            "--n-span", "4", "--n-time", "8", "--option", "num_restarts=1", "--option", "raw_samples=16"]
    assert main([*args, "--budget", "3"]) == 0
    # what an older version, whose default tr_length_init was 0.6, would have stored
    meta = json.loads((run_dir / "run.json").read_text())
    meta["optimizer"]["tr_length_init"] = 0.6
    (run_dir / "run.json").write_text(json.dumps(meta))
    capsys.readouterr()
    assert main([*args, "--budget", "4"]) == 0
    err = capsys.readouterr().err
    assert (f"wingbo optimize: {run_dir} was started with other defaults; resuming it with its stored settings "
            "tr_length_init=0.6") in err
    assert read_metadata(run_dir)["optimizer"]["tr_length_init"] == 0.6
    assert read_run(run_dir)["eval_index"].tolist() == [0, 1, 2, 3]
