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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd
import torch

from wingbo import __version__
from wingbo._util.data import DATA_DIR
from wingbo.physics import Resolution
from wingbo.problems.hover import HoverProblem
from wingbo._util.provenance import utc_now_iso
from wingbo.space import COLUMNS, PAPER_OPTIMUM, TABLE1_SPACE

__all__ = [
    "reproduce", "ReproductionResult", "BestDesign", "REPORT_RESOLUTION", "QUICK_RESOLUTION",
    "DATA_DIR", "rotation_fraction", "load_paper_values", "load_reference_optimum",
    "parse_markdown_table", "FIGURES",
]


REPORT_RESOLUTION = Resolution(n_span=12, n_time=40, n_fine=32)
"""Default resolution of the reproduction: ~1e-7 relative to ``Resolution.converged()`` at
the Table 2 design and at the model's optimum (lift and power)."""

QUICK_RESOLUTION = Resolution()
"""The fast default scheme (<= 0.1 % over the Table 1 box), used by ``quick=True``."""

FIGURES = ("figure8", "figure9", "figure10", "figure11")
"""Figure file stems written by ``reproduce``."""

SENSITIVITY_RANGE = (0.8, 1.2)

_DEFAULTS = {"sensitivity_points": 41, "contour_points": 46, "history_points": 400,
             "search_sobol": 512, "search_starts": 4}
_QUICK = {"sensitivity_points": 5, "contour_points": 7, "history_points": 64,
          "search_sobol": 64, "search_starts": 1}

_SYMBOL = {  # report symbols of the design columns
    "r0_mm": "r0", "L_mm": "L", "C_R_mm": "C_R", "f_hz": "f", "phi_m_deg": "phi_m",
    "theta_root_deg": "theta_rm,r", "theta_tip_deg": "theta_rm,t", "c_theta": "C_theta",
}


# ---------------------------------------------------------------------------------------- small helpers
def rotation_fraction(c_theta: float, level: float = 0.95) -> float:
    """Duration of one pitch-rotation phase (pronation or supination) as a fraction of a
    half cycle: the time from a stroke reversal until |G| reaches ``level``, spec §3,

        arcsin( artanh(level tanh C) / C ) / pi,   G = tanh(C sin wt) / tanh C.

    (A half cycle holds one pronation and one supination, so |G| < level for twice this
    fraction of it.) C -> 0 gives arcsin(level) / pi."""
    c = max(float(c_theta), 1e-8)
    s = math.atanh(level * math.tanh(c)) / c
    return math.asin(min(1.0, s)) / math.pi


def load_paper_values(data_dir: str | Path | None = None) -> dict[str, Any]:
    """``wingbo/data/paper_values.json`` (the paper's reported values, typed once from the spec)."""
    path = Path(data_dir or DATA_DIR) / "paper_values.json"
    if not path.is_file():
        raise FileNotFoundError(f"paper values not found at {path} (run from a source checkout of wingbo, "
                                "or pass data_dir=...)")
    return json.loads(path.read_text())


def _find_design(obj: Any) -> list[float] | None:
    """The first design in display units inside a JSON object: a dict with every display
    column, or a list of 8 numbers under a key naming a design."""
    if isinstance(obj, dict):
        if all(c in obj for c in COLUMNS) and all(isinstance(obj[c], (int, float)) for c in COLUMNS):
            return [float(obj[c]) for c in COLUMNS]
        for key in ("design", "design_display", "x_display", "display", "x", "values"):
            v = obj.get(key)
            if isinstance(v, list) and len(v) == len(COLUMNS) and all(isinstance(a, (int, float)) for a in v):
                return [float(a) for a in v]
        for v in obj.values():
            found = _find_design(v) if isinstance(v, (dict, list)) else None
            if found is not None:
                return found
    elif isinstance(obj, list) and len(obj) == len(COLUMNS) and all(isinstance(a, (int, float)) for a in obj):
        return [float(a) for a in obj]
    return None


def _find_p_star(obj: Any) -> float | None:
    if isinstance(obj, dict):
        for key in ("p_star_w_per_g", "p_star", "objective"):
            if isinstance(obj.get(key), (int, float)):
                return float(obj[key])
        for v in obj.values():
            if isinstance(v, dict):
                found = _find_p_star(v)
                if found is not None:
                    return found
    return None


