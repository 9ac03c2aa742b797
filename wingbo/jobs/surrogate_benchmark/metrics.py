"""Test metrics of a hover surrogate, as the surrogate-modelling literature reports them, with
the relative-error floors of ``wingbo speed``: lift relative to ``max(|true|, 0.1 g)``, power
relative to ``max(true, 1 mW)`` (P* relative to ``max(true, 1 mW / mass_g)``).

Per quantity (``lift``, ``power``, ``p_star``): the median and 95th percentile of the relative
error, the RMSE (the quantity's units: g, W, W/g) and R^2; and the feasibility accuracy (the
fraction of designs whose predicted feasibility, predicted lift slack >= 0 and exact Reynolds
slack >= 0, equals the true one).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

__all__ = ["LIFT_FLOOR_G", "POWER_FLOOR_W", "relative_errors", "hover_metrics"]

LIFT_FLOOR_G = 0.1
POWER_FLOOR_W = 1e-3


def relative_errors(pred: np.ndarray, true: np.ndarray, floor: float) -> np.ndarray:
    """``|pred - true| / max(|true|, floor)``, elementwise."""
    return np.abs(pred - true) / np.maximum(np.abs(true), floor)


def _summary(pred: np.ndarray, true: np.ndarray, floor: float) -> dict[str, float]:
    rel = relative_errors(pred, true, floor)
    sse = float(((pred - true) ** 2).sum())
    sst = float(((true - true.mean()) ** 2).sum())
    return {"median_rel": float(np.median(rel)), "p95_rel": float(np.quantile(rel, 0.95)),
            "max_rel": float(rel.max()), "rmse": float(np.sqrt(sse / len(true))),
            "r2": 1.0 - sse / sst if sst > 0 else float("nan")}


def hover_metrics(pred, truth, mass_g: float) -> dict[str, Any]:
    """Metrics of ``pred`` (a ``HoverPrediction``) against ``truth`` (a ``HoverData``)."""
    g = lambda t: t.detach().double().cpu().numpy()  # noqa: E731
    lift, power = g(truth.lift_g), g(truth.power_w)
    out = {"n": int(len(lift)),
           "lift": _summary(g(pred.lift_g), lift, LIFT_FLOOR_G),
           "power": _summary(g(pred.power_w), power, POWER_FLOOR_W),
           "p_star": _summary(g(pred.p_star), power / mass_g, POWER_FLOOR_W / mass_g)}
    true_feasible = g(truth.feasible).astype(bool)
    pred_feasible = g(pred.feasible).astype(bool)
    out["feasibility_accuracy"] = float((true_feasible == pred_feasible).mean())
    out["true_feasible_fraction"] = float(true_feasible.mean())
    out["slack_re_max_abs_error"] = float(np.abs(g(pred.slack_re) - g(truth.slack_re)).max())
    return out


def as_numpy(t: torch.Tensor) -> np.ndarray:  # pragma: no cover - convenience
    return t.detach().double().cpu().numpy()
