"""What the reproduction uses: its resolutions and sizes, the paper's reported values and the
model's reference optimum (both read from ``wingbo/data/``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


from wingbo.space import COLUMNS

from wingbo._util.data import DATA_DIR
from wingbo.physics import Resolution

__all__ = ["load_paper_values", "load_reference_optimum", "REPORT_RESOLUTION", "QUICK_RESOLUTION", "FIGURES", "SENSITIVITY_RANGE", "DEFAULT_SIZES", "QUICK_SIZES", "SYMBOLS"]


REPORT_RESOLUTION = Resolution(n_span=12, n_time=40, n_fine=32)
"""Default resolution of the reproduction: ~1e-7 relative to ``Resolution.converged()`` at
the Table 2 design and at the model's optimum (lift and power)."""

QUICK_RESOLUTION = Resolution()
"""The fast default scheme (<= 0.1 % over the Table 1 box), used by ``quick=True``."""

FIGURES = ("figure8", "figure9", "figure10", "figure11")
"""Figure file stems written by ``reproduce``."""

SENSITIVITY_RANGE = (0.8, 1.2)

DEFAULT_SIZES = {"sensitivity_points": 41, "contour_points": 46, "history_points": 400,
             "search_sobol": 512, "search_starts": 4}
QUICK_SIZES = {"sensitivity_points": 5, "contour_points": 7, "history_points": 64,
          "search_sobol": 64, "search_starts": 1}

SYMBOLS = {  # report symbols of the design columns
    "r0_mm": "r0", "L_mm": "L", "C_R_mm": "C_R", "f_hz": "f", "phi_m_deg": "phi_m",
    "theta_root_deg": "theta_rm,r", "theta_tip_deg": "theta_rm,t", "c_theta": "C_theta",
}


def load_paper_values(data_dir: str | Path | None = None) -> dict[str, Any]:
    """``wingbo/data/paper_values.json``: the paper's reported values, typed once from the
    specification (docs/model.md §1, §7, §10)."""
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
    from wingbo._util.jsonio import loads_strict

    raw = loads_strict(Path(path).read_text())
    design = _find_design(raw)
    if design is None:
        raise ValueError(f"{path}: no design found (expected a dict with the columns {list(COLUMNS)} "
                         "or a list of 8 numbers under 'design')")
    return design, _find_p_star(raw), raw