def load_reference_optimum(path: str | Path) -> tuple[list[float], float | None, dict[str, Any]]:
    """(design in display units, stored P* [W/g] or None, the raw JSON) from a reference
    optimum file. Accepted layouts: ``{"design": {"r0_mm": ..., ...}, "p_star_w_per_g": ...}``,
    ``{"design": [8 numbers], ...}``, or any nesting holding such a design."""
    raw = json.loads(Path(path).read_text())
    design = _find_design(raw)
    if design is None:
        raise ValueError(f"{path}: no design found (expected a dict with the columns {list(COLUMNS)} "
                         "or a list of 8 numbers under 'design')")
    return design, _find_p_star(raw), raw


def parse_markdown_table(text: str, header_startswith: str) -> list[dict[str, str]]:
    """Rows of the first Markdown table whose header line starts with
    ``| header_startswith`` (cells stripped), as ``{header: cell}`` dicts."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("| " + header_startswith):
            header = [c.strip() for c in line.strip().strip("|").split("|")]
            rows = []
            for row in lines[i + 2:]:
                if not row.startswith("|"):
                    break
                cells = [c.strip() for c in row.strip().strip("|").split("|")]
                rows.append(dict(zip(header, cells)))
            return rows
    raise ValueError(f"no Markdown table with a header starting {header_startswith!r}")


def _fmt(v: float | None, sig: int = 6) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.{sig}g}"


def _pct(v: float | None, digits: int = 2) -> str:
    if v is None or not math.isfinite(v):
        return "—"
    return f"{v:+.{digits}f} %"


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, Path):
        return str(obj)
    return obj


# ---------------------------------------------------------------------------------------- results
@dataclass(frozen=True)
class BestDesign:
    """The best design the optimisers found, and where it came from.

    design: 8 values in display units; source: ``"reference_optimum.json"``,
    ``"built-in search"`` or ``"given"``; description: one sentence for the report;
    stored_p_star: P* stored with it (reference file), if any; seconds: search time;
    details: JSON-serialisable extras (search settings, per-start results).
    """

    design: tuple[float, ...]
    source: str
    description: str
    stored_p_star: float | None = None
    seconds: float = 0.0
    details: dict[str, Any] = field(default_factory=dict)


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


# ---------------------------------------------------------------------------------------- search
def _best_feasible_from(problem: HoverProblem, u0: np.ndarray, maxiter: int = 200,
                        max_evals: int = 400) -> tuple[np.ndarray | None, float, int]:
    """SLSQP from ``u0`` (``wingbo.optim.slsqp.direct_chain``): (best feasible u or None, its
    P* (inf if none), evaluations)."""
    from wingbo.optim.slsqp import direct_chain

    res = direct_chain(problem, u0, maxiter=maxiter, max_evals=max_evals)
    return (res.x, res.objective, res.evaluations) if res.feasible else (None, math.inf, res.evaluations)


def search_best_design(problem: HoverProblem, polish_problem: HoverProblem | None = None, n_sobol: int = 512,
                       n_starts: int = 4, seed: int = 0, maxiter: int = 200,
                       progress: Callable[[str], None] | None = None) -> BestDesign:
    """Quick built-in search for the model's constrained optimum.

    SLSQP (the evaluator's autograd gradients) from the Table 2 design and from ``n_starts``
    starts picked from a ``n_sobol``-point Sobol scan (``wingbo.optim.slsqp.
    multistart_slsqp``), all on ``problem``; the winner is re-polished on
    ``polish_problem`` (the report's resolution) so that it is feasible there. ``maxiter``:
    SLSQP iterations per start.
    """
    from wingbo.optim.slsqp import multistart_slsqp

    say = progress or (lambda s: None)
    t0 = time.perf_counter()
    space = problem.space
    u_paper = space.to_unit(torch.tensor(PAPER_OPTIMUM, dtype=torch.float64)).clamp(0, 1).numpy()
    candidates: list[tuple[float, np.ndarray, str]] = []
    u, f, n_paper = _best_feasible_from(problem, u_paper, maxiter=maxiter)
    if u is not None:
        candidates.append((f, u, "SLSQP from the Table 2 design"))
    say(f"  SLSQP from the Table 2 design: P* = {f:.6g} W/g ({n_paper} evaluations)")
    n_multi = 0
    if n_starts > 0:
        try:
            x, fm, _, runs, n_multi = multistart_slsqp(problem, n_sobol=n_sobol, n_starts=n_starts, seed=seed,
                                                       maxiter=maxiter, max_evals=400)
            candidates.append((fm, np.asarray(x), f"multi-start SLSQP ({n_starts} starts from {n_sobol} Sobol points)"))
            say(f"  multi-start SLSQP: P* = {fm:.6g} W/g ({n_multi} evaluations)")
        except RuntimeError as exc:  # no start reached a feasible point
            say(f"  multi-start SLSQP: {exc}")
    if not candidates:
        raise RuntimeError("the built-in search found no feasible design")
    f_best, u_best, how = min(candidates, key=lambda c: c[0])
    n_polish = 0
    if polish_problem is not None:
        up, fp, n_polish = _best_feasible_from(polish_problem, u_best, maxiter=40, max_evals=60)
        if up is not None:
            u_best, f_best = up, fp
        say(f"  polished at the report resolution: P* = {f_best:.6g} W/g ({n_polish} evaluations)")
    x = space.from_unit(torch.as_tensor(u_best)).tolist()
    seconds = time.perf_counter() - t0
    details = {"winner": how, "evaluations": {"from_table2": n_paper, "multistart": n_multi, "polish": n_polish},
               "n_sobol": n_sobol, "n_starts": n_starts, "seed": seed, "search_resolution": vars(problem.evaluator.resolution).copy()}
    polished = ", polished at the report resolution" if polish_problem is not None else ""
    desc = (f"built-in search (no wingbo/data/reference_optimum.json): SLSQP with autograd gradients from the Table 2 "
            f"design and {n_starts} Sobol start(s), best = {how}{polished}; "
            f"{n_paper + n_multi + n_polish} evaluations, {seconds:.1f} s. A short search: the model's true "
            "optimum may be (slightly) better.")
    return BestDesign(tuple(float(v) for v in x), "built-in search", desc, None, seconds, details)


def _resolve_best(best_design, data_dir: Path, problem: HoverProblem, polish: HoverProblem | None,
                  settings: dict[str, int], progress) -> BestDesign:
    if best_design is None:
        ref = data_dir / "reference_optimum.json"
        if ref.is_file():
            try:
                x, p, raw = load_reference_optimum(ref)
                return BestDesign(tuple(x), "reference_optimum.json",
                                  f"the model's constrained optimum from {ref.name} (written by the reference "
                                  "optimiser run), re-evaluated here", p, 0.0,
                                  {"file": str(ref), "keys": sorted(raw) if isinstance(raw, dict) else []})
            except (ValueError, json.JSONDecodeError) as exc:
                warnings.warn(f"ignoring {ref}: {exc}; running the built-in search instead")
        return search_best_design(problem, polish, settings["search_sobol"], settings["search_starts"],
                                  progress=progress)
    if isinstance(best_design, BestDesign):
        return best_design
    if isinstance(best_design, (str, Path)):
        x, p, raw = load_reference_optimum(best_design)
        return BestDesign(tuple(x), "given", f"the design in {Path(best_design).name}", p)
    values = torch.as_tensor(best_design, dtype=torch.float64).reshape(-1).tolist()
    if len(values) != len(COLUMNS):
        raise ValueError(f"best_design needs {len(COLUMNS)} values ({', '.join(COLUMNS)}), got {len(values)}")
    return BestDesign(tuple(values), "given", "a design given by the caller")


# ---------------------------------------------------------------------------------------- computation
def _outputs(problem: HoverProblem, x: torch.Tensor) -> dict[str, np.ndarray]:
    with torch.no_grad():
        return problem.output_columns(problem.evaluate_designs(x))


def _scalar_outputs(problem: HoverProblem, design: Sequence[float]) -> dict[str, float]:
    cols = _outputs(problem, torch.tensor([list(design)], dtype=torch.float64))
    out = {k: (v[0].item() if hasattr(v[0], "item") else v[0]) for k, v in cols.items()}
    out["aero_over_inertial_power"] = out["power_aero_w"] / out["power_inertial_w"] if out["power_inertial_w"] else math.nan
    out["twist_deg"] = float(design[6] - design[5])
    out["rotation_fraction_of_half_cycle"] = rotation_fraction(design[7])
    out["p_star_w_per_g"] = float(out["p_star_w_per_g"])
    return out


def _sensitivity(problem: HoverProblem, base: Sequence[float], n: int) -> tuple[pd.DataFrame, pd.DataFrame]:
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
            "variable": p.column, "symbol": _SYMBOL[p.column], "unit": p.unit or "-", "optimum": float(base[j]),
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


def _contours(problem: HoverProblem, base: Sequence[float], n: int) -> dict[str, Any]:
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


def _main_table(paper: dict[str, Any], ours: dict[str, float], mass_g: float) -> pd.DataFrame:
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


def _model_check(paper: dict[str, Any], ours: dict[str, float], rho_s: float) -> pd.DataFrame:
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


# ---------------------------------------------------------------------------------------- main entry
def reproduce(out_dir: str | Path, resolution: Resolution | None = None, sensitivity_points: int | None = None,
              contour_points: int | None = None, best_design=None, quick: bool = False,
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
    settings = dict(_QUICK if quick else _DEFAULTS)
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
    ours = _scalar_outputs(problem, design)
    table = _main_table(paper, ours, problem.mass_g)
    check = _model_check(paper, ours, problem.constants.wing_areal_density)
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
    sweeps, sens = _sensitivity(problem, design, settings["sensitivity_points"])
    timings["sensitivity"] = time.perf_counter() - t0
    say(f"sensitivity study: {len(sweeps)} designs ({timings['sensitivity']:.1f} s)")
    t0 = time.perf_counter()
    maps = _contours(problem, design, settings["contour_points"])
    timings["contours"] = time.perf_counter() - t0
    say(f"pitch-amplitude maps: {settings['contour_points'] ** 2} designs ({timings['contours']:.1f} s)")

    # --- best design ------------------------------------------------------------------------------------
    t0 = time.perf_counter()
    search_problem = HoverProblem(resolution=QUICK_RESOLUTION)
    polish = None if resolution == QUICK_RESOLUTION else problem
    if best_design is None and not (data_dir / "reference_optimum.json").is_file():
        say("best design: no wingbo/data/reference_optimum.json; running the built-in search")
    best = _resolve_best(best_design, data_dir, search_problem, polish, settings, say)
    best_out = _scalar_outputs(problem, best.design)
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
    values = _jsonable({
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
                               "as a fraction of a half cycle (spec §3)",
    })
    report = _report(values, table, check, sens, best_block, maps, settings, resolution, formats, total)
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


# ---------------------------------------------------------------------------------------- report
def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]], align: Sequence[str] | None = None) -> str:
    align = align or ["l"] + ["r"] * (len(header) - 1)
    sep = ["---:" if a == "r" else ":---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(sep) + " |"]
    lines += ["| " + " | ".join(str(c).replace("|", "/") for c in r) + " |" for r in rows]
    return "\n".join(lines)


_WINGBO_DIGITS = {"lift_g": 6, "slack_lift": 4, "power_w": 5, "power_aero_w": 5, "power_inertial_w": 5,
                  "aero_over_inertial_power": 4, "p_star_w_per_g": 5, "reynolds": 6, "aspect_ratio": 5,
                  "twist_deg": 4, "rotation_fraction_of_half_cycle": 4}


def _paper_cell(row: pd.Series) -> str:
    v = float(row["paper"])
    text = f"{v:.3g}" if row["paper_note"] else _fmt(v, 6)
    if row["paper_note"]:
        return f"{text} (implied)"
    return ("≈ " if row["paper_approx"] else "") + text


def _report(values: dict, table: pd.DataFrame, check: pd.DataFrame, sens: pd.DataFrame, best: dict, maps: dict,
            settings: dict, resolution: Resolution, formats: Sequence[str], total: float) -> str:
    meta = values["meta"]
    ours = values["table2_outputs"]
    design = values["table2_design"]
    res = resolution
    L: list[str] = []
    add = L.append
    add("# Paper reproduction: Dong, Song, Yang & Xue (2023), twistable hovering flapping wing")
    add("")
    add(f"Generated by `wingbo reproduce` (wingbo {meta['wingbo_version']}, torch {meta['torch_version']}, "
        f"Python {meta['python']}) on {meta['created']}{' in **quick mode** (coarse settings)' if meta['quick'] else ''}. "
        f"Compute and figures took {total:.1f} s. Every number below except the *paper* column is computed by the "
        "code; the paper's values are read from `wingbo/data/paper_values.json`.")
    add("")
    add(f"Model settings: UBET evaluator, `{res.scheme}` quadrature, {res.n_span} span x {res.n_time} time nodes "
        f"(fine grid {res.n_fine}); rho = {meta['constants']['air_density']:g} kg/m^3, "
        f"mu = {meta['constants']['viscosity']:g} Pa s, rho_S = {meta['constants']['wing_areal_density']:g} kg/m^2, "
        f"g = {meta['constants']['gravity']:g} m/s^2, m = {meta['mass_g']:g} g, Re_max = {meta['re_max']:g}. "
        "Forces are per wing in gram-force (gf = 1e-3 kg x g), powers per wing in W.")
    add("")
    add("## 1. Table 2 design: the paper's values and ours")
    add("")
    add("Design (Table 2): " + ", ".join(f"{_SYMBOL[c]} = {v:g}{_unit(c)}" for c, v in design.items()) + ".")
    add("")
    rows = []
    for _, r in table.iterrows():
        rows.append([r["quantity"] + (f" [{r['unit']}]" if r["unit"] != "-" else ""), _paper_cell(r),
                     _fmt(r["wingbo"], _WINGBO_DIGITS.get(r["key"], 6)),
                     f"{r['difference']:+.3g}" + (f" ({r['relative_difference_pct']:+.2f} %)"
                                                   if math.isfinite(r["relative_difference_pct"]) else "")])
    add(_md_table(["quantity", "paper", "wingbo (this model)", "difference"], rows))
    add("")
    add("Notes. '≈' marks values the paper gives approximately. The aerodynamic and inertial parts are not "
        "printed in the paper; the 'implied' values follow from its P_m and its ratio P_m,a/P_m,i. "
        "Rotation duration = one pronation or supination phase (from a stroke reversal until |G| = 0.95, "
        "G = tanh(C_theta sin 2 pi f t)/tanh C_theta) as a fraction of a half cycle, "
        "arcsin(artanh(0.95 tanh C_theta)/C_theta)/pi; twist = theta_rm,t - theta_rm,r. "
        f"The two wings lift {2 * ours['lift_g']:.3f} gf against a weight of {meta['mass_g']:g} gf "
        f"(margin {100 * ours['slack_lift']:+.2f} %) at Re = {ours['reynolds']:.0f} "
        f"(limit {meta['re_max']:g}, margin {100 * ours['slack_re']:+.2f} %): "
        f"the design is {'feasible' if ours['feasible'] else 'INFEASIBLE'} under this model.")
    add("")
    lift_row = table.set_index("key").loc["lift_g"]
    ratio_row = table.set_index("key").loc["aero_over_inertial_power"]
    add(f"Where the model and the paper disagree: the vertical force is {lift_row['relative_difference_pct']:+.2f} % "
        "off the paper's value, a consequence of the air properties the paper does not state (the spec's choice "
        f"rho = {meta['constants']['air_density']:g} kg/m^3 reproduces Re and lift together, spec A14). "
        "The aerodynamic/inertial split is "
        f"{ratio_row['relative_difference_pct']:+.1f} % off: rho_S is calibrated to the paper's total power "
        f"({table.set_index('key').loc['power_w', 'paper']:g} W), and the paper's two power targets (total and "
        "ratio) cannot both be met by this model (spec §9).")
    add("")
    if len(check):
        add("### Check against the model's own reference values")
        add("")
        add("The specification's converged reference values at the Table 2 design (two independent "
            "implementations, midpoint rules 3200 x 1600; read from `wingbo/data/paper_values.json`, "
            "`model_reference_at_table2_design`). They are not the paper's numbers; they show that the "
            "differences above are the model's, not this implementation's.")
        add("")
        rows = [[r["quantity"] + (f" [{r['unit']}]" if r["unit"] != "-" else ""), _fmt(r["reference"], 7),
                 _fmt(r["wingbo"], 7), f"{r['relative_difference_pct']:+.4f} %"] for _, r in check.iterrows()]
        add(_md_table(["model quantity", "spec reference", "wingbo (this run)", "rel. difference"], rows))
        add(f"\nLargest deviation: {check['relative_difference_pct'].abs().max():.2e} %.")
        add("")

    add("## 2. The best design our optimisers find")
    add("")
    add(f"Source: {best['description']}")
    add("")
    bo = best["outputs"]
    rows = []
    for p in TABLE1_SPACE.parameters:
        rows.append([f"{_SYMBOL[p.column]} [{p.unit or '-'}]", _fmt(design[p.column], 6),
                     _fmt(best["design"][p.column], 6), f"[{p.lower:g}, {p.upper:g}]"])
    add(_md_table(["variable", "Table 2 (paper)", "best found", "Table 1 box"], rows))
    add("")
    rows = []
    for key, label, digits in (("p_star_w_per_g", "P* [W/g]", 6), ("power_w", "P_m [W]", 5),
                               ("power_aero_w", "P_m,a [W]", 5), ("power_inertial_w", "P_m,i [W]", 5),
                               ("lift_g", "vertical force [gf]", 6), ("slack_lift", "lift margin 2F/(mg) - 1", 3),
                               ("reynolds", "Re", 6), ("slack_re", "Re margin 1 - Re/Re_max", 3),
                               ("aspect_ratio", "AR", 4), ("twist_deg", "twist [deg]", 4),
                               ("rotation_fraction_of_half_cycle", "rotation duration / half cycle", 4)):
        a, b = float(ours[key]), float(bo[key])
        rel = 100.0 * (b / a - 1.0) if a and key not in ("slack_lift", "slack_re") else math.nan
        rows.append([label, _fmt(a, digits), _fmt(b, digits),
                     f"{b - a:+.3g}" + (f" ({rel:+.2f} %)" if math.isfinite(rel) else "")])
    rows.append(["feasible", str(bool(ours["feasible"])).lower(), str(bool(bo["feasible"])).lower(), ""])
    add(_md_table(["quantity (this model)", "Table 2 design", "best found", "difference"], rows))
    add("")
    change = best["p_star_change_vs_table2_pct"]
    word = "less" if change < 0 else "more"
    add(f"Under the same model and resolution the best design found needs **{abs(change):.1f} % {word} power** "
        f"(P* = {bo['p_star_w_per_g']:.5f} W/g) than the paper's Table 2 design (P* = {ours['p_star_w_per_g']:.5f} W/g)"
        f"{_feasibility_words(bo)}. "
        + (f"It lies on the box boundary: {', '.join(best['at_bounds'])}. " if best["at_bounds"] else "")
        + (f"Its stored P* was {best['stored_p_star_w_per_g']:.7g} W/g "
           f"({100 * (bo['p_star_w_per_g'] / best['stored_p_star_w_per_g'] - 1):+.2e} % from this re-evaluation). "
           if best.get("stored_p_star_w_per_g") else "")
        + ("The paper's design is therefore not the optimum of the paper's own problem under this model."
           if change < 0 else "The paper's design is the better of the two under this model."))
    add("")

    add("## 3. Figure 8: kinematics, forces and powers at the Table 2 design")
    add("")
    add(_img("figure8", formats))
    add("")
    add("(b) Flapping angle phi = phi_m cos(2 pi f t) and the rotation angle theta_r = 90 deg + theta_rm G(t) "
        "at the root and the tip (t = 0 is a stroke reversal, phi = +phi_m). (c) Vertical force of one wing and "
        "its translational, rotational, added-mass and wing-inertia parts; dashed: cycle mean "
        f"({ours['lift_g']:.2f} gf). (d) Flapping-axis power of each part (signed, before the positive part). "
        "(e) Pitching-axis power of each part. (f) Aerodynamic (sum of the positive parts of the T, R and A "
        "components of both axes), inertial and total positive-part mechanical power; horizontal lines: cycle "
        f"means {ours['power_aero_w']:.3f} W, {ours['power_inertial_w']:.3f} W and {ours['power_w']:.3f} W. "
        "(g) Geometric angle of attack 90 deg - theta_rm(r)|G| at the root, mid-span and tip (not in the paper).")
    add("")
    add("## 4. Figure 9: force histories")
    add("")
    add(_img("figure9", formats))
    add("")
    add("Vertical (a) and horizontal (b) force of one wing over one period: total, aerodynamic "
        "(translational + rotational + added mass) and wing inertia. The horizontal force is the in-stroke "
        "(eta) component; it reverses every half stroke and has zero mean.")
    add("")
    add("## 5. Figure 10: sensitivity study")
    add("")
    add(_img("figure10", formats))
    add("")
    add(f"Each variable swept over {SENSITIVITY_RANGE[0]:g}x to {SENSITIVITY_RANGE[1]:g}x of its Table 2 value "
        f"({settings['sensitivity_points']} points), the others fixed; changes of the cycle-mean vertical force "
        "and mechanical power of one wing relative to the Table 2 design. Dashed line in (a): the change at "
        "which the two wings just carry the weight. Variables may leave the Table 1 box (the model is "
        "evaluated anyway); angles above 90 deg are not physical, so those sweeps stop at 90 deg.")
    add("")
    rows = []
    for _, r in sens.iterrows():
        rows.append([r["symbol"] + (f" [{r['unit']}]" if r["unit"] != "-" else ""), _fmt(r["optimum"], 5),
                     _pct(r["lift_change_pct_0.8"]), _pct(r["lift_change_pct_1.2"]),
                     _pct(r["power_change_pct_0.8"]), _pct(r["power_change_pct_1.2"]), r["note"] or ""])
    add(_md_table(["variable", "Table 2 value", "dF at 0.8x", "dF at 1.2x", "dP at 0.8x", "dP at 1.2x", "note"],
                  rows, ["l", "r", "r", "r", "r", "r", "l"]))
    add("")
    add("dF: change of the mean vertical force; dP: change of the mean mechanical power (one wing).")
    add("")
    add("## 6. Figure 11: root and tip pitch amplitudes")
    add("")
    add(_img("figure11", formats))
    add("")
    n = settings["contour_points"]
    step = 90.0 / (n - 1)
    txt = (f"Mean vertical force (a) and mechanical power (b) of one wing over theta_rm,r and theta_rm,t in "
           f"[0, 90] deg ({n} x {n} grid, {step:.3g} deg steps), the other variables at the Table 2 design. "
           f"Dashed cyan: one wing carries half the weight ({meta['mass_g'] / 2:g} gf); star: the Table 2 design.")
    ml = maps["max_lift"]
    txt += (f" The largest force on the grid is {ml['lift_g']:.2f} gf at ({ml['theta_root_deg']:.3g}, "
            f"{ml['theta_tip_deg']:.3g}) deg.")
    mp = maps.get("min_power_with_lift")
    if mp:
        txt += (f" The least power on the grid with enough lift is {mp['power_w']:.4f} W at "
                f"({mp['theta_root_deg']:.3g}, {mp['theta_tip_deg']:.3g}) deg "
                f"(Table 2: {ours['power_w']:.4f} W at ({design['theta_root_deg']:g}, {design['theta_tip_deg']:g}) deg, "
                f"so {100 * (mp['power_w'] / ours['power_w'] - 1):+.1f} % at that grid point).")
    add(txt)
    add("")
    add("## 7. Files and run settings")
    add("")
    t = meta["timings_s"]
    add(f"Stages [s]: Table 2 {t['table2']:.1f}, histories {t['histories']:.1f}, sensitivity {t['sensitivity']:.1f}, "
        f"maps {t['contours']:.1f}, best design {t['best_design']:.1f}, figures {t['figures']:.1f}. "
        f"Figures: {', '.join(f'{f}.{e}' for f in FIGURES for e in formats)}. Machine-readable numbers: "
        "`values.json` (everything), `values.csv` (the table of section 1), `sensitivity.csv`, "
        "`sensitivity_sweeps.csv`.")
    add("")
    return "\n".join(L)


def _feasibility_words(out: dict) -> str:
    if out["feasible"]:
        return ", and it is feasible"
    worst = min(float(out["slack_lift"]), float(out["slack_re"]))
    if worst > -1e-6:
        return (f", and it is feasible to within {-worst:.1e} (an active constraint, inside the accuracy of the "
                "quadrature)")
    return f", but it is NOT feasible under this model (worst slack {worst:+.2e})"


def _unit(col: str) -> str:
    p = TABLE1_SPACE.parameters[COLUMNS.index(col)]
    return f" {p.unit}" if p.unit else ""


def _img(name: str, formats: Sequence[str]) -> str:
    ext = "png" if "png" in formats else formats[0]
    alt = {"figure8": "Figure 8", "figure9": "Figure 9", "figure10": "Figure 10", "figure11": "Figure 11"}[name]
    return f"![{alt}]({name}.{ext})"
