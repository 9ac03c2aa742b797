"""Declared step variables (``Problem.variable_steps``: values ``lower + k step``) in the unit cube: bo
proposes grid points only (candidates, model steps, fallbacks rounded; chains move the ``free`` ones)."""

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
        """``... x d`` points with each step coordinate on its nearest grid value (at most 1)."""
        X = X.clone()
        for j, s in self.steps.items():
            top = math.floor(1.0 / s + 1e-9)
            X[..., j] = torch.round(X[..., j] / s).clamp(0, top) * s
        return X
