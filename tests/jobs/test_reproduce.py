"""The paper reproduction (``wingbo.jobs.reproduce.job``) on a reduced resolution, and the plot helpers.

One quick reproduction runs per module (about 10 s on two cores); the best design comes
from a ``reference_optimum.json`` written by the test, so the built-in search is tested on
its own with a tiny budget.
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pandas as pd
import pytest
import torch

from wingbo import plots
from wingbo.cli import build_parser, main
from wingbo.physics.kinematics import pitch_shape
from wingbo.problems.hover import HoverProblem
from wingbo._util.data import DATA_DIR
from wingbo.jobs.reproduce import (FIGURES, QUICK_RESOLUTION, load_reference_optimum, reproduce,
                              rotation_fraction, search_best_design)
from wingbo.space import COLUMNS, PAPER_OPTIMUM

pytestmark = pytest.mark.slow  # runs the reproduction (figures, tables): the full tier only

# a feasible design near the model's optimum (found by the built-in search); only used as input
BEST = [100.0, 188.3, 58.7, 3.6141, 90.0, 50.9485, 68.9336, 4.3563]


def _md_rows(text: str, header_start: str) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the Markdown table whose header starts with ``header_start``,
    parsed by splitting on '|'."""
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("| " + header_start))
    split = lambda line: [c.strip() for c in line.strip()[1:-1].split("|")]  # noqa: E731
    header = split(lines[i])
    assert set(lines[i + 1].replace("|", "").replace(" ", "")) <= set(":-")
    rows = []
    for line in lines[i + 2:]:
        if not line.startswith("|"):
            break
        rows.append(split(line))
    assert all(len(r) == len(header) for r in rows)
    return header, rows


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    data = tmp_path_factory.mktemp("data")
    shutil.copy(DATA_DIR / "paper_values.json", data / "paper_values.json")
    (data / "reference_optimum.json").write_text(json.dumps(
        {"design": dict(zip(COLUMNS, BEST)), "p_star_w_per_g": 0.0232581}))
    out = tmp_path_factory.mktemp("repro")
    result = reproduce(out, quick=True, data_dir=data, sensitivity_points=5, contour_points=7, dpi=72)
    return result, out


