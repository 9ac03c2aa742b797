"""Reproduce the paper's results (Table 2, Figures 8-11) with the wingbo model.

``reproduce(out_dir)`` evaluates the paper's Table 2 design with the UBET evaluator and the
hover problem, runs the one-at-a-time sensitivity study and the pitch-amplitude maps, takes
the best design the optimisers found (``wingbo/data/reference_optimum.json`` when another run has
written it, else a short built-in multi-start SLSQP), and writes into ``out_dir``::

    report.md                  the paper's reported values next to ours, the best design,
                               the sensitivity table, the figures with captions
    figure8.png / .svg         Figure 8 (b)-(f) (+ AoA panel) at the Table 2 design
    figure9.png / .svg         vertical and horizontal force histories
    figure10.png / .svg        sensitivity study, 0.8x .. 1.2x of each variable
    figure11.png / .svg        vertical force and power over the root/tip pitch amplitudes
    values.json                every number of the report (machine-readable)
    values.csv                 the main table (paper vs wingbo)
    sensitivity.csv            the sensitivity summary (changes at 0.8x and 1.2x)
    sensitivity_sweeps.csv     every point of the sweeps

Every number in the report comes from the code; the only typed numbers are the paper's,
read from ``wingbo/data/paper_values.json``.

Units: forces in gram-force (gf, 1 gf = 1e-3 kg x 9.8 m s^-2), one wing; powers in W, one
wing; angles in deg; time as t/T.
"""

from __future__ import annotations

import csv
import json
import math
import platform
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd
import torch

from wingbo import __version__
from wingbo._util.data import DATA_DIR
from wingbo._util.jsonio import jsonable
from wingbo._util.provenance import utc_now_iso
from wingbo.jobs.reproduce.compute import main_table, model_check, pitch_maps, scalar_outputs, sensitivity
from wingbo.jobs.reproduce.config import (DEFAULT_SIZES, QUICK_RESOLUTION, QUICK_SIZES, REPORT_RESOLUTION,
                                          SENSITIVITY_RANGE, load_paper_values)
from wingbo.jobs.reproduce.report import report_markdown
from wingbo.jobs.reproduce.search import BestDesign, load_best_design_file, resolve_best_design
from wingbo.physics import Resolution
from wingbo.problems.hover import HoverProblem
from wingbo.space import COLUMNS, PAPER_OPTIMUM, TABLE1_SPACE

__all__ = ["ReproductionResult", "reproduce"]


@dataclass(frozen=True)
class ReproductionResult:
    """What ``reproduce`` computed and wrote.

    out_dir: the output folder; files: ``{name: path}`` of everything written; table: the main
    table (one row per quantity: key, quantity, unit, paper, wingbo, difference, ...);
    sensitivity: the summary of the sensitivity study; sweeps: every sweep point; best: the
    best design; values: the content of ``values.json``; seconds: wall time; timings: per
    stage [s].
    """

    out_dir: Path
    files: dict[str, Path]
    table: pd.DataFrame
    sensitivity: pd.DataFrame
    sweeps: pd.DataFrame
    best: BestDesign
    values: dict[str, Any]
    seconds: float
    timings: dict[str, float]


