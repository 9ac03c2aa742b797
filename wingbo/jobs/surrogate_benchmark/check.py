"""How good a fitted hover surrogate is, in the two ways ``wingbo surrogates fit`` reports:

* ``validation_errors(hs, data)``: on the designs the model held out of its own fit
  (``Surrogate.validation_indices``; None for a model that fits every design);
* ``check_surrogate(hs, n, seed)``: on ``n`` fresh designs drawn uniformly from the model's box
  (``wingbo.sampling.uniform``, seeded; the rows of ``wingbo dataset --sampler uniform --seed S``)
  and evaluated with the true model (the surrogate's ``HoverProblem``: the dataset's spec and
  resolution).

Both give, for lift and power, the median and 95th percentile of the relative error with the
floors of ``wingbo.jobs.surrogate_benchmark.metrics`` (lift relative to ``max(|true|, 0.1 g)``,
power to ``max(true, 1 mW)``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from wingbo.jobs.surrogate_benchmark.metrics import LIFT_FLOOR_G, POWER_FLOOR_W, relative_errors
from wingbo.sampling import uniform

__all__ = ["error_summary", "validation_errors", "check_designs", "check_surrogate"]


def error_summary(lift_pred, power_pred, lift_true, power_true) -> dict[str, Any]:
    """``{"n", "lift": {"median_rel", "p95_rel"}, "power": {...}}`` of predictions against
    true values (``n`` arrays or tensors: lift in g, power in W)."""
    a = lambda t: np.asarray(t.detach().double().cpu() if isinstance(t, torch.Tensor) else t,  # noqa: E731
                             dtype=float).reshape(-1)
    out: dict[str, Any] = {"n": int(a(lift_true).size)}
    for name, pred, true, floor in (("lift", lift_pred, lift_true, LIFT_FLOOR_G),
                                    ("power", power_pred, power_true, POWER_FLOOR_W)):
        rel = relative_errors(a(pred), a(true), floor)
        out[name] = {"median_rel": float(np.median(rel)), "p95_rel": float(np.quantile(rel, 0.95))}
    return out


def validation_errors(hs, data) -> dict[str, Any] | None:
    """Errors of ``hs`` (a fitted ``HoverSurrogate``) on the rows of ``data`` (the
    ``HoverData`` it was just fitted on) that its model held out; None where it held none out."""
    idx = hs.model.validation_indices
    if idx is None or idx.numel() == 0:
        return None
    with torch.no_grad():
        pred = hs.predict(data.u[idx])
    return error_summary(pred.lift_g, pred.power_w, data.lift_g[idx], data.power_w[idx])


def check_designs(hs, n: int, seed: int) -> tuple[torch.Tensor, dict[str, np.ndarray]]:
    """``n`` uniform unit-cube designs of ``hs``'s box (seeded) and their true ``lift_g``,
    ``power_w`` (the ``HoverProblem`` of the surrogate's spec, float64, no gradients)."""
    problem = hs.problem
    u = uniform(n, problem.space.dim, seed=seed)
    lift, power = [], []
    with torch.no_grad():
        for lo in range(0, n, 4096):
            cols = problem.output_columns(problem.evaluate_designs(problem.space.from_unit(u[lo:lo + 4096])))
            lift.append(cols["lift_g"])
            power.append(cols["power_w"])
    return u, {"lift_g": np.concatenate(lift), "power_w": np.concatenate(power)}


def check_surrogate(hs, n: int, seed: int = 1) -> dict[str, Any]:
    """``error_summary`` of ``hs`` on ``n`` fresh uniform designs (``check_designs``), with the
    seed and the seconds the true model and the surrogate took."""
    t = time.perf_counter()
    u, true = check_designs(hs, n, seed)
    t_true = time.perf_counter() - t
    t = time.perf_counter()
    with torch.no_grad():
        pred = hs.predict(u)
    t_pred = time.perf_counter() - t
    return {**error_summary(pred.lift_g, pred.power_w, true["lift_g"], true["power_w"]), "seed": seed,
            "sampler": "uniform", "true_seconds": t_true, "surrogate_seconds": t_pred}
