"""``wingbo benchmark``: the config, the tables' and data profile's math on hand-made records, a
tiny benchmark end to end (records, report, resume, report-only), one-line CLI errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from wingbo.cli.main import main
from wingbo.errors import ConfigError
from wingbo.jobs.benchmark import (BenchmarkConfig, benchmark_config_from_dict, data_profile, evals_to, leaderboard,
                                   load_benchmark_config, regret_at, regret_curve, run_benchmark,
                                   summarize_problems)
from wingbo.jobs.benchmark.report import quantile_inf
from wingbo.jobs.compare import run_dir_for
from wingbo.records import read_run

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "experiments" / "configs"


# ---------------------------------------------------------------------------------------- config
def test_config_files_load():
    assert load_benchmark_config(CONFIGS / "benchmark_default.toml") == BenchmarkConfig()
    full = load_benchmark_config(CONFIGS / "benchmark_full.toml")
    assert len(full.seeds) >= 5 and full.budget >= 100 and len(full.problems) == 8
    assert {"optuna-tpe", "optuna-gp", "ax", "cma", "cobyqa", "de", "egobox", "bo"} <= {m.method for m in full.methods}
    names = sorted(p.name for p in CONFIGS.glob("benchmark_*.toml"))  # (benchmark.toml is a comparison config)
    assert {"benchmark_peers.toml", "benchmark_tiny.toml", "benchmark_ackley20.toml"} <= set(names)
    for name in names:  # every benchmark config of the repository loads and round-trips
        cfg = load_benchmark_config(CONFIGS / name)
        assert benchmark_config_from_dict(cfg.to_dict()) == cfg
    ackley = load_benchmark_config(CONFIGS / "benchmark_ackley20.toml")
    assert ackley.method("bo-rugged").options["local-search.rugged_noise"] == 2e-3


@pytest.mark.parametrize("doc, message", [
    ({"budgett": 3}, "unknown key"),
    ({"problems": ["nope"]}, "unknown problem 'nope'"),
    ({"problems": []}, "no problem named"),
    ({"methods": ["sobol", "sobol"]}, "labels must be unique"),
    ({"tolerances": [2.0]}, r"tolerances must be numbers in \(0, 1\)"),
    ({"checkpoints": [0]}, "checkpoints must be positive"),
    ({"budget": 0}, "budget must be a positive integer"),
    ({"seeds": [0, 0]}, "distinct"),
    ({"seeds": [0], "n_seeds": 2}, "seeds or n_seeds"),
    ({"n_seeds": 0}, "n_seeds must be a positive integer, got 0"),
    ({"seeds": 3}, "seeds must be a list of integers, got 3"),
    ({"hover": {"mass": 3}}, r"hover: unknown key"),
    ({"methods": [{"name": "x", "optons": {}}]}, r"methods\[0\]: unknown key"),
])
def test_config_errors_are_one_line(doc, message):
    with pytest.raises(ConfigError, match=message) as e:
        benchmark_config_from_dict(doc, source="cfg.toml")
    assert "\n" not in str(e.value) and str(e.value).startswith("cfg.toml")


def test_a_null_option_is_none():
    """As in a comparison's config (TOML has no null): an option "null" is None."""
    cfg = benchmark_config_from_dict({"methods": [{"name": "bo", "options": {"objective_tail": "null"}}]})
    assert cfg.methods[0].options == {"objective_tail": None}


# ---------------------------------------------------------------------------------------- the math
def test_regret_and_hitting_times():
    best = np.array([np.inf, np.inf, 12.0, 10.5, 10.05, 10.005])
    curve = regret_curve(best, 10.0, 10.0)
    np.testing.assert_allclose(curve, [np.inf, np.inf, 0.2, 0.05, 0.005, 0.0005])
    assert evals_to(curve, 1e-2) == 5 and evals_to(curve, 1e-3) == 6 and math.isinf(evals_to(curve, 1e-4))
    assert regret_at(curve, 3) == pytest.approx(0.2) and math.isnan(regret_at(curve, 7))
    assert quantile_inf([1.0, np.nan, 3.0], 0.5) == 3.0  # NaN (no feasible point) counts as worst
    assert math.isnan(quantile_inf([], 0.5))


def _hand_made():
    """Two problems x two methods x two seeds with known hitting times (budget 10)."""
    cfg = benchmark_config_from_dict({"problems": ["welded-beam", "speed-reducer"], "methods": ["a", "b"],
                                      "seeds": [0, 1], "budget": 10, "checkpoints": [5, 10],
                                      "tolerances": [0.01, 0.001]})
    times = {  # (problem, label, seed): (evals to 1 %, evals to 0.1 %, final regret)
        ("welded-beam", "a", 0): (3, 6, 1e-4), ("welded-beam", "a", 1): (4, math.inf, 5e-3),
        ("welded-beam", "b", 0): (math.inf, math.inf, 0.2), ("welded-beam", "b", 1): (8, math.inf, 9e-3),
        ("speed-reducer", "a", 0): (2, 2, 0.0), ("speed-reducer", "a", 1): (math.inf, math.inf, math.inf),
        ("speed-reducer", "b", 0): (5, 9, 1e-4), ("speed-reducer", "b", 1): (5, 10, 1e-4),
    }
    rows = [{"problem": p, "label": m, "method": m, "seed": s, "status": "completed", "evaluations": 10,
             "feasible_fraction": 0.5, "regret": r, "regret_at_5": r * 2, "regret_at_10": r,
             "evals_to_1pct": t1, "evals_to_0p1pct": t2, "seconds_per_iteration": 0.1, "compute_seconds": 1.0}
            for (p, m, s), (t1, t2, r) in times.items()]
    return cfg, pd.DataFrame(rows)


