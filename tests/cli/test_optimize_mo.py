"""``wingbo optimize --objectives``: the front table, the Pareto figure, the hypervolume against
the stored exact front, resume checks, and ``wingbo runs`` on multi-objective runs."""

from __future__ import annotations

import pytest

from wingbo.cli import main
from wingbo.problems.fronts import reference_front
from wingbo.problems.hover_spec import HoverSpec
from wingbo.records import read_metadata, read_run, summarize_run


def _one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("argv, words", [
    (["--objectives", "tip_radius"], ["objectives: one objective must be power"]),
    (["--objectives", "power,span"], ["objectives: unknown 'span'", "tip_radius"]),
    (["--objectives", "power,tip_radius", "--method", "cobyqa"],
     ["method 'cobyqa' optimises one objective", "sobol", "random"]),
])
def test_objective_errors_are_one_line(tmp_path, capsys, argv, words):
    rc = main(["optimize", *argv, "--run-dir", str(tmp_path / "r"), "--no-progress", "--budget", "2"])
    assert rc == 2
    line = _one_line(capsys.readouterr().err)
    for w in words:
        assert w in line, line
    assert not (tmp_path / "r").exists()


@pytest.mark.slow  # several seconds: twelve evaluations, a resume and a figure
def test_a_two_objective_sobol_run_prints_its_front_and_writes_its_figure(tmp_path, capsys):
    run_dir = tmp_path / "mo"
    rc = main(["optimize", "--objectives", "power,tip_radius", "--method", "sobol", "--budget", "12",
               "--run-dir", str(run_dir), "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0
    df = read_run(run_dir)
    assert len(df) == 12 and {"objective_p_star_w_per_g", "objective_tip_radius_mm"} <= set(df.columns)
    # the tip radius is r0 + L (mm)
    assert (df["objective_tip_radius_mm"] - df["r0_mm"] - df["L_mm"]).abs().max() < 1e-9
    front = reference_front(HoverSpec(objectives=("power", "tip_radius")))
    meta = read_metadata(run_dir)
    assert meta["max_hypervolume"] == front.hypervolume and meta["config"]["problem_args"]["objectives"] == [
        "power", "tip_radius"]
    s = summarize_run(run_dir)
    assert f"hypervolume {s['hypervolume']:.6g} at reference point" in out
    assert f"the exact front's {front.hypervolume:.6g}" in out
    if df["feasible"].any():
        assert "Pareto front (" in out and "P* [W/g]" in out and "R [mm]" in out and "f [Hz]" in out
    else:
        assert "no feasible design found" in out
    figure = run_dir / "pareto.png"
    assert figure.is_file() and figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"figure: {figure}" in out

    # other objectives on the same run are refused; the stored ones resume it
    assert main(["optimize", "--objectives", "power,frequency", "--run-dir", str(run_dir), "--no-progress"]) == 2
    assert "was run with --objectives power,tip_radius, not power,frequency" in _one_line(capsys.readouterr().err)
    assert main(["optimize", "--run-dir", str(run_dir), "--budget", "14", "--no-progress", "--quiet"]) == 0
    assert len(read_run(run_dir)) == 14
    assert capsys.readouterr().out.strip().split("\t")[0] == str(run_dir)

    assert main(["runs", str(run_dir)]) == 0
    out = capsys.readouterr().out
    assert "HV" in out and "log10 HV regret" in out


def test_the_front_table_is_short_and_spread_along_the_front(tmp_path, monkeypatch):
    import numpy as np
    import pandas as pd

    from wingbo.cli.optimize import FRONT_ROWS, format_front
    from wingbo.problems.hover import HoverProblem
    import wingbo.cli.optimize as opt

    problem = HoverProblem(objectives=("power", "tip_radius"))
    # 30 mutually non-dominated feasible rows and one dominated one
    r = np.linspace(100.0, 250.0, 30)
    rows = pd.DataFrame({"eval_index": np.arange(31), "objective_p_star_w_per_g": np.r_[3.0 / r, 1.0],
                         "objective_tip_radius_mm": np.r_[r, 300.0], "f_hz": np.full(31, 25.0),
                         "feasible": True})

    class Summary:
        run_id, n_evaluations, budget, status, n_feasible, n_failed, stop_reason = "x", 31, 31, "completed", 31, 0, None
        hypervolume, log_hypervolume_regret = 1.0, 0.5

    monkeypatch.setattr(opt, "read_run", lambda _d: rows)
    text = format_front(problem, tmp_path, Summary())
    assert "hypervolume 1 at reference point" in text and "log10 regret 0.5" in text
    assert f"Pareto front ({FRONT_ROWS} of its 30 points)" in text
    body = text.splitlines()[-FRONT_ROWS:]
    evals = [int(line.split()[0]) for line in body]
    assert evals[0] == 0 and evals[-1] == 29 and evals == sorted(evals) and 30 not in evals


def test_plot_pareto_draws_the_designs_the_front_and_the_reference(tmp_path):
    import numpy as np

    from wingbo.plots import plot_pareto, save_figure

    Y = np.array([[3.0, 1.0], [2.0, 2.0], [1.0, 3.0], [2.5, 2.5], [0.1, 0.1], [np.nan, np.nan]])
    feasible = np.array([True, True, True, True, False, False])
    ref = np.array([[2.8, 0.9], [1.8, 1.9], [0.9, 2.9]])
    fig = plot_pareto(Y, feasible, ["P*", "R"], colour=np.arange(6.0), reference_front=ref)
    ax = fig.axes[0]
    labels = ax.get_legend_handles_labels()[1]
    assert labels == ["infeasible (1)", "feasible (4)", "front (3)", "reference front"]
    (front,) = [ln for ln in ax.get_lines() if ln.get_label() == "front (3)"]
    assert front.get_xdata().tolist() == [1.0, 2.0, 3.0]  # R on the horizontal axis, ascending
    assert front.get_ydata().tolist() == [3.0, 2.0, 1.0]
    assert len(fig.axes) == 2  # the colour bar
    # the axes span the feasible designs and the reference front (not the infeasible outlier)
    assert ax.get_xlim()[0] > 0.1 and ax.get_ylim()[0] > 0.1
    assert save_figure(fig, tmp_path / "p", formats=("png",))[0].is_file()
    with pytest.raises(ValueError, match="objectives must be n x k with k >= 2"):
        plot_pareto(Y[:, :1], feasible, ["P*"])
    with pytest.raises(ValueError, match="need as many feasible flags"):
        plot_pareto(Y, feasible[:2], ["P*", "R"])
