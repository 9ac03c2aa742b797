"""The named, unit-aware 8-D design space of the flapping wing (docs/model.md §1, §7).

Three coordinate systems, and this module owns the maps between them:

* **display units** -- what people read and write: mm, Hz, deg, and the dimensionless
  C_theta (columns ``r0_mm, L_mm, C_R_mm, f_hz, phi_m_deg, theta_root_deg,
  theta_tip_deg, c_theta``);
* **SI** -- what the physics computes in: m, Hz, rad;
* **the unit cube** -- what optimisers see: ``[0, 1]^8`` mapped affinely onto the box.

The box (``lower``/``upper``) limits the *optimisers*. The evaluator accepts any
*physically meaningful* design, also outside the box (``validate_physical``).

Bounds. ``TABLE1_SPACE`` holds the paper's Table 1 as printed (the default).
``ParameterSpace.from_body_mass(m, sigma)`` derives the L and C_R ranges from the paper's
body-mass scaling law (P34-P36): L_hat = 21.07 m^0.62 mm, S_hat = 133.42 m^1.15 mm^2,
C_R_hat = 4 S_hat / (pi L_hat), each +- sigma. Note (docs/model.md A15): for m = 30 g, sigma = 0.2
the law gives L in [138.9, 208.3] mm, while Table 1 prints [78.9, 188.3] mm; the C_R range
[39.1, 58.7] mm agrees with the law. We keep the printed Table 1 as the default because the
paper's optimiser evidently ran on it (its optimum L = 179.81 mm, and it is the box the
paper's results refer to); the scaling-law box is one call away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Iterable, Mapping, Sequence

import numpy as np
import torch
from torch import Tensor

from wingbo.constants import DEG
from wingbo.errors import DesignError

__all__ = [
    "Parameter",
    "ParameterSpace",
    "TABLE1_SPACE",
    "PAPER_OPTIMUM",
    "COLUMNS",
    "scaling_law",
    "DesignError",
]


@dataclass(frozen=True)
class Parameter:
    """One design variable.

    Attributes:
        name: short identifier (``"L"``).
        column: display-unit column name (``"L_mm"``).
        unit: display unit (``"mm"``); ``""`` for dimensionless.
        si_scale: multiply a display value by this to get SI.
        lower, upper: box bounds in display units.
        description: one line for tables and ``--help``.
        phys_min, phys_max: the physically meaningful range in display units.
        min_inclusive: whether ``phys_min`` itself is meaningful (False for lengths
            that must be strictly positive).
    """

    name: str
    column: str
    unit: str
    si_scale: float
    lower: float
    upper: float
    description: str
    phys_min: float = 0.0
    phys_max: float = math.inf
    min_inclusive: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lower) and math.isfinite(self.upper) and self.lower < self.upper):
            raise ValueError(f"parameter {self.name}: need finite lower < upper, got [{self.lower}, {self.upper}]")

    @property
    def span(self) -> float:
        return self.upper - self.lower


# Physical limits: lengths and chord > 0 (r0 >= 0), frequency, amplitudes and C_theta >= 0,
# angles at most 90 deg (a pitch amplitude above 90 deg turns the leading edge backwards,
# and a flapping half-amplitude above 90 deg sweeps through the body).
_TABLE1 = (
    Parameter("r0", "r0_mm", "mm", 1e-3, 0.0, 100.0, "root offset from the flapping axis"),
    Parameter("L", "L_mm", "mm", 1e-3, 78.9, 188.3, "wing length (span)", min_inclusive=False),
    Parameter("C_R", "C_R_mm", "mm", 1e-3, 39.1, 58.7, "root chord", min_inclusive=False),
    Parameter("f", "f_hz", "Hz", 1.0, 0.0, 30.0, "flapping frequency"),
    Parameter("phi_m", "phi_m_deg", "deg", DEG, 0.0, 90.0, "flapping amplitude", phys_max=90.0),
    Parameter("theta_root", "theta_root_deg", "deg", DEG, 0.0, 90.0, "pitch amplitude at the root", phys_max=90.0),
    Parameter("theta_tip", "theta_tip_deg", "deg", DEG, 0.0, 90.0, "pitch amplitude at the tip", phys_max=90.0),
    Parameter("c_theta", "c_theta", "", 1.0, 0.0, 5.0, "pitch-reversal shape factor C_theta (0 = sinusoidal)"),
)

COLUMNS: tuple[str, ...] = tuple(p.column for p in _TABLE1)
"""Display-unit column names, in design-vector order."""

PAPER_OPTIMUM: tuple[float, ...] = (72.27, 179.81, 51.95, 6.54, 65.88, 39.01, 75.96, 3.18)
"""The paper's Table 2 design, display units, design-vector order (docs/model.md §1)."""


