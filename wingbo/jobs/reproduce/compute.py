"""The reproduction's computations: outputs at a design, the sensitivity study, the pitch maps,
the main table (paper vs model) and the model check."""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import pandas as pd
import torch

from wingbo.jobs.reproduce.config import SENSITIVITY_RANGE, SYMBOLS
from wingbo.problems.hover import HoverProblem
from wingbo.space import COLUMNS

__all__ = ["rotation_fraction", "scalar_outputs", "sensitivity", "pitch_maps", "main_table", "model_check"]


def rotation_fraction(c_theta: float, level: float = 0.95) -> float:
    """Duration of one pitch-rotation phase (pronation or supination) as a fraction of a
    half cycle: the time from a stroke reversal until |G| reaches ``level``, docs/model.md §3,

        arcsin( artanh(level tanh C) / C ) / pi,   G = tanh(C sin wt) / tanh C.

    (A half cycle holds one pronation and one supination, so |G| < level for twice this
    fraction of it.) C -> 0 gives arcsin(level) / pi."""
    c = max(float(c_theta), 1e-8)
    s = math.atanh(level * math.tanh(c)) / c
    return math.asin(min(1.0, s)) / math.pi


def _outputs(problem: HoverProblem, x: torch.Tensor) -> dict[str, np.ndarray]:
    with torch.no_grad():
        return problem.output_columns(problem.evaluate_designs(x))


def scalar_outputs(problem: HoverProblem, design: Sequence[float]) -> dict[str, float]:
    cols = _outputs(problem, torch.tensor([list(design)], dtype=torch.float64))
    out = {k: (v[0].item() if hasattr(v[0], "item") else v[0]) for k, v in cols.items()}
    out["aero_over_inertial_power"] = out["power_aero_w"] / out["power_inertial_w"] if out["power_inertial_w"] else math.nan
    out["twist_deg"] = float(design[6] - design[5])
    out["rotation_fraction_of_half_cycle"] = rotation_fraction(design[7])
    out["p_star_w_per_g"] = float(out["p_star_w_per_g"])
    return out