def test_data_profile_on_hand_made_records():
    cfg, per_run = _hand_made()
    refs = {"welded-beam": object(), "speed-reducer": object()}
    prof = data_profile(cfg, per_run, refs)
    at = lambda tau, m, n: float(prof[(prof.tau == tau) & (prof.label == m) & (prof.evaluations == n)].fraction.iloc[0])  # noqa: E731
    # a at tau = 1e-2: solved at 3, 4, 2 (one never): 0 at n=1, 1/4 at 2, 2/4 at 3, 3/4 from 4 on
    assert [at(0.01, "a", n) for n in (1, 2, 3, 4, 10)] == [0.0, 0.25, 0.5, 0.75, 0.75]
    assert [at(0.01, "b", n) for n in (4, 5, 8, 10)] == [0.0, 0.5, 0.75, 0.75]
    assert [at(0.001, "a", n) for n in (1, 2, 6, 10)] == [0.0, 0.25, 0.5, 0.5]
    assert [at(0.001, "b", n) for n in (8, 9, 10)] == [0.0, 0.25, 0.5]
    assert set(prof.evaluations) == set(range(0, 11))
    # a problem without a reference is left out of the pairs
    prof1 = data_profile(cfg, per_run, {"welded-beam": object(), "speed-reducer": None})
    assert float(prof1[(prof1.tau == 0.01) & (prof1.label == "a") & (prof1.evaluations == 10)].fraction.iloc[0]) == 1.0


def test_problem_table_and_leaderboard_on_hand_made_records():
    cfg, per_run = _hand_made()
    table = summarize_problems(cfg, per_run)
    wb_a = table[(table.problem == "welded-beam") & (table.label == "a")].iloc[0]
    assert wb_a.evals_to_1pct_median == 3.5 and wb_a.reached_1pct == 2 and wb_a.reached_0p1pct == 1
    assert wb_a.regret_median == 1e-4  # nearest rank of two values at 0.5: the lower
    sr_a = table[(table.problem == "speed-reducer") & (table.label == "a")].iloc[0]
    assert math.isinf(sr_a.evals_to_1pct_median) and sr_a.regret_q75 == math.inf
    prof = data_profile(cfg, per_run, {"welded-beam": 1, "speed-reducer": 1})
    board = leaderboard(cfg, table, prof)
    a, b = (board[board.label == m].iloc[0] for m in ("a", "b"))
    assert a.solved_1pct == 0.75 and b.solved_1pct == 0.75 and a.solved_0p1pct == 0.5 and b.solved_0p1pct == 0.5
    # ties on the solved shares: the area decides (a solves earlier)
    assert board.label.tolist() == ["a", "b"] and a.profile_area_1pct > b.profile_area_1pct
    assert a.mean_rank == 1.0 and b.mean_rank == 2.0  # welded-beam: a 1e-4 < b 9e-3; speed-reducer: a 0.0 < b


# ---------------------------------------------------------------------------------------- end to end
def tiny(**changes) -> BenchmarkConfig:
    doc = {"name": "t", "problems": ["welded-beam", "tension-compression-string"], "methods": ["sobol", "random"],
           "seeds": [0, 1], "budget": 12, "checkpoints": [6, 12]}
    doc.update(changes)
    return benchmark_config_from_dict(doc)


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "out"
    cfg = tiny()
    return cfg, out, run_benchmark(cfg, out, progress=False, fsync=False, isolate=False)


