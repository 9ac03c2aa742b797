"""The benchmark's multi-objective metric: hypervolume regret against the problem's known maximum.

For a run on a problem of ``k >= 2`` minimised objectives with reference point ``r`` and known
maximum hypervolume ``HV*`` (``Problem.hypervolume_reference``, ``Problem.max_hypervolume``), the
hypervolume after ``n`` evaluations ``HV(n)`` is the volume that the feasible points among the
first ``n`` dominate inside the box bounded by ``r`` (``wingbo.optim.pareto.hypervolume``, exact).
The *normalised hypervolume regret* is ``(HV* - HV(n)) / HV*``: 1 before the first feasible
point inside the box, 0 on the maximum. It takes the place of the normalised regret of one
objective, so the regret tables, the "evaluations to tau" columns, the data profiles and the
leaderboard read the same for both kinds of problem; the *log hypervolume regret*
``log10(HV* - HV(n))`` (``wingbo.optim.pareto.log_hypervolume_regret``) is reported beside it.

    >>> import pandas as pd
    >>> ref = HypervolumeReference("toy", ("a", "b"), (4.0, 4.0), 9.0, "exact")
    >>> df = pd.DataFrame({"objective_a": [3.0, 1.0, 2.0], "objective_b": [3.0, 3.0, 2.0],
    ...                    "feasible": [True, True, False], "objective": [3.0, 1.0, 2.0]})
    >>> hypervolume_curve(df, ref).tolist()
    [1.0, 3.0, 3.0]
    >>> ref.normalised_regret(hypervolume_curve(df, ref)).round(4).tolist()
    [0.8889, 0.6667, 0.6667]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import torch

from wingbo.optim.pareto import hypervolume, log_hypervolume_regret, pareto_mask
from wingbo.records.summaries import feasible_mask

__all__ = ["HypervolumeReference", "hypervolume_reference", "hypervolume_curve", "log_regret_curve"]


@dataclass(frozen=True)
class HypervolumeReference:
    """A multi-objective problem's benchmark reference: ``k`` objective names (record columns
    ``objective_<name>``), the reference point (``k`` values, the objectives' units) and the
    maximum hypervolume ``value`` w.r.t. it, with where that maximum comes from (``command``)."""

    name: str
    objective_names: tuple[str, ...]
    reference_point: tuple[float, ...]
    value: float
    command: str

    @property
    def scale(self) -> float:
        """What the hypervolume regret is divided by: ``HV*``."""
        return self.value

    def normalised_regret(self, hv: np.ndarray | float) -> np.ndarray | float:
        """``(HV* - hv) / HV*``."""
        return (self.value - np.asarray(hv, dtype=float)) / self.value


def hypervolume_reference(name: str, problem: Any) -> HypervolumeReference | None:
    """The reference of ``problem`` (named ``name``) where it states a reference point and a
    positive maximum hypervolume, else None (no regret columns, as for a problem without a
    reference optimum)."""
    ref, hv = getattr(problem, "hypervolume_reference", None), getattr(problem, "max_hypervolume", None)
    if ref is None or hv is None or not hv > 0:
        return None
    source = getattr(problem, "max_hypervolume_source", None) or f"{type(problem).__name__}.max_hypervolume"
    return HypervolumeReference(name, tuple(problem.objective_names), tuple(float(v) for v in ref), float(hv), source)


def hypervolume_curve(df: pd.DataFrame, ref: HypervolumeReference) -> np.ndarray:
    """The hypervolume after each row of a run's records (``n`` floats, non-decreasing): that of
    the feasible rows so far with finite objectives, w.r.t. ``ref.reference_point``."""
    n = len(df)
    out = np.zeros(n)
    if not n:
        return out
    Y = np.stack([df[f"objective_{c}"].to_numpy(dtype=float) for c in ref.objective_names], axis=-1)
    ok = feasible_mask(df) & np.isfinite(Y).all(-1) & (Y < np.asarray(ref.reference_point)).all(-1)
    front = np.empty((0, Y.shape[1]))
    hv = 0.0
    for i in range(n):
        if ok[i]:
            cand = np.vstack([front, Y[i:i + 1]])
            keep = pareto_mask(torch.as_tensor(cand)).numpy()
            if keep[-1]:  # the new row is on the front: the hypervolume grows
                front = cand[keep]
                hv = hypervolume(torch.as_tensor(front), ref.reference_point)
        out[i] = hv
    return out


def log_regret_curve(hv: np.ndarray, ref: HypervolumeReference) -> np.ndarray:
    """``log10(HV* - hv)`` after each row (``-inf`` where the maximum is reached)."""
    return np.array([log_hypervolume_regret(float(h), ref.value) for h in np.asarray(hv, dtype=float)])