def reproduce(out_dir: str | Path, resolution: Resolution | None = None, sensitivity_points: int | None = None,
              contour_points: int | None = None, best_design: Any = None, quick: bool = False,
              history_points: int | None = None, data_dir: str | Path | None = None,
              formats: Sequence[str] = ("png", "svg"), dpi: int | None = None,
              progress: Callable[[str], None] | None = None) -> ReproductionResult:
    """Reproduce the paper's Table 2 values and Figures 8-11 into ``out_dir``.

    Args:
        out_dir: output folder (created).
        resolution: evaluator resolution for every number and figure (default
            ``REPORT_RESOLUTION``; ``QUICK_RESOLUTION`` with ``quick``).
        sensitivity_points: points per variable over 0.8x .. 1.2x (default 41, quick 5).
        contour_points: points per axis of the [0, 90] deg pitch-amplitude maps (default
            46, i.e. 2 deg steps; quick 7).
        best_design: None (read ``wingbo/data/reference_optimum.json`` if it exists, else a quick
            built-in multi-start SLSQP), 8 display-unit values, a path to a JSON file with a
            design, or a ``BestDesign``.
        quick: coarse settings for tests and smoke runs (a few seconds of compute).
        history_points: time intervals per period of the histories (default 400, quick 64).
        data_dir: folder of ``paper_values.json`` / ``reference_optimum.json`` (default the
            repository's ``wingbo/data/``).
        formats: figure formats besides the report (default PNG and SVG; "pdf" works too).
        dpi: PNG resolution (default 300, quick 150).
        progress: called with one-line progress messages (e.g. ``print``).

    Returns a ``ReproductionResult``; writes the files listed in the module docstring.
    """
    from wingbo import plots

    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    say = progress or (lambda s: None)
    settings = dict(QUICK_SIZES if quick else DEFAULT_SIZES)
    if sensitivity_points is not None:
        settings["sensitivity_points"] = int(sensitivity_points)
    if contour_points is not None:
        settings["contour_points"] = int(contour_points)
    if history_points is not None:
        settings["history_points"] = int(history_points)
    if settings["sensitivity_points"] < 2 or settings["contour_points"] < 2 or settings["history_points"] < 4:
        raise ValueError("need sensitivity_points >= 2, contour_points >= 2 and history_points >= 4")
    if settings["history_points"] % 2:
        settings["history_points"] += 1
    resolution = resolution or (QUICK_RESOLUTION if quick else REPORT_RESOLUTION)
    dpi = dpi or (150 if quick else 300)
    data_dir = Path(data_dir or DATA_DIR)
    out = Path(out_dir)
    if isinstance(best_design, (str, Path)):  # checked before any computation and before OUT is created
        best_design = load_best_design_file(best_design)
    out.mkdir(parents=True, exist_ok=True)

    paper = load_paper_values(data_dir)
    design = [float(v) for v in paper["table2_design"]["values"]]
    if list(paper["table2_design"]["columns"]) != list(COLUMNS):
        raise ValueError("wingbo/data/paper_values.json: table2_design columns differ from wingbo.space.COLUMNS")
    if not np.allclose(design, PAPER_OPTIMUM, rtol=0, atol=1e-12):
        warnings.warn("wingbo/data/paper_values.json's Table 2 design differs from wingbo.space.PAPER_OPTIMUM; "
                      "using the data file's")
    problem = HoverProblem(resolution=resolution)
    x_star = torch.tensor([design], dtype=torch.float64)

    # --- Table 2 design ------------------------------------------------------------------
    t0 = time.perf_counter()
    ours = scalar_outputs(problem, design)
    table = main_table(paper, ours, problem.mass_g)
    check = model_check(paper, ours, problem.constants.wing_areal_density)
    timings["table2"] = time.perf_counter() - t0
    say(f"Table 2 design: lift {ours['lift_g']:.4f} gf, power {ours['power_w']:.5f} W, Re {ours['reynolds']:.1f} "
        f"({timings['table2']:.1f} s)")

    # --- histories ---------------------------------------------------------------------------
    t0 = time.perf_counter()
    ev = problem.evaluator
    with torch.no_grad():
        hist = ev.histories(x_star, n_time=settings["history_points"])
        t_over_T = np.linspace(0.0, 1.0, settings["history_points"] + 1)
        tau = torch.as_tensor(2.0 * math.pi * t_over_T, dtype=torch.float64)
        aoa = torch.rad2deg(ev.angle_of_attack(x_star, torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64), tau))[0]
    aoa_series = {"root": aoa[0].numpy(), "mid-span": aoa[1].numpy(), "tip": aoa[2].numpy()}
    timings["histories"] = time.perf_counter() - t0

    # --- sensitivity and contour maps --------------------------------------------------------------
    t0 = time.perf_counter()
    sweeps, sens = sensitivity(problem, design, settings["sensitivity_points"])
    timings["sensitivity"] = time.perf_counter() - t0
    say(f"sensitivity study: {len(sweeps)} designs ({timings['sensitivity']:.1f} s)")
    t0 = time.perf_counter()
    maps = pitch_maps(problem, design, settings["contour_points"])
    timings["contours"] = time.perf_counter() - t0
    say(f"pitch-amplitude maps: {settings['contour_points'] ** 2} designs ({timings['contours']:.1f} s)")

    # --- best design ------------------------------------------------------------------------------------
    t0 = time.perf_counter()
    search_problem = HoverProblem(resolution=QUICK_RESOLUTION)
    polish = None if resolution == QUICK_RESOLUTION else problem
    if best_design is None and not (data_dir / "reference_optimum.json").is_file():
        say("best design: no wingbo/data/reference_optimum.json; running the built-in search")
    best = resolve_best_design(best_design, data_dir, search_problem, polish, settings, say)
    best_out = scalar_outputs(problem, best.design)
    timings["best_design"] = time.perf_counter() - t0
    say(f"best design ({best.source}): P* {best_out['p_star_w_per_g']:.6g} W/g vs Table 2 "
        f"{ours['p_star_w_per_g']:.6g} W/g ({timings['best_design']:.1f} s)")

    # --- figures ----------------------------------------------------------------------------------------------
    t0 = time.perf_counter()
    files: dict[str, Path] = {}
    means = {k: ours[k] for k in ("lift_g", "power_aero_w", "power_inertial_w", "power_w")}
    weight_half = problem.mass_g / 2.0
    figs = {
        "figure8": plots.plot_figure8(hist, problem.constants.gravity, aoa_series, t_over_T, means),
        "figure9": plots.plot_figure9(hist, problem.constants.gravity, means),
        "figure10": plots.plot_sensitivity(sweeps, lift_threshold_pct=100.0 * (weight_half / ours["lift_g"] - 1.0)),
        "figure11": plots.plot_pitch_contours(maps["theta_root_deg"], maps["theta_tip_deg"], maps["lift_g"],
                                              maps["power_w"], lift_target_g=weight_half,
                                              marker=(design[5], design[6])),
    }
    for name, fig in figs.items():
        for path in plots.save_figure(fig, out / name, formats, dpi=dpi):
            files[path.name] = path
    timings["figures"] = time.perf_counter() - t0
    say(f"figures written ({timings['figures']:.1f} s)")

    # --- values, tables, report -----------------------------------------------------------------------------------
    total = time.perf_counter() - t_start
    timings["total_before_writing"] = total
    best_change = 100.0 * (best_out["p_star_w_per_g"] / ours["p_star_w_per_g"] - 1.0)
    best_block = {
        "source": best.source, "description": best.description, "design": dict(zip(COLUMNS, best.design)),
        "stored_p_star_w_per_g": best.stored_p_star, "outputs": best_out, "search_seconds": best.seconds,
        "p_star_change_vs_table2_pct": best_change, "details": best.details,
        "in_box": bool(TABLE1_SPACE.in_bounds(torch.tensor(best.design, dtype=torch.float64))),
        "at_bounds": _at_bounds(best.design),
    }
    values = jsonable({
        "meta": {
            "wingbo_version": __version__, "torch_version": torch.__version__, "python": platform.python_version(),
            "created": utc_now_iso(),
            "quick": bool(quick), "resolution": vars(resolution).copy(), "settings": settings,
            "constants": vars(problem.constants).copy(), "mass_g": problem.mass_g, "re_max": problem.re_max,
            "units": {"force": "gf (gram-force, 1e-3 kg x g), one wing", "power": "W, one wing",
                      "angle": "deg", "time": "t/T"},
            "timings_s": timings,
        },
        "table2_design": dict(zip(COLUMNS, design)),
        "table": table.to_dict(orient="records"),
        "table2_outputs": ours,
        "model_check": check.to_dict(orient="records"),
        "best_design": best_block,
        "sensitivity": {"range": list(SENSITIVITY_RANGE), "summary": sens.to_dict(orient="records"),
                        "sweeps": sweeps.to_dict(orient="list")},
        "contours": {k: v for k, v in maps.items()},
        "rotation_definition": "one pronation or supination phase (from a stroke reversal until |G| = 0.95), "
                               "as a fraction of a half cycle (docs/model.md §3)",
    })
    report = report_markdown(values, table, check, sens, best_block, maps, settings, resolution, formats, total)
    (out / "report.md").write_text(report)
    files["report.md"] = out / "report.md"
    (out / "values.json").write_text(json.dumps(values, indent=1, allow_nan=False))
    files["values.json"] = out / "values.json"
    table.to_csv(out / "values.csv", index=False, quoting=csv.QUOTE_MINIMAL)
    files["values.csv"] = out / "values.csv"
    sens.to_csv(out / "sensitivity.csv", index=False)
    files["sensitivity.csv"] = out / "sensitivity.csv"
    sweeps.to_csv(out / "sensitivity_sweeps.csv", index=False)
    files["sensitivity_sweeps.csv"] = out / "sensitivity_sweeps.csv"
    seconds = time.perf_counter() - t_start
    timings["total"] = seconds
    return ReproductionResult(out, files, table, sens, sweeps, best, values, seconds, timings)


def _at_bounds(design: Sequence[float]) -> list[str]:
    out = []
    for p, v in zip(TABLE1_SPACE.parameters, design):
        tol = 1e-6 * p.span
        if abs(v - p.lower) <= tol:
            out.append(f"{p.column} at its lower bound {p.lower:g}")
        elif abs(v - p.upper) <= tol:
            out.append(f"{p.column} at its upper bound {p.upper:g}")
    return out