@pytest.mark.slow
def test_tiny_benchmark_outputs(done):
    cfg, out, res = done
    assert res.status == "completed" and not res.failed and len(res.runs) == 8
    for name in ("report.md", "leaderboard.md", "leaderboard.csv", "summary.csv", "runs.csv", "data_profile.csv",
                 "data_profile.png", "benchmark.json", "config.json", "welded-beam/convergence.png",
                 "tension-compression-string/convergence.svg"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    per_run = pd.read_csv(out / "runs.csv")
    assert len(per_run) == 8
    from wingbo.problems.registry import reference_optimum

    for problem, spec, seed in cfg.runs:  # the tables agree with the records
        df = read_run(run_dir_for(out, f"{problem}/{spec.label}", seed))
        assert df["eval_index"].tolist() == list(range(cfg.budget)) and (df["method"] == spec.method).all()
        feas = df[df["feasible"]]
        row = per_run[(per_run.problem == problem) & (per_run.label == spec.label) & (per_run.seed == seed)].iloc[0]
        ref = reference_optimum(problem)
        if len(feas):
            assert row.best_objective == pytest.approx(feas["objective"].min())
            assert row.regret == pytest.approx((feas["objective"].min() - ref.value) / ref.scale)
        assert row.feasible_fraction == pytest.approx(df["feasible"].mean())
    md = (out / "report.md").read_text()
    assert "## Leaderboard" in md and "### welded-beam" in md and "regret @6" in md and "evals to 0.1 %" in md
    lines = [ln for ln in (out / "leaderboard.md").read_text().splitlines() if ln.startswith("|")]
    assert len(lines) == 2 + 2 and all(len(ln.split("|")) == len(lines[0].split("|")) for ln in lines)
    prof = pd.read_csv(out / "data_profile.csv")
    assert set(prof.tau) == {0.01, 0.001} and prof.fraction.between(0, 1).all()


@pytest.mark.slow
def test_rerun_skips_and_resumes(done, tmp_path):
    cfg, out, _ = done
    res = run_benchmark(cfg, out, progress=False, fsync=False, isolate=False)
    assert [r["action"] for r in res.runs] == ["skipped"] * 8
    # a larger budget extends every run; the first rows stay as they were
    before = read_run(run_dir_for(out, "welded-beam/sobol", 0))
    more = tiny(budget=14)
    res = run_benchmark(more, out, progress=False, fsync=False, isolate=False)
    assert {r["action"] for r in res.runs} == {"resumed"}
    after = read_run(run_dir_for(out, "welded-beam/sobol", 0))
    assert len(after) == 14
    cols = ["eval_index", "u0", "u1", "u2", "u3", "objective"]
    pd.testing.assert_frame_equal(after[cols].iloc[:12].reset_index(drop=True), before[cols])
    # --report-only redraws from the records
    assert main(["benchmark", "--report-only", "--out", str(out), "--problems", "welded-beam,tension-compression-string",
                 "--methods", "sobol,random", "--seeds", "2", "--budget", "14"]) == 0


@pytest.mark.slow
def test_benchmark_in_worker_processes(tmp_path):
    """The comparison's worker processes run benchmark tasks (its target hook), 2 at a time."""
    cfg = tiny(problems=["tension-compression-string"], seeds=[0])
    res = run_benchmark(cfg, tmp_path / "out", workers=2, progress=False, fsync=False)
    assert res.status == "completed" and not res.failed
    here = run_benchmark(cfg, tmp_path / "here", progress=False, fsync=False, isolate=False)
    for label in ("sobol", "random"):
        a = read_run(run_dir_for(tmp_path / "out", f"tension-compression-string/{label}", 0))
        b = read_run(run_dir_for(tmp_path / "here", f"tension-compression-string/{label}", 0))
        pd.testing.assert_frame_equal(a[["u0", "u1", "u2", "objective"]], b[["u0", "u1", "u2", "objective"]])
    assert here.status == "completed"


# ---------------------------------------------------------------------------------------- the CLI
@pytest.mark.parametrize("args, message", [
    (["--config", "/nonexistent.toml"], "no such config file"),
    (["--problems", "hover,nope"], "unknown problem 'nope'"),
    (["--methods", "bo,nope", "--problems", "welded-beam"], "unknown method 'nope'"),
    (["--budget", "0", "--methods", "sobol"], "budget must be a positive integer"),
    (["--workers", "0", "--methods", "sobol", "--problems", "welded-beam"], "--workers must be >= 1"),
    (["--report-only", "--out", "/nonexistent-dir"], "nothing to report"),
])
def test_cli_errors_are_one_line(args, message, capsys, tmp_path):
    assert main(["benchmark", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("wingbo benchmark: error:") and message in err[0]


def test_cli_bad_toml_and_missing_package(capsys, tmp_path, monkeypatch):
    bad = tmp_path / "bad.toml"
    bad.write_text("budget = [\n")
    assert main(["benchmark", "--config", str(bad)]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("budget = 3\nproblemz = ['hover']\n")
    assert main(["benchmark", "--config", str(unknown)]) == 2
    assert "unknown key(s) ['problemz']" in capsys.readouterr().err
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "cma" else real(name, *a))
    assert main(["benchmark", "--methods", "cma", "--problems", "welded-beam", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs the cma package" in err[0] and "wingbo[peers]" in err[0]
    assert not (tmp_path / "o").exists()  # nothing ran


def test_cli_list(capsys):
    assert main(["benchmark", "--list"]) == 0
    out = capsys.readouterr().out
    assert "pressure-vessel" in out and "f* = 6059.71" in out and "optuna-tpe" in out


def test_regret_cells_are_always_in_percent():
    from wingbo.jobs.benchmark.report import _fmt_regret

    assert [_fmt_regret(v) for v in (0.00247, 5.2e-5, 2.79e-9, 3.9, 12.0, -1.1e-7, math.inf, math.nan)] == [
        "0.247 %", "0.0052 %", "2.79e-07 %", "390 %", "1.2e+03 %", "-1.1e-05 % (below f*)", "∞", "–"]
