"""Physical constants of the UBET hover model, with their sources.

Every value here is a *default*: the evaluator and the hover problem take them as
parameters (``PhysicalConstants``), so no literal is buried in the physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["PhysicalConstants", "DEFAULT_CONSTANTS", "C_ROT", "DEG"]

DEG = math.pi / 180.0
"""One degree in radians."""

C_ROT = 0.75 * math.pi
"""Rotational-force coefficient pi * (0.75 - x_f / c) with the pitch axis at the leading
edge, x_f = 0 (docs/model.md §1, P23)."""


@dataclass(frozen=True)
class PhysicalConstants:
    """Air and wing properties, SI units.

    Attributes:
        air_density: rho [kg m^-3]; 1.204 = air at 20 degC (docs/model.md §1, A14: it reproduces both
            the paper's Re and lift).
        viscosity: dynamic viscosity mu [Pa s]; 1.81e-5 (docs/model.md §1).
        wing_areal_density: rho_S, wing mass per unit area [kg m^-2]; 0.1081, calibrated so
            that the paper's optimum needs 0.99 W (docs/model.md §9).
        gravity: g [m s^-2]; 9.8 as in the paper.
    """

    air_density: float = 1.204
    viscosity: float = 1.81e-5
    wing_areal_density: float = 0.1081
    gravity: float = 9.8

    def __post_init__(self) -> None:
        for name in ("air_density", "viscosity", "gravity"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"PhysicalConstants.{name} must be finite and > 0, got {value!r}")
        if not (math.isfinite(self.wing_areal_density) and self.wing_areal_density >= 0):
            raise ValueError(
                "PhysicalConstants.wing_areal_density must be finite and >= 0, "
                f"got {self.wing_areal_density!r}"
            )


DEFAULT_CONSTANTS = PhysicalConstants()