def sensitivity(problem: HoverProblem, base: Sequence[float], n: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One-at-a-time sweeps over 0.8x .. 1.2x of each variable; angles stop at their
    physical limit (90 deg), where the limit itself is added as the last point."""
    lo, hi = SENSITIVITY_RANGE
    scales = np.linspace(lo, hi, n)
    rows: list[tuple[str, float, float]] = []  # (column, scale, value)
    for j, p in enumerate(problem.space.parameters):
        v0 = float(base[j])
        vals = [(s, s * v0) for s in scales if s * v0 <= p.phys_max + 1e-12]
        if hi * v0 > p.phys_max and v0 > 0:
            vals.append((p.phys_max / v0, p.phys_max))
        rows += [(p.column, s, v) for s, v in vals]
    x = torch.tensor([list(base)] * len(rows), dtype=torch.float64)
    for i, (col, _, v) in enumerate(rows):
        x[i, COLUMNS.index(col)] = v
    cols = _outputs(problem, torch.cat([torch.tensor([list(base)], dtype=torch.float64), x]))
    lift0, power0 = float(cols["lift_g"][0]), float(cols["power_w"][0])
    sweeps = pd.DataFrame({
        "variable": [r[0] for r in rows], "scale": [r[1] for r in rows], "value": [r[2] for r in rows],
        "lift_g": cols["lift_g"][1:], "power_w": cols["power_w"][1:],
        "p_star_w_per_g": cols["p_star_w_per_g"][1:], "feasible": cols["feasible"][1:],
    })
    sweeps["lift_change_pct"] = 100.0 * (sweeps["lift_g"] / lift0 - 1.0)
    sweeps["power_change_pct"] = 100.0 * (sweeps["power_w"] / power0 - 1.0)
    summary = []
    for j, p in enumerate(problem.space.parameters):
        d = sweeps[sweeps["variable"] == p.column]
        at = lambda s: d[np.isclose(d["scale"], s, rtol=0, atol=1e-9)]  # noqa: E731
        lo_row, hi_row = at(lo), at(hi)
        notes = []
        hi_val = hi * float(base[j])
        if hi_val > p.phys_max:
            end = d.iloc[-1]
            notes.append(f"{hi:g}x = {hi_val:.4g} {p.unit} > {p.phys_max:g} {p.unit} is not physical: the sweep stops "
                         f"at {p.phys_max:g} {p.unit} ({end['scale']:.4g}x), where the vertical force changes by "
                         f"{end['lift_change_pct']:+.2f} % and the power by {end['power_change_pct']:+.2f} %")
        elif hi_val > p.upper or lo * float(base[j]) < p.lower:
            v0 = float(base[j])
            where = []
            if hi_val > p.upper:
                where.append(f"above {p.upper / v0:.3g}x")
            if lo * v0 < p.lower:
                where.append(f"below {p.lower / v0:.3g}x")
            notes.append(f"{' and '.join(where)} outside the Table 1 box [{p.lower:g}, {p.upper:g}] {p.unit}".rstrip())
        summary.append({
            "variable": p.column, "symbol": SYMBOLS[p.column], "unit": p.unit or "-", "optimum": float(base[j]),
            "sweep_min": float(d["value"].min()), "sweep_max": float(d["value"].max()),
            "lift_change_pct_0.8": float(lo_row["lift_change_pct"].iloc[0]) if len(lo_row) else math.nan,
            "lift_change_pct_1.2": float(hi_row["lift_change_pct"].iloc[0]) if len(hi_row) else math.nan,
            "power_change_pct_0.8": float(lo_row["power_change_pct"].iloc[0]) if len(lo_row) else math.nan,
            "power_change_pct_1.2": float(hi_row["power_change_pct"].iloc[0]) if len(hi_row) else math.nan,
            "lift_change_pct_end": float(d["lift_change_pct"].iloc[-1]),
            "power_change_pct_end": float(d["power_change_pct"].iloc[-1]),
            "scale_end": float(d["scale"].iloc[-1]),
            "note": "; ".join(notes),
        })
    return sweeps, pd.DataFrame(summary)


def pitch_maps(problem: HoverProblem, base: Sequence[float], n: int) -> dict[str, Any]:
    grid = np.linspace(0.0, 90.0, n)
    tr, tt = np.meshgrid(grid, grid)  # rows: tip amplitude, columns: root amplitude
    x = torch.tensor([list(base)] * tr.size, dtype=torch.float64)
    x[:, COLUMNS.index("theta_root_deg")] = torch.as_tensor(tr.reshape(-1))
    x[:, COLUMNS.index("theta_tip_deg")] = torch.as_tensor(tt.reshape(-1))
    cols = _outputs(problem, x)
    lift = cols["lift_g"].reshape(tr.shape)
    power = cols["power_w"].reshape(tr.shape)
    feasible_lift = lift >= problem.mass_g / 2.0
    best = None
    if feasible_lift.any():
        k = np.argmin(np.where(feasible_lift, power, np.inf))
        i, j = np.unravel_index(k, tr.shape)
        best = {"theta_root_deg": float(tr[i, j]), "theta_tip_deg": float(tt[i, j]),
                "lift_g": float(lift[i, j]), "power_w": float(power[i, j])}
    k = np.argmax(lift)
    i, j = np.unravel_index(k, tr.shape)
    return {"theta_root_deg": grid, "theta_tip_deg": grid, "lift_g": lift, "power_w": power,
            "min_power_with_lift": best,
            "max_lift": {"theta_root_deg": float(tr[i, j]), "theta_tip_deg": float(tt[i, j]),
                         "lift_g": float(lift[i, j]), "power_w": float(power[i, j])}}


def main_table(paper: dict[str, Any], ours: dict[str, float], mass_g: float) -> pd.DataFrame:
    rep = paper["reported_at_table2_design"]
    val = lambda k: float(rep[k]["value"])  # noqa: E731
    p_total, ratio = val("power_w"), val("aero_over_inertial_power")
    implied = "implied by P_m and the aero/inertial ratio"
    rows = [
        ("lift_g", "Vertical force, one wing", "gf", val("lift_one_wing_g"), rep["lift_one_wing_g"]["approx"], ""),
        ("slack_lift", "Lift margin 2F/(mg) - 1", "-", 2.0 * val("lift_one_wing_g") / mass_g - 1.0, True,
         "implied by the paper's lift"),
        ("power_w", "Mechanical power P_m, one wing", "W", p_total, rep["power_w"]["approx"], ""),
        ("power_aero_w", "  aerodynamic part P_m,a", "W", p_total * ratio / (1.0 + ratio), True, implied),
        ("power_inertial_w", "  inertial part P_m,i", "W", p_total / (1.0 + ratio), True, implied),
        ("aero_over_inertial_power", "  ratio P_m,a / P_m,i", "-", ratio, rep["aero_over_inertial_power"]["approx"], ""),
        ("p_star_w_per_g", "Objective P* = P_m / m", "W/g", val("p_star_w_per_g"), rep["p_star_w_per_g"]["approx"], ""),
        ("reynolds", "Reynolds number Re", "-", val("reynolds"), rep["reynolds"]["approx"], ""),
        ("aspect_ratio", "Aspect ratio AR", "-", val("aspect_ratio"), rep["aspect_ratio"]["approx"], ""),
        ("twist_deg", "Twist theta_rm,t - theta_rm,r", "deg", val("twist_deg"), rep["twist_deg"]["approx"], ""),
        ("rotation_fraction_of_half_cycle", "Rotation duration / half cycle", "-",
         val("rotation_fraction_of_half_cycle"), rep["rotation_fraction_of_half_cycle"]["approx"], ""),
    ]
    out = []
    for key, label, unit, pv, approx, note in rows:
        wv = float(ours[key])
        out.append({"key": key, "quantity": label, "unit": unit, "paper": pv, "paper_approx": bool(approx),
                    "paper_note": note, "wingbo": wv, "difference": wv - pv,
                    "relative_difference_pct": 100.0 * (wv / pv - 1.0) if pv and key != "slack_lift" else math.nan})
    return pd.DataFrame(out)


def model_check(paper: dict[str, Any], ours: dict[str, float], rho_s: float) -> pd.DataFrame:
    ref = paper.get("model_reference_at_table2_design", {})
    keys = [("mean_chord_mm", "mean chord c_bar", "mm"), ("area_mm2", "area S", "mm^2"),
            ("r2_mm", "R2", "mm"), ("aspect_ratio", "AR", "-"), ("reynolds", "Re", "-"),
            ("lift_g", "vertical force", "gf"), ("lift_translational_g", "  translational", "gf"),
            ("lift_added_mass_g", "  added mass", "gf"),
            ("power_flap_trans_w", "flap power, translational (positive part)", "W"),
            ("power_flap_rot_w", "flap power, rotational", "W"), ("power_flap_added_w", "flap power, added mass", "W"),
            ("power_pitch_trans_w", "pitch power, translational", "W"),
            ("power_pitch_rot_w", "pitch power, rotational", "W"), ("power_pitch_added_w", "pitch power, added mass", "W"),
            ("power_aero_w", "aerodynamic power P_m,a", "W"), ("power_inertial_w", "inertial power P_m,i", "W"),
            ("power_w", "mechanical power P_m", "W"), ("p_star_w_per_g", "P*", "W/g"),
            ("slack_lift", "lift margin 2F/(mg) - 1", "-")]
    rows = []
    for key, label, unit in keys:
        if key in ref:
            rv, wv = float(ref[key]), float(ours[key])
            rows.append({"key": key, "quantity": label, "unit": unit, "reference": rv, "wingbo": wv,
                         "relative_difference_pct": 100.0 * (wv / rv - 1.0)})
    for key, label in (("power_flap_inertial_per_rho_s", "power_flap_inertial_w"),
                       ("power_pitch_inertial_per_rho_s", "power_pitch_inertial_w")):
        if key in ref:
            rv, wv = float(ref[key]) * rho_s, float(ours[label])
            rows.append({"key": label, "quantity": label.replace("power_", "").replace("_w", "").replace("_", " ")
                         .replace("flap", "flap power,").replace("pitch", "pitch power,"), "unit": "W",
                         "reference": rv, "wingbo": wv, "relative_difference_pct": 100.0 * (wv / rv - 1.0)})
    return pd.DataFrame(rows)


