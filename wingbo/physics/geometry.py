"""Planform of the quarter-elliptic wing (docs/model.md §2, P1-P2) and span quadrature grids.

Shapes: per-design scalars are ``B x 1 x 1``; span data ``B x N x 1``. SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch
from torch import Tensor

__all__ = ["Planform", "SpanGrid", "span_grid", "gauss_legendre", "gauss_legendre_np"]


@lru_cache(maxsize=64)
def gauss_legendre_np(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    return x, w


def gauss_legendre(n: int, dtype: torch.dtype, device) -> tuple[Tensor, Tensor]:
    """Gauss-Legendre nodes and weights on [-1, 1] (``n`` each)."""
    if n < 1:
        raise ValueError(f"need at least one Gauss node, got {n}")
    x, w = gauss_legendre_np(n)
    return (torch.as_tensor(x, dtype=dtype, device=device), torch.as_tensor(w, dtype=dtype, device=device))


@dataclass(frozen=True)
class Planform:
    """Quarter-ellipse planform, per design ``B x 1 x 1``, SI.

    c(r) = C_R sqrt(1 - u^2), u = (r - r0)/L in [0, 1]  (P1).
    """

    root_offset: Tensor  # r0 [m]
    length: Tensor  # L [m]
    root_chord: Tensor  # C_R [m]

    @property
    def mean_chord(self) -> Tensor:
        """c_bar = pi C_R / 4 [m] (P1)."""
        return 0.25 * math.pi * self.root_chord

    @property
    def area(self) -> Tensor:
        """S = L c_bar [m^2]."""
        return self.length * self.mean_chord

    @property
    def aspect_ratio(self) -> Tensor:
        """AR = L / c_bar [-]."""
        return self.length / self.mean_chord

    @property
    def r2(self) -> Tensor:
        """Radius of the second moment of area, closed form (P2) [m]:
        R2 = sqrt(r0^2 + 8/(3 pi) r0 L + L^2/4)."""
        r0, L = self.root_offset, self.length
        return torch.sqrt(r0 * r0 + (8.0 / (3.0 * math.pi)) * r0 * L + 0.25 * L * L)


@dataclass(frozen=True)
class SpanGrid:
    """Blade-element quadrature over the span, ``B x N x 1`` each.

    ``sum(f(r) * weight, dim=-2)`` approximates the span integral of f(r) dr.
    ``u = (r - r0)/L`` in (0, 1).
    """

    u: Tensor
    radius: Tensor
    chord: Tensor
    weight: Tensor

    @property
    def n(self) -> int:
        return self.u.shape[-2]


def span_grid(planform: Planform, n: int, rule: str = "gauss") -> SpanGrid:
    """Span quadrature with ``n`` elements.

    ``rule="gauss"``: Gauss-Legendre in beta with r = r0 + L sin(beta), beta in [0, pi/2].
    Then c dr = C_R L cos^2(beta) d beta: the square-root tip of the chord becomes a smooth
    integrand, so the rule converges spectrally (docs/model.md §8, "sine" substitution, with Gauss
    nodes instead of midpoints).

    ``rule="midpoint"``: N equal elements, r_i = r0 + L (i + 1/2)/N, dr = L/N (docs/model.md §8);
    the transparent reference, O(N^-1.5) because of the square-root tip.
    """
    like = planform.length
    if rule == "gauss":
        x, w = gauss_legendre(n, like.dtype, like.device)
        beta = (0.25 * math.pi) * (x + 1.0)
        u = torch.sin(beta).reshape(1, n, 1)
        cos_b = torch.cos(beta).reshape(1, n, 1)
        chord = planform.root_chord * cos_b
        weight = planform.length * cos_b * (0.25 * math.pi) * w.reshape(1, n, 1)
    elif rule == "midpoint":
        u = ((torch.arange(n, dtype=like.dtype, device=like.device) + 0.5) / n).reshape(1, n, 1)
        chord = planform.root_chord * torch.sqrt(1.0 - u * u)
        weight = (planform.length / n).expand(-1, n, -1)
    else:
        raise ValueError(f"unknown span rule {rule!r}; use 'gauss' or 'midpoint'")
    radius = planform.root_offset + planform.length * u
    batch = planform.length.shape[0]
    return SpanGrid(u=u.expand(batch, n, 1), radius=radius, chord=chord, weight=weight)