def test_every_file_is_written(run):
    result, out = run
    for stem in FIGURES:
        for ext in ("png", "svg"):
            path = out / f"{stem}.{ext}"
            assert path.is_file() and path.stat().st_size > 5000, path
        assert (out / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert b"<svg" in (out / f"{stem}.svg").read_bytes()[:2000]
    for name in ("report.md", "values.json", "values.csv", "sensitivity.csv", "sensitivity_sweeps.csv"):
        assert (out / name).is_file(), name
    report = (out / "report.md").read_text()
    for stem in FIGURES:
        assert f"]({stem}.png)" in report


def test_report_table_parses_and_matches_a_direct_evaluation(run):
    result, out = run
    header, rows = _md_rows((out / "report.md").read_text(), "quantity | paper")
    assert header == ["quantity", "paper", "wingbo (this model)", "difference"]
    assert len(rows) == len(result.table)
    problem = HoverProblem(resolution=QUICK_RESOLUTION)
    res = problem.evaluate_designs(torch.tensor([PAPER_OPTIMUM], dtype=torch.float64))
    direct = {k: float(v[0]) for k, v in problem.output_columns(res).items()}
    direct["aero_over_inertial_power"] = direct["power_aero_w"] / direct["power_inertial_w"]
    direct["twist_deg"] = PAPER_OPTIMUM[6] - PAPER_OPTIMUM[5]
    direct["rotation_fraction_of_half_cycle"] = rotation_fraction(PAPER_OPTIMUM[7])
    paper = json.loads((DATA_DIR / "paper_values.json").read_text())["reported_at_table2_design"]
    for key, row in zip(result.table["key"], rows):
        ours = float(row[2])
        assert ours == pytest.approx(direct[key], rel=2e-3, abs=1e-9), key
        assert float(row[1].replace("≈", "").replace("(implied)", "")) > 0, key
    by_key = dict(zip(result.table["key"], rows))
    assert float(by_key["lift_g"][1].lstrip("≈ ")) == paper["lift_one_wing_g"]["value"]
    assert float(by_key["reynolds"][1].lstrip("≈ ")) == paper["reynolds"]["value"]
    # the docs/model.md §10 values of the model itself, to the accuracy of the quick resolution
    assert float(by_key["lift_g"][2]) == pytest.approx(15.13063, rel=1e-3)
    assert float(by_key["power_w"][2]) == pytest.approx(0.9898584, rel=1e-3)


def test_values_json_and_csv_round_trip(run):
    result, out = run
    values = json.loads((out / "values.json").read_text())
    assert values == result.values
    assert [r["wingbo"] for r in values["table"]] == pytest.approx(result.table["wingbo"].tolist(), rel=1e-12)
    csv = pd.read_csv(out / "values.csv")
    assert csv["key"].tolist() == result.table["key"].tolist()
    assert csv["wingbo"].to_numpy() == pytest.approx(result.table["wingbo"].to_numpy(), rel=1e-12)
    assert values["table2_design"] == dict(zip(COLUMNS, PAPER_OPTIMUM))
    assert np.asarray(values["contours"]["lift_g"]).shape == (7, 7)


def test_best_design_from_the_reference_file(run):
    result, out = run
    assert result.best.source == "reference_optimum.json"
    assert list(result.best.design) == BEST
    b = result.values["best_design"]
    assert b["outputs"]["p_star_w_per_g"] < result.values["table2_outputs"]["p_star_w_per_g"]
    assert b["p_star_change_vs_table2_pct"] == pytest.approx(
        100 * (b["outputs"]["p_star_w_per_g"] / result.values["table2_outputs"]["p_star_w_per_g"] - 1))
    header, rows = _md_rows((out / "report.md").read_text(), "variable | Table 2 (paper)")
    assert [float(r[2]) for r in rows] == pytest.approx(BEST, rel=1e-5)


def test_sensitivity_stops_angles_at_90_deg(run):
    result, out = run
    sweeps = result.sweeps
    assert sweeps["value"][sweeps["variable"] == "theta_tip_deg"].max() == pytest.approx(90.0)
    assert sweeps.groupby("variable")["scale"].min().to_numpy() == pytest.approx(np.full(8, 0.8))
    header, rows = _md_rows((out / "report.md").read_text(), "variable | Table 2 value")
    assert len(rows) == 8
    tip = rows[COLUMNS.index("theta_tip_deg")]
    assert tip[3] == "—" and "90" in tip[-1]
    f_row = rows[COLUMNS.index("f_hz")]
    d = sweeps[(sweeps["variable"] == "f_hz") & np.isclose(sweeps["scale"], 1.2)]
    assert float(f_row[3].replace("%", "")) == pytest.approx(float(d["lift_change_pct"].iloc[0]), abs=0.006)
    assert float(f_row[3].replace("%", "")) > 0 and float(f_row[5].replace("%", "")) > 0  # faster: more lift, power


def test_rotation_fraction_matches_the_pitch_shape():
    assert rotation_fraction(3.18) == pytest.approx(0.19142, abs=1e-5)  # docs/model.md §10
    for c in (0.3, 1.0, 3.18, 5.0):
        tau = torch.linspace(0, 2 * math.pi, 200001, dtype=torch.float64)[:-1]
        g = pitch_shape(torch.tensor(c, dtype=torch.float64), torch.tensor(1.0, dtype=torch.float64),
                        torch.sin(tau), torch.cos(tau)).value
        # |G| < 0.95 for 4 phases per period, each rotation_fraction of a half period
        assert float((g.abs() < 0.95).double().mean()) / 2 == pytest.approx(rotation_fraction(c), abs=1e-4)


def test_builtin_search_finds_a_better_feasible_design():
    problem = HoverProblem(resolution=QUICK_RESOLUTION)
    best = search_best_design(problem, None, n_sobol=16, n_starts=0, maxiter=3)
    assert best.source == "built-in search"
    res = problem.evaluate_designs(torch.tensor([best.design], dtype=torch.float64))
    table2 = problem.evaluate_designs(torch.tensor([PAPER_OPTIMUM], dtype=torch.float64))
    assert bool(res.feasible[0]) and float(res.p_star[0]) < float(table2.p_star[0])


def test_load_reference_optimum_layouts(tmp_path):
    for raw in ({"design": BEST, "p_star": 0.02}, {"optimum": {"design_display": dict(zip(COLUMNS, BEST))}}):
        path = tmp_path / "ref.json"
        path.write_text(json.dumps(raw))
        design, p, _ = load_reference_optimum(path)
        assert design == BEST
    path.write_text(json.dumps({"nothing": 1}))
    with pytest.raises(ValueError):
        load_reference_optimum(path)


def test_cli_registers_reproduce_and_reports_bad_options(tmp_path, capsys):
    sub = build_parser()._subparsers._group_actions[0]
    assert "reproduce" in sub.choices
    assert main(["reproduce", "--out", str(tmp_path / "x"), "--formats", "gif"]) == 2
    assert main(["reproduce", "--out", str(tmp_path / "x"), "--n-time", "3"]) == 2
    err = capsys.readouterr().err
    assert err.count("wingbo reproduce: error:") == 2 and not (tmp_path / "x").exists()


def test_plot_samples_and_convergence(tmp_path):
    rng = np.random.default_rng(0)
    n = 60
    df = pd.DataFrame({"eval_index": np.arange(n), "penalized_objective": np.exp(rng.normal(-2, 2, n)),
                       "feasible": rng.random(n) < 0.5})
    fig = plots.plot_samples(df)
    assert fig.axes[0].get_yscale() == "log"
    assert plots.save_figure(fig, tmp_path / "samples", ("png",), dpi=80)[0].stat().st_size > 1000
    long = pd.DataFrame([{"eval_index": i, "seed": s, "best_feasible_objective": 0.03 - 0.005 * (1 - np.exp(-i / 10))
                          + 0.001 * s if i > 2 else np.nan} for s in range(3) for i in range(40)])
    wide = long.pivot(index="eval_index", columns="seed", values="best_feasible_objective").reset_index()
    fig = plots.plot_convergence({"A": long, "B": wide}, reference=0.0232)
    assert len(fig.axes) == 2 and fig.axes[1].get_yscale() == "log"
    fig1 = plots.plot_convergence({"A": long})
    assert len(fig1.axes) == 1
    assert plots.save_figure(fig, tmp_path / "conv", ("pdf",))[0].stat().st_size > 1000


def test_save_figure_lays_out_once_and_keeps_the_figures_layout_engine(tmp_path):
    """Every format shows the layout of the first file's draw (constrained layout run once), and the
    figure keeps its constrained layout for later draws."""
    import matplotlib.pyplot as plt
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    fig, ax = plt.subplots(figsize=(3, 2), layout="constrained")
    ax.semilogy([1, 2, 3], [1e-3, 1e-1, 1e1])
    ax.set_ylabel("a long label, to move the axes")
    paths = plots.save_figure(fig, tmp_path / "f", ("png", "svg"), dpi=50)
    assert [p.name for p in paths] == ["f.png", "f.svg"] and all(p.stat().st_size > 1000 for p in paths)
    assert isinstance(fig.get_layout_engine(), ConstrainedLayoutEngine)
    laid_out = ax.get_position().bounds
    assert laid_out != (0.125, 0.11, 0.775, 0.77)  # matplotlib's default axes box: the layout ran
    fig.savefig(tmp_path / "again.png", dpi=50)  # a later draw lays out again, to the same box
    assert ax.get_position().bounds == pytest.approx(laid_out, abs=1e-3)
    plt.close(fig)
