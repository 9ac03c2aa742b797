"""The optimum of one hover problem, found twice: by a registered optimiser through the runner
(bo-grad by default, a resumable run directory) and by the reference optimiser
(``wingbo.optim.reference.find_reference_optimum``: multi-start SLSQP on the evaluator's
gradients), with the design's outputs and active set."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

import torch

from wingbo.jobs.grid.config import MethodSpec
from wingbo.jobs.grid.runs import execute_run, stored_run_state
from wingbo.problems.hover_spec import HoverSpec
from wingbo.records import read_metadata, read_run
from wingbo.records.summaries import best_feasible_row

__all__ = ["ACTIVE_TOL", "OUTPUTS", "optimise", "design_summary", "stored_suite_optimum"]

#: a unit-cube coordinate within this of 0 or 1 is at its bound; a slack below it is active
ACTIVE_TOL = 1e-6
#: the output columns kept for each optimum (``HoverProblem.output_columns``)
OUTPUTS = ("p_star_w_per_g", "lift_g", "lift_total_g", "power_w", "power_aero_w", "power_inertial_w", "reynolds",
           "aspect_ratio", "area_mm2", "mean_chord_mm", "wing_mass_g", "slack_lift", "slack_re")


def design_summary(problem, u: list[float]) -> dict[str, Any]:
    """The design (display units, all 8 columns), outputs, active bounds and constraints at ``u``."""
    ut = torch.as_tensor([u], dtype=torch.float64)
    with torch.no_grad():
        res = problem.evaluate_designs(problem.designs_from_unit(ut))
    cols = problem.output_columns(res)
    design = {k: float(v[0]) for k, v in problem.design_columns(ut).items()}
    bounds = {}
    for j, name in enumerate(problem.variable_names):
        if u[j] <= ACTIVE_TOL:
            bounds[name] = "lower"
        elif u[j] >= 1.0 - ACTIVE_TOL:
            bounds[name] = "upper"
    slacks = {"lift": float(cols["slack_lift"][0]), "reynolds": float(cols["slack_re"][0])}
    return {"u": [float(v) for v in u], "design": design, "outputs": {k: float(cols[k][0]) for k in OUTPUTS},
            "active_bounds": bounds, "active_constraints": [k for k, s in slacks.items() if s <= ACTIVE_TOL],
            "box": {p.column: [p.lower, p.upper] for p in problem.space.parameters}}


def optimise(spec: HoverSpec, point_dir: Path, method: str, budget: int, seed: int, n_sobol: int, n_starts: int,
             *, fsync: bool, callback: Callable | None, progress: bool = False, converged: bool = False
             ) -> dict[str, Any]:
    """The optimum of ``spec``: ``method`` run for ``budget`` evaluations (with ``converged``: until
    the optimiser declares convergence, ``budget`` at most) into ``point_dir/<method>`` (skipped
    when complete, resumed when not), then multi-start SLSQP (``n_sobol`` Sobol points,
    ``n_starts`` chains, ``seed``) from scratch. Returns both results, their relative difference
    and the better design's ``design_summary``."""
    from wingbo.optim.reference import find_reference_optimum
    from wingbo.termination import Converged

    problem = spec.build()
    run_dir = point_dir / method
    mspec = MethodSpec(method)
    stored = {"options": {}, "problem_args": spec.identity()}
    stop = [Converged()] if converged else []
    if stored_run_state(run_dir, mspec, seed, 1, budget, stored, stop) != "completed":
        execute_run({"label": method, "seed": seed, "run_dir": str(run_dir)}, spec.build, mspec, seed, budget, 1,
                    run_dir, stored, "rerun the same study command", progress=progress, evaluator=None,
                    callback=callback, fsync=fsync, threads=None, lock_wait=30.0, stop=stop)
    df = read_run(run_dir)
    row = best_feasible_row(df)
    bo = {"method": method, "budget": budget, "n_evaluations": int(len(df)), "objective": math.inf, "u": None,
          "stop_reason": read_metadata(run_dir).get("stop_reason")}
    if row is not None:
        bo.update(objective=float(row["objective"]), u=[float(row[f"u{j}"]) for j in range(problem.dim)],
                  eval_index=int(row["eval_index"]) if "eval_index" in row else None)
    try:
        r = find_reference_optimum(problem, n_sobol=n_sobol, n_starts=n_starts, seed=seed, de=False)
        f, runs = r.objective, r.starts
        ref = {"objective": float(f), "u": [float(v) for v in r.u], "n_evaluations": int(r.n_evaluations),
               "n_starts": len(runs), "feasible_ends": int(sum(r["feasible"] for r in runs)),
               "ends_within_1e-6": int(sum(r["feasible"] and abs(r["objective"] / f - 1) <= 1e-6 for r in runs))}
    except RuntimeError as exc:  # no chain ended feasible
        ref = {"objective": math.inf, "u": None, "n_evaluations": n_sobol, "error": str(exc)}
    best_by = "reference" if ref["objective"] <= bo["objective"] else method
    best = ref if best_by == "reference" else bo
    if best["u"] is None:
        raise RuntimeError(f"no feasible design found at {spec.mass_g:g} g by {method} or the reference optimiser")
    rel = bo["objective"] / ref["objective"] - 1.0 if math.isfinite(bo["objective"]) and math.isfinite(
        ref["objective"]) else math.inf
    return {"mass_g": spec.mass_g, "flat_wing": spec.flat_wing, "optimiser": bo, "reference": ref,
            "relative_difference": rel, "best_by": best_by, "objective": best["objective"],
            "n_evaluations": bo["n_evaluations"] + ref["n_evaluations"], **design_summary(problem, best["u"])}


def stored_suite_optimum(spec: HoverSpec) -> tuple[str, float, list[float]] | None:
    """``(name, P*, u)`` of the suite problem whose problem ``spec`` is (hover, hover-10g,
    hover-60g: the package's stored optima), or None."""
    from wingbo.problems.registry import reference_optimum
    from wingbo.problems.suites import SUITE

    ident = spec.identity()
    for name, entry in SUITE.items():
        if entry.hover_spec is None:
            continue
        if HoverSpec.from_dict(entry.hover_spec).identity() == ident:
            ref = reference_optimum(name)
            if ref is not None:
                return name, float(ref.value), list(ref.u)
    return None

