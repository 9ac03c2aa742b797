"""The epsilon-constraint view of a multi-objective problem: one objective minimised, the
others bounded above as constraints.

``EpsilonConstraintProblem(problem, minimise=0, upper={1: 200.0})`` is the one-objective
problem

    minimise    f_i(u)
    subject to  the problem's own slacks >= 0
                (level_j - f_j(u)) / scale_j >= 0    for each j in ``upper``

on the same unit cube, so that any one-objective optimiser (the gradient-based
``reference`` one above all) solves one point of the Pareto front; sweeping the levels
traces the whole front (``wingbo.optim.front.epsilon_constraint_front``). Objectives the
problem declares known (``Problem.known_objectives``) become known constraints, and an
objective to minimise that is known stays closed-form (``known_objective``).

    >>> import torch
    >>> from wingbo.problems.base import FunctionProblem
    >>> two = FunctionProblem(lambda x: (torch.stack([x[:, 0], 1 - x[:, 0]], -1), torch.zeros(x.shape[0], 0)),
    ...                       lower=[0.0], upper=[1.0], objective_names=["a", "b"])
    >>> view = EpsilonConstraintProblem(two, minimise=0, upper={1: 0.25})
    >>> view.constraint_names
    ('b_le',)
    >>> view.evaluate(torch.tensor([[0.8]])).feasible.tolist()
    [True]
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
import torch
from torch import Tensor

from wingbo.problems.base import KnownConstraint, KnownObjective, Outcome, Problem

__all__ = ["EpsilonConstraintProblem"]


class EpsilonConstraintProblem(Problem):
    """``problem``'s objective ``minimise`` subject to ``f_j <= upper[j]`` (see the module docstring).

    Args:
        problem: a problem with ``k >= 1`` objectives (``Problem.objective_names``).
        minimise: the index of the objective to minimise.
        upper: ``{objective index: level}``, the upper bounds (objective units); not ``minimise``.
        scale: ``{objective index: s_j > 0}``, each bound's slack is ``(level_j - f_j) / s_j``
            (default ``|level_j|``, or 1 for a level of 0), so that slacks are relative and of
            the size of the problem's own.

    The constraints are the problem's, then one ``<objective name>_le`` per bound (in the
    order of ``upper``); gradients (``with_gradients=True``) come from the problem's
    ``objectives_grad``. Records show the problem's design columns and extras.
    """

    def __init__(self, problem: Problem, minimise: int = 0, upper: Mapping[int, float] | None = None,
                 scale: Mapping[int, float] | None = None) -> None:
        k = problem.n_objectives
        upper = dict(upper or {})
        if not 0 <= int(minimise) < k:
            raise ValueError(f"minimise must be an objective index in 0..{k - 1}, got {minimise}")
        for j, level in upper.items():
            if not 0 <= int(j) < k or int(j) == int(minimise):
                raise ValueError(f"upper: objective index {j} is not one of 0..{k - 1} other than {minimise}")
            if not math.isfinite(float(level)):
                raise ValueError(f"upper: the level of objective {j} must be finite, got {level}")
        self.problem = problem
        self.minimise = int(minimise)
        self.upper = {int(j): float(v) for j, v in upper.items()}
        scale = dict(scale or {})
        self.scale = {j: float(scale.get(j, abs(v) if v != 0 else 1.0)) for j, v in self.upper.items()}
        if not all(s > 0 and math.isfinite(s) for s in self.scale.values()):
            raise ValueError(f"scale: every value must be finite and > 0, got {self.scale}")
        names = problem.objective_names
        self.name = f"{problem.name}-epsilon"
        self.dim = problem.dim
        self.variable_names = tuple(problem.variable_names)
        self.constraint_names = tuple(problem.constraint_names) + tuple(f"{names[j]}_le" for j in self.upper)
        self.objective_names = ("objective",)
        self.column_descriptions = dict(problem.column_descriptions)

    # ------------------------------------------------------------------ what is known
    def _known_objective_fns(self) -> dict[int, object]:
        return {o.index: o.fn for o in self.problem.known_objectives}

    @property
    def known_objective(self) -> KnownObjective | None:
        """The minimised objective as a closed-form function of the unit cube, where the problem
        declares it known (index 0 of this one-objective view)."""
        fn = self._known_objective_fns().get(self.minimise)
        return None if fn is None else KnownObjective(index=0, fn=fn)

    @property
    def known_constraints(self) -> tuple[KnownConstraint, ...]:
        """The problem's known constraints, and every bound on a known objective."""
        out = list(self.problem.known_constraints)
        fns, m = self._known_objective_fns(), self.problem.n_constraints
        for pos, (j, level) in enumerate(self.upper.items()):
            if j in fns:
                out.append(KnownConstraint(index=m + pos, fn=lambda u, fn=fns[j], lv=level, s=self.scale[j]:
                                           (lv - fn(u)) / s))
        return tuple(out)

    @property
    def raw_bounds(self) -> Tensor:
        return self.problem.raw_bounds

    @property
    def variable_steps(self):
        return self.problem.variable_steps

    def design_columns(self, u: Tensor) -> dict[str, np.ndarray]:
        return self.problem.design_columns(u)

    def describe(self) -> dict:
        names = self.problem.objective_names
        return {**self.problem.describe(), "name": self.name, "minimise": names[self.minimise],
                "upper": {names[j]: v for j, v in self.upper.items()}, "constraints": list(self.constraint_names)}

    # ------------------------------------------------------------------ evaluation
    def bound_slacks(self, values: Tensor) -> Tensor:
        """The bounds' slacks ``n x b`` of objective values ``n x k`` (the problem's units)."""
        if not self.upper:
            return torch.empty(values.shape[0], 0, dtype=torch.float64)
        return torch.stack([(lv - values[:, j]) / self.scale[j] for j, lv in self.upper.items()], -1)

    def from_outcome(self, outcome: Outcome) -> Outcome:
        """This view's outcome of the problem's ``outcome`` (the same points): objective
        ``minimise``, the problem's slacks and then the bounds' (gradients where given)."""
        values = outcome.objective_values
        slacks = torch.cat([outcome.slacks, self.bound_slacks(values)], -1)
        obj_grad = slack_grad = None
        if outcome.slack_grad is not None:
            grads = outcome.objectives_grad if outcome.objectives is not None else (
                None if outcome.objective_grad is None else outcome.objective_grad.unsqueeze(1))
            if grads is None:
                grads = torch.full((outcome.n, values.shape[1], self.dim), float("nan"), dtype=torch.float64)
            obj_grad = grads[:, self.minimise]
            bound_grads = [-grads[:, j] / self.scale[j] for j in self.upper]
            slack_grad = torch.cat([outcome.slack_grad, *(g.unsqueeze(1) for g in bound_grads)], 1)
        objective = values[:, self.minimise].clone()
        failed = outcome.failed | ~torch.isfinite(objective)
        # the problem's penalised objective stands for the first objective only
        penalized = outcome.penalized if self.minimise == 0 and not self.upper else None
        return Outcome(objective, slacks, failed, outcome.messages, penalized, dict(outcome.extras),
                       obj_grad, slack_grad)

    def _evaluate(self, u: Tensor, with_gradients: bool) -> Outcome:
        return self.from_outcome(self.problem.evaluate(u, with_gradients=with_gradients))
