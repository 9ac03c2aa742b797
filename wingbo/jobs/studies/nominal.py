"""The nominal optimum a study starts from: the package's stored optimum of a suite problem, a
given design, or one found by the reference optimiser, kept in ``OUT/optimum.json``."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Callable

import torch

from wingbo._util.jsonio import write_json_atomic
from wingbo.jobs.studies.optimum import design_summary, stored_suite_optimum
from wingbo.problems.hover_spec import HoverSpec

__all__ = ["OPTIMUM_FILE", "check_design", "nominal_optimum", "read_nominal"]

OPTIMUM_FILE = "optimum.json"


def check_design(design: Any) -> Any:
    """``"auto"`` or 8 numbers (a design in display units)."""
    if isinstance(design, str):
        if design != "auto":
            raise ValueError(f"design must be 'auto' or 8 numbers (display units), got {design!r}")
        return design
    vals = tuple(design)
    if len(vals) != 8 or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                             for v in vals):
        raise ValueError(f"design must be 'auto' or 8 numbers (display units), got {list(vals)!r}")
    return tuple(float(v) for v in vals)


def nominal_optimum(spec: HoverSpec, design: Any, out: Path, seed: int, log: Callable[[str], None],
                    n_sobol: int = 1024, n_starts: int = 10) -> dict[str, Any]:
    """The nominal design of a study (``design``: ``"auto"`` or 8 display values), written to
    ``OUT/optimum.json`` once and read from there afterwards (the same settings)."""
    path = Path(out) / OPTIMUM_FILE
    key = {"problem": spec.identity(), "design": design if isinstance(design, str) else list(design), "seed": seed,
           "n_sobol": n_sobol, "n_starts": n_starts}
    if path.is_file():
        try:
            doc = json.loads(path.read_text())
            if doc.get("key") == json.loads(json.dumps(key)):
                return doc
        except ValueError:
            pass
    problem = spec.build()
    if not isinstance(design, str):
        u = problem.space.to_unit(torch.tensor([list(design)], dtype=torch.float64))[0]
        u = problem.unit_from_full(u)
        source = "given design"
    else:
        stored = stored_suite_optimum(spec)
        if stored is not None:
            u, source = torch.tensor(stored[2], dtype=torch.float64), f"the stored optimum of {stored[0]}"
        else:
            from wingbo.optim.reference import find_reference_optimum

            log(f"finding the nominal optimum (reference optimiser, {n_sobol} Sobol points, {n_starts} chains) ...")
            r = find_reference_optimum(problem, n_sobol=n_sobol, n_starts=n_starts, seed=seed, de=False)
            u, source = torch.tensor(r.u, dtype=torch.float64), "the reference optimiser"
    summary = design_summary(problem, [float(v) for v in u])
    doc = {"key": key, "source": source, "objective": summary["outputs"]["p_star_w_per_g"], **summary}
    write_json_atomic(path, doc)
    log(f"nominal optimum ({source}): P* = {doc['objective']:.8g} W/g")
    return doc


def read_nominal(out: Path) -> dict[str, Any]:
    return json.loads((Path(out) / OPTIMUM_FILE).read_text())
