"""Any wingbo problem (the hover problem by default) as an Optuna objective, constraints included.

    >>> import optuna                                              # doctest: +SKIP
    >>> from wingbo.problems.optuna_objective import OptunaObjective
    >>> objective = OptunaObjective()                              # the hover problem (any Problem: problem=...)
    >>> study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=0))
    >>> study.optimize(objective, n_trials=60)
    >>> objective.best_feasible(study).params                      # {"r0_mm": ..., ...} or None

Each trial suggests every variable as a float in the problem's box, in the problem's own
(display) units and names (``r0_mm``, ``L_mm``, ..., ``c_theta`` for the hover problem),
evaluates the problem once and returns the objective (P* [W/g] for the hover problem). The
constraints go through Optuna's own mechanism: ``trial.set_constraint(name, value)`` for each
constraint, with value = ``-slack`` (Optuna: "feasible when all constraint values are zero or
less"; ours: slack >= 0 feasible; the conversion is ``constraint_values``, made once here).
Every Optuna sampler that handles constraints (TPE, GP, NSGA-II, ...) reads them from the
trial; Optuna 5 deprecates the samplers' ``constraints_func`` argument in favour of this.
``OptunaObjective.constraints`` still serves as a ``constraints_func`` for code written for
Optuna 4. A failed evaluation returns NaN, which Optuna records as a failed trial. The
slacks and the problem's extra outputs are kept as user attributes of the trial.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import torch
from torch import Tensor

from wingbo.problems.base import Problem

__all__ = ["OptunaObjective", "constraint_values"]


def constraint_values(slacks: Tensor | Sequence[float]) -> list[float]:
    """Our slacks (>= 0 feasible) as Optuna's constraint values (<= 0 feasible): ``-slack``."""
    return [-float(s) for s in torch.as_tensor(slacks, dtype=torch.float64).reshape(-1)]


class OptunaObjective:
    """``objective(trial) -> float`` for ``study.optimize``, over a wingbo ``Problem``.

    Args:
        problem: the problem (default ``HoverProblem()``).
        record_extras: keep the problem's extra outputs (e.g. ``lift_g``) as user attributes.
    """

    def __init__(self, problem: Problem | None = None, record_extras: bool = True) -> None:
        if problem is None:
            from wingbo.problems.hover import HoverProblem

            problem = HoverProblem()
        self.problem = problem
        self.record_extras = record_extras
        self.names = tuple(problem.variable_names) or tuple(f"x{j}" for j in range(problem.dim))
        bounds = problem.raw_bounds.double()
        self.lower, self.upper = bounds[0], bounds[1]

    def unit(self, params: dict[str, float]) -> Tensor:
        """A trial's parameters (box units) -> the ``1 x d`` unit-cube point the problem evaluates."""
        x = torch.as_tensor([float(params[n]) for n in self.names], dtype=torch.float64)
        return ((x - self.lower) / (self.upper - self.lower)).clamp(0.0, 1.0).reshape(1, -1)

    def __call__(self, trial: Any) -> float:
        params = {n: trial.suggest_float(n, float(lo), float(hi))
                  for n, lo, hi in zip(self.names, self.lower.tolist(), self.upper.tolist())}
        out = self.problem.evaluate(self.unit(params))
        if bool(out.failed[0]):
            trial.set_user_attr("message", out.message(0))
            return math.nan  # Optuna marks the trial failed
        values = constraint_values(out.slacks[0])
        for name, v in zip(self.problem.constraint_names, values):
            trial.set_constraint(name, v)
        trial.set_user_attr("slacks", dict(zip(self.problem.constraint_names, out.slacks[0].tolist())))
        if self.record_extras:
            for k, v in out.extras.items():
                trial.set_user_attr(k, v[0].item() if hasattr(v[0], "item") else v[0])
        return float(out.objective[0])

    @staticmethod
    def constraints(frozen_trial: Any) -> list[float]:
        """The trial's constraint values (<= 0 feasible), as a ``constraints_func``."""
        return list(frozen_trial.constraints.values())

    def best_feasible(self, study: Any) -> Any:
        """The completed trial with the lowest objective among those whose constraints hold (None if none)."""
        from optuna.trial import TrialState

        ok = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
              if all(v <= 0.0 for v in t.constraints.values())]
        return min(ok, key=lambda t: t.value) if ok else None