def scaling_law(mass_g: float) -> dict[str, float]:
    """Body-mass scaling law (P34-P36), m in grams -> lengths in mm, area in mm^2.

    Returns ``{"L": L_hat, "S": S_hat, "C_R": C_R_hat}`` with C_R_hat = 4 S_hat / (pi L_hat).
    """
    if not (math.isfinite(mass_g) and mass_g > 0):
        raise ValueError(f"body mass must be finite and > 0 g, got {mass_g!r}")
    length = 21.07 * mass_g**0.62
    area = 133.42 * mass_g**1.15
    return {"L": length, "S": area, "C_R": 4.0 * area / (math.pi * length)}


@dataclass(frozen=True)
class ParameterSpace:
    """An ordered box of named parameters with unit-aware maps.

    Shapes: every map takes ``... x d`` and returns ``... x d`` (any leading batch shape).
    """

    parameters: tuple[Parameter, ...]
    label: str = "table1"

    # ---------------------------------------------------------------- construction
    @classmethod
    def table1(cls) -> "ParameterSpace":
        """The paper's Table 1 box as printed (the default)."""
        return cls(_TABLE1, "table1")

    @classmethod
    def from_body_mass(cls, mass_g: float = 30.0, sigma: float = 0.2) -> "ParameterSpace":
        """Table 1 with L and C_R replaced by the scaling-law box +- sigma (P34-P36)."""
        if not (math.isfinite(sigma) and 0 < sigma < 1):
            raise ValueError(f"sigma must lie in (0, 1), got {sigma!r}")
        law = scaling_law(mass_g)
        new = []
        for p in _TABLE1:
            if p.name in ("L", "C_R"):
                centre = law[p.name]
                p = replace(p, lower=centre * (1 - sigma), upper=centre * (1 + sigma))
            new.append(p)
        return cls(tuple(new), f"scaling-law(m={mass_g:g} g, sigma={sigma:g})")

    def with_bounds(self, **bounds: tuple[float, float]) -> "ParameterSpace":
        """A copy with some bounds replaced, e.g. ``space.with_bounds(f=(1, 30))``."""
        unknown = set(bounds) - set(self.names)
        if unknown:
            raise KeyError(f"unknown parameter(s) {sorted(unknown)}; known: {list(self.names)}")
        new = tuple(replace(p, lower=float(bounds[p.name][0]), upper=float(bounds[p.name][1]))
                    if p.name in bounds else p for p in self.parameters)
        return ParameterSpace(new, self.label + "+custom")

    # ---------------------------------------------------------------- properties
    @property
    def dim(self) -> int:
        return len(self.parameters)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(p.column for p in self.parameters)

    def bounds(self, dtype: torch.dtype = torch.float64, device=None) -> Tensor:
        """``2 x d`` tensor of [lower; upper] in display units."""
        return torch.tensor([[p.lower for p in self.parameters], [p.upper for p in self.parameters]],
                            dtype=dtype, device=device)

    def _vec(self, attr: str, like: Tensor) -> Tensor:
        return torch.tensor([getattr(p, attr) for p in self.parameters], dtype=like.dtype, device=like.device)

    # ---------------------------------------------------------------- maps
    def to_si(self, x_display: Tensor) -> Tensor:
        """Display units -> SI. ``... x d`` -> ``... x d``."""
        return x_display * self._vec("si_scale", x_display)

    def from_si(self, x_si: Tensor) -> Tensor:
        """SI -> display units."""
        return x_si / self._vec("si_scale", x_si)

    def from_unit(self, u: Tensor) -> Tensor:
        """Unit cube -> display units (affine onto the box)."""
        lo, hi = self._vec("lower", u), self._vec("upper", u)
        return lo + (hi - lo) * u

    def to_unit(self, x_display: Tensor) -> Tensor:
        """Display units -> unit cube (values outside [0, 1] mean outside the box)."""
        lo, hi = self._vec("lower", x_display), self._vec("upper", x_display)
        return (x_display - lo) / (hi - lo)

    def in_bounds(self, x_display: Tensor, atol: float = 1e-9) -> Tensor:
        """``...`` bool: whether each design lies inside the box (display units)."""
        lo, hi = self._vec("lower", x_display), self._vec("upper", x_display)
        tol = atol * (hi - lo)
        return ((x_display >= lo - tol) & (x_display <= hi + tol)).all(dim=-1)

    # ---------------------------------------------------------------- validation
    def check_shape(self, x: Tensor) -> None:
        if not isinstance(x, Tensor):
            raise TypeError(f"designs must be a torch.Tensor, got {type(x).__name__}")
        if x.ndim < 1 or x.shape[-1] != self.dim:
            raise DesignError(
                f"designs must have shape (..., {self.dim}) with columns {list(self.columns)}, got {tuple(x.shape)}")
        if not x.is_floating_point():
            raise TypeError(f"designs must be a floating-point tensor, got {x.dtype}")
        if x.dtype in (torch.float16, torch.bfloat16):  # refused, not upcast: the caller chose the precision
            raise TypeError(f"designs in {x.dtype} are not supported: half precision puts the lift about 3 % off; "
                            "pass float32 or float64 (designs.double())")

    def physical_problems(self, x_display: Tensor) -> list[str]:
        """One message per design (``... x d`` flattened to rows): '' when the design is
        physically meaningful, else what is wrong with its first offending variable."""
        self.check_shape(x_display)
        flat = x_display.detach().reshape(-1, self.dim).cpu().double()
        bad_nonfinite = ~torch.isfinite(flat)
        lo = torch.tensor([p.phys_min for p in self.parameters], dtype=torch.float64)
        hi = torch.tensor([p.phys_max for p in self.parameters], dtype=torch.float64)
        strict = torch.tensor([not p.min_inclusive for p in self.parameters])
        below = torch.where(strict, flat <= lo, flat < lo)
        above = flat > hi
        bad = bad_nonfinite | below | above
        out = [""] * flat.shape[0]
        for row in torch.nonzero(bad.any(-1)).reshape(-1).tolist():
            col = int(torch.nonzero(bad[row])[0])
            p = self.parameters[col]
            value = float(flat[row, col])
            unit = (" " + p.unit) if p.unit else ""
            if bad_nonfinite[row, col]:
                why = "is not a finite number"
            elif below[row, col]:
                why = f"must be {'>' if strict[col] else '>='} {p.phys_min:g}{unit}"
            else:
                why = f"must be <= {p.phys_max:g}{unit}"
            out[row] = f"{p.column} = {value!r} {why} ({p.description})"
        return out

    def validate_physical(self, x_display: Tensor) -> None:
        """Raise ``DesignError`` naming the first row (0-based, rows of the flattened batch),
        column and value that is NaN, inf or outside the physically meaningful range.
        ``x_display``: ``... x d``."""
        for row, problem in enumerate(self.physical_problems(x_display)):
            if problem:
                raise DesignError(f"row {row}: {problem}")

    # ---------------------------------------------------------------- tables
    def as_table(self) -> str:
        """Human-readable table of the box."""
        lines = [f"{'variable':<16}{'unit':<6}{'lower':>10}{'upper':>10}  description"]
        for p in self.parameters:
            lines.append(f"{p.column:<16}{p.unit or '-':<6}{p.lower:>10.4g}{p.upper:>10.4g}  {p.description}")
        return "\n".join(lines)

    def rows_to_tensor(self, rows: Iterable[Sequence[float]] | np.ndarray, dtype=torch.float64) -> Tensor:
        return torch.as_tensor(np.asarray(rows, dtype=float), dtype=dtype)

    def columns_to_dict(self, x_display: Tensor) -> dict[str, np.ndarray]:
        """``n x d`` display-unit tensor -> ``{column: n-array}``."""
        arr = x_display.detach().reshape(-1, self.dim).cpu().double().numpy()
        return {c: arr[:, j] for j, c in enumerate(self.columns)}

    def dict_to_tensor(self, columns: Mapping[str, Sequence[float]], dtype=torch.float64) -> Tensor:
        missing = [c for c in self.columns if c not in columns]
        if missing:
            raise KeyError(f"missing column(s) {missing}")
        return torch.as_tensor(np.stack([np.asarray(columns[c], dtype=float) for c in self.columns], -1), dtype=dtype)


TABLE1_SPACE = ParameterSpace.table1()
