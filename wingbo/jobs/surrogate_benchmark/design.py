"""Surrogate-based design: optimise a trained surrogate, verify and polish on the true model.

1. Multi-start SLSQP on the ``SurrogateProblem`` (``wingbo.optim.slsqp.multistart_slsqp``, the
   reference optimiser's search: a Sobol scan for the starts, then SLSQP chains with the
   surrogate's autograd gradients, predicted lift slack and exact Reynolds slack as
   constraints). Only surrogate evaluations: cheap.
2. The surrogate's optimum evaluated on the true model (``HoverProblem``): its true P*,
   slacks and feasibility.
3. A short verification polish on the true model: SLSQP from the surrogate's optimum with the
   true autograd gradients (``direct_chain``), at most ``polish_evals`` true evaluations
   (step 2's evaluation included). The result is the best feasible point it visited.

The reference is ``P*_ref`` of ``wingbo/data/reference_optimum.json`` (the true model's
constrained optimum on the default problem).
"""

from __future__ import annotations

import json
import time
from importlib import resources
from typing import Any

import numpy as np
import torch

from wingbo.optim.slsqp import direct_chain, multistart_slsqp
from wingbo.surrogates.hover import HoverSurrogate
from wingbo.surrogates.problem import SurrogateProblem

__all__ = ["reference_p_star", "design_on_surrogate"]


def reference_p_star() -> float:
    """``P*_ref`` [W/g] of the default problem (``wingbo/data/reference_optimum.json``)."""
    text = resources.files("wingbo").joinpath("data/reference_optimum.json").read_text()
    return float(json.loads(text)["p_star_ref"])


def design_on_surrogate(hs: HoverSurrogate, true_problem=None, n_sobol: int = 4096, n_starts: int = 10,
                        seed: int = 0, polish_evals: int = 20, margin: float = 1e-9) -> dict[str, Any]:
    """Optimise ``hs``, verify on ``true_problem`` (default: the surrogate's ``HoverProblem``) and
    polish there with at most ``polish_evals`` true evaluations. Returns a JSON-ready dict:
    the surrogate's optimum (unit cube, predicted P*), its true P* and feasibility, the polished
    design, its true P* and feasibility, the number of true evaluations, and the relative
    gaps to ``P*_ref`` where the problem is the default one."""
    t0 = time.perf_counter()
    sp = SurrogateProblem(hs, with_extras=False)
    x, f_pred, s_pred, runs, n_sur = multistart_slsqp(sp, n_sobol=n_sobol, n_starts=n_starts, seed=seed, margin=margin)
    t_sur = time.perf_counter() - t0
    true_problem = true_problem or hs.problem
    o = true_problem.evaluate(torch.as_tensor(x).reshape(1, -1))
    # step 2's evaluation counts: the polish gets the rest of the budget (it re-evaluates its start)
    polish = direct_chain(true_problem, np.asarray(x), maxiter=polish_evals, margin=margin,
                          max_evals=max(1, polish_evals - 1))
    ref = reference_p_star() if hs.spec.is_default else None
    out = {
        "model": hs.model.name, "n_train": hs.model.card.get("data", {}).get("n"),
        "surrogate_optimum_u": list(map(float, x)), "surrogate_p_star": float(f_pred),
        "surrogate_slacks": list(map(float, s_pred)), "surrogate_evaluations": int(n_sur),
        "surrogate_seconds": t_sur,
        "true_p_star_at_surrogate_optimum": float(o.objective[0]),
        "true_slacks_at_surrogate_optimum": o.slacks[0].tolist(),
        "true_feasible_at_surrogate_optimum": bool(o.feasible[0]),
        "polished_u": polish.x.tolist(), "polished_p_star": float(polish.objective),
        "polished_slacks": list(map(float, polish.slacks)), "polished_feasible": bool(polish.feasible),
        "true_evaluations": 1 + int(polish.evaluations), "polish_message": polish.message,
        "p_star_ref": ref, "seconds": time.perf_counter() - t0,
    }
    if ref is not None:
        out["gap_at_surrogate_optimum"] = out["true_p_star_at_surrogate_optimum"] / ref - 1.0
        out["gap_polished"] = out["polished_p_star"] / ref - 1.0 if polish.feasible else None
    return out
