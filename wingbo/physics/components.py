"""A small named container for the four force / power contributions (T, R, A, I)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Callable

from torch import Tensor

__all__ = ["Components", "COMPONENT_NAMES"]

COMPONENT_NAMES = ("translational", "rotational", "added_mass", "inertial")


@dataclass(frozen=True)
class Components:
    """One tensor per contribution: translational (T), rotational (R), added mass (A),
    wing inertia (I). All of the same shape."""

    translational: Tensor
    rotational: Tensor
    added_mass: Tensor
    inertial: Tensor

    def map(self, fn: Callable[[Tensor], Tensor]) -> "Components":
        return Components(*(fn(getattr(self, f.name)) for f in fields(self)))

    def items(self):
        return ((f.name, getattr(self, f.name)) for f in fields(self))

    @property
    def aerodynamic(self) -> tuple[Tensor, Tensor, Tensor]:
        return (self.translational, self.rotational, self.added_mass)

    def total(self) -> Tensor:
        return self.translational + self.rotational + self.added_mass + self.inertial
