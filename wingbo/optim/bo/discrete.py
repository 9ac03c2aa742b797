"""Declared step variables in the unit cube (``Problem.variable_steps``).

A problem declares the variables that take only the values ``lower + k step`` of their box
(integers: step 1; plate gauges: 1/16 in); ``StepGrid.from_problem`` turns the raw steps into
unit-cube steps ``step / (upper - lower)``, the grid anchored at the cube's 0. bo proposes only
grid points: the acquisition's candidates are rounded onto the grid and scored there
(``acquisition.optimize_acquisition``), model steps and fallbacks are rounded, and the local
chains hold the step variables at their start's values (``free``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import torch
from torch import Tensor

__all__ = ["StepGrid"]


@dataclass(frozen=True)
class StepGrid:
    """``steps``: ``{coordinate: unit-cube step}``; ``dim``: the problem's dimension."""

    steps: Mapping[int, float]
    dim: int

    def __post_init__(self) -> None:
        for j, s in self.steps.items():
            if not (0 <= j < self.dim and 0 < s <= 1):
                raise ValueError(f"step variable {j}: need 0 <= index < {self.dim} and 0 < unit step <= 1, got {s}")

    @classmethod
    def from_problem(cls, problem) -> "StepGrid":
        """The grid of ``problem.variable_steps`` (raw units) over ``problem.raw_bounds``."""
        raw = getattr(problem, "variable_steps", {}) or {}
        lo, hi = problem.raw_bounds.double()
        return cls({int(j): float(s) / float(hi[j] - lo[j]) for j, s in raw.items()}, int(problem.dim))

    def __bool__(self) -> bool:
        return bool(self.steps)

    @property
    def free(self) -> list[int]:
        """The coordinates that are not step variables."""
        return [j for j in range(self.dim) if j not in self.steps]

    def round(self, X: Tensor) -> Tensor:
        """``... x d`` unit-cube points with each step coordinate rounded to its nearest grid value
        (the last one at or below 1)."""
        X = X.clone()
        for j, s in self.steps.items():
            top = math.floor(1.0 / s + 1e-9)
            X[..., j] = torch.round(X[..., j] / s).clamp(0, top) * s
        return X
