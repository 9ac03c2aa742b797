"""The reference optimum of pressure-vessel with its declared steps (Ts, Th multiples of 1/16).

    python experiments/find_pv_grid_optimum.py

For every pair of thicknesses (Ts, Th) = (k1, k2) / 16, k1, k2 < 40 (thicker costs more), the cost
increases in L, so L = max(150, the volume constraint's L(R)); R in [10, min(50, Ts / 0.0193,
Th / 0.00954)] by an 801-point scan and a bounded Brent search. The best point is checked through
the problem's own evaluation and written to wingbo/data/optimum_pressure-vessel.json.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
import torch
from scipy.optimize import minimize_scalar

from wingbo._util.provenance import package_versions, utc_now_iso
from wingbo.problems.registry import make_problem
from wingbo.problems.suites import DATA_DIR


def cell_optimum(x1: float, x2: float) -> tuple[float, float, float] | None:
    """(cost, R, L) of the best point with thicknesses x1, x2, or None where none is feasible."""
    r_max = min(x1 / 0.0193, x2 / 0.00954, 50.0)
    if r_max < 10:
        return None

    def length(r: float) -> float:
        return max(150.0, (1296000 - 4 / 3 * math.pi * r ** 3) / (math.pi * r ** 2))

    def cost(r: float) -> float:
        ell = length(r)
        return math.inf if ell > 200 else (0.6224 * x1 * r * ell + 1.7781 * x2 * r ** 2 + 3.1661 * x1 ** 2 * ell
                                           + 19.84 * x1 ** 2 * r)

    rs = np.linspace(10, r_max, 801)
    fs = np.array([cost(r) for r in rs])
    i = int(np.argmin(fs))
    if not math.isfinite(fs[i]):
        return None
    res = minimize_scalar(cost, bounds=(rs[max(i - 1, 0)], rs[min(i + 1, len(rs) - 1)]), method="bounded",
                          options={"xatol": 1e-13})
    r = float(res.x) if res.fun < fs[i] else float(rs[i])
    return cost(r), r, length(r)


def main() -> None:
    t0 = time.perf_counter()
    cells = sorted((c[0], k1, k2, c[1], c[2]) for k1 in range(1, 40) for k2 in range(1, 40)
                   if (c := cell_optimum(k1 / 16, k2 / 16)) is not None)
    _, k1, k2, r, ell = cells[0]
    p = make_problem("pressure-vessel")
    u = torch.tensor([[k1 / 160, k2 / 160, (r - 10) / 40, (ell - 150) / 50]], dtype=torch.float64)
    out = p.evaluate(u)
    assert bool(out.feasible[0]), out.slacks
    value = float(out.objective[0])
    doc = {"name": "pressure-vessel", "source": "botorch.test_functions.PressureVessel (Coello Coello 2002)",
           "value": value, "regret_scale": value, "u": u[0].tolist(),
           "x": dict(zip(p.variable_names, p.to_box(u)[0].tolist())),
           "slacks": dict(zip(p.constraint_names, out.slacks[0].tolist())),
           "active_constraints": ["shell_thickness", "volume"], "active_bounds": {}, "found_by": "rounding_cells",
           "best_cells": [{"objective": c[0], "k1": c[1], "k2": c[2]} for c in cells[:5]],
           "candidates": {"rounding_cells": {"objective": value, "relative_difference": 0.0}},
           "botorch_optimal_value": 6059.946341,
           "botorch_note": "the problem declares Ts and Th as steps of 1/16 (Problem.variable_steps) and rounds them "
                           "for the objective and the constraints alike: Coello Coello's problem (BoTorch's function "
                           "rounds them in its objective only)",
           "command": "python experiments/find_pv_grid_optimum.py", "seconds": time.perf_counter() - t0,
           "date": utc_now_iso(), "versions": package_versions()}
    (DATA_DIR / "optimum_pressure-vessel.json").write_text(json.dumps(doc, indent=2) + "\n")
    print(f"f* = {value:.6f} at Ts = {k1}/16, Th = {k2}/16, R = {r:.6f}, L = {ell:.6f}; next cell "
          f"{cells[1][0]:.4f} ({cells[1][1]}, {cells[1][2]})")


if __name__ == "__main__":
    main()
