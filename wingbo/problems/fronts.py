"""The stored exact Pareto fronts of the hover problem (package data ``wingbo/data/front_hover_*.json``).

Each file holds one front of the paper's problem (30 g, Table 1 box, Re <= 13000, the
default resolution) in two objectives, computed by an epsilon-constraint sweep of SLSQP on
the model's gradients (``experiments/compute_reference_fronts.py``, which writes the command
into the file): its hypervolume reference point, its hypervolume and the designs.
``HoverProblem`` takes ``hypervolume_reference`` and ``max_hypervolume`` from the file whose
spec matches its own (None otherwise)::

    >>> from wingbo.problems.hover_spec import HoverSpec
    >>> front = reference_front(HoverSpec(objectives=("power", "tip_radius")))
    >>> front.objective_names
    ('p_star_w_per_g', 'tip_radius_mm')
    >>> reference_front(HoverSpec(mass_g=20.0, objectives=("power", "tip_radius"))) is None
    True
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from wingbo._util.data import DATA_DIR
from wingbo.problems.hover_spec import HoverSpec

__all__ = ["ReferenceFront", "reference_front", "front_path"]


@dataclass(frozen=True)
class ReferenceFront:
    """A stored front: ``objective_names`` (record columns, ``k``), ``reference_point`` (``k``),
    ``hypervolume`` (of the continuous front w.r.t. the reference point; ``hypervolume_points``:
    of exactly the stored points), ``front`` (``p x k`` objective values, minimised, sorted by
    the second objective), ``designs_u`` (``p x d`` unit cube), ``command`` (what recomputes it),
    ``doc`` (the whole file)."""

    objective_names: tuple[str, ...]
    reference_point: tuple[float, ...]
    hypervolume: float
    hypervolume_points: float
    front: Tensor
    designs_u: Tensor
    command: str
    doc: dict[str, Any]


def front_path(objectives: tuple[str, ...]) -> Path:
    """The package-data file of a front in ``objectives`` (HoverSpec names)."""
    return DATA_DIR / ("front_hover_" + "_".join(objectives) + ".json")


@lru_cache(maxsize=None)
def _load(path: Path) -> ReferenceFront | None:
    if not path.is_file():
        return None
    doc = json.loads(path.read_text())
    return ReferenceFront(tuple(doc["objectives"]), tuple(float(v) for v in doc["reference_point"]),
                          float(doc["hypervolume"]), float(doc.get("hypervolume_points", doc["hypervolume"])),
                          torch.as_tensor(doc["front"], dtype=torch.float64),
                          torch.as_tensor(doc["designs_u"], dtype=torch.float64), str(doc.get("command", "")), doc)


def reference_front(spec: HoverSpec) -> ReferenceFront | None:
    """The stored front of ``spec``'s problem: the file of its objectives (in that order), when
    the spec matches the one the file was computed for (its identity, the device and
    ``compile`` aside, and ``sigma`` on the Table 1 box); None otherwise (no file, another mass, box or resolution)."""
    if len(spec.objectives) < 2:
        return None
    front = _load(front_path(spec.objectives))
    if front is None:
        return None
    same = replace(spec, device="cpu", compile=False,
                   sigma=HoverSpec.sigma if spec.space == "table1" else spec.sigma)  # sigma: scaling law only
    if same.identity() != front.doc.get("spec"):
        return None
    return front
