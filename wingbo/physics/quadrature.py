"""Time quadrature over one flapping period: cycle means and positive-part means (docs/model.md §8).

Two rules share one interface (``sin_tau``/``cos_tau`` nodes ``B x 1 x M``, ``mean`` and
``positive_mean`` of span-integrated histories ``B x M`` -> ``B``):

* ``MidpointTime`` -- M samples t_k = (k + 1/2) T / M over the full period, arithmetic means
  and pointwise positive parts. The transparent reference (docs/model.md §8).
* ``GaussQuarterTime`` -- the fast rule. Every zeta-force and power history is T/2-periodic
  and the quarter-period mirror tau -> pi - tau maps the first quarter onto the second
  exactly (docs/model.md §8), so nodes are placed on the first quarter only: two Gauss-Legendre
  panels split at tau_s = min(pi/4, arcsin(1.5 / C_theta)), which isolates the fast pitch
  reversal. The node list is [quarter 1 | its mirror in quarter 2]; the mirror reuses sin
  and negates cos, and the inflow is solved on quarter 1 only (theta is even about T/4).

Positive parts (P48) are where a smooth rule alone fails: a component that changes sign
inside a panel has a kink. ``GaussQuarterTime.positive_mean_quarters`` treats each panel's
Gauss values as its interpolating polynomial, integrates it exactly over the node segments
where it keeps one sign, and refines only the few node segments where it changes sign
(local cubics with the crossing located by Newton steps). The translational and rotational
components keep one sign per quarter (docs/model.md §8), so the fast scheme takes their positive
parts exactly from the Gauss values; only the added-mass and inertial powers cross zero.
Hand-written because no library integrates positive parts of batched interpolants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch
from torch import Tensor

from wingbo.physics.geometry import gauss_legendre_np
from wingbo.physics.compile_support import compile_excluded

__all__ = ["MidpointTime", "GaussQuarterTime", "UniformTime", "crossing_area_cubic"]

HALF_PI = 0.5 * math.pi


@lru_cache(maxsize=32)
def _barycentric_weights_np(n_nodes: int) -> np.ndarray:
    """Barycentric weights 1 / prod_{k != j} (x_j - x_k) of the Gauss nodes, scaled by a
    constant (irrelevant in the barycentric formula) to avoid overflow for large n."""
    x, _ = gauss_legendre_np(n_nodes)
    diff = x[:, None] - x[None, :]
    np.fill_diagonal(diff, 1.0)
    log_abs = np.log(np.abs(diff)).sum(axis=1)
    sign = np.prod(np.sign(diff), axis=1)
    return sign * np.exp(-(log_abs - log_abs.mean()))


def _barycentric_np(n_nodes: int, points: np.ndarray) -> np.ndarray:
    """``len(points) x n_nodes``: values at ``points`` of the Lagrange basis on the Gauss nodes."""
    x, _ = gauss_legendre_np(n_nodes)
    bw = _barycentric_weights_np(n_nodes)
    diff = points[:, None] - x[None, :]
    exact = np.isclose(diff, 0.0, atol=1e-15)
    diff[exact] = 1.0
    terms = bw[None, :] / diff
    mat = terms / terms.sum(axis=1, keepdims=True)
    rows = exact.any(axis=1)
    mat[rows] = exact[rows].astype(float)
    return mat


@lru_cache(maxsize=32)
def _panel_rules_np(n_nodes: int, n_sub: int) -> tuple[np.ndarray, ...]:
    """Fixed linear maps of a panel's Gauss values (reference coordinate x in [-1, 1]).

    The panel splits into n + 1 *node segments* [-1, x_1], [x_1, x_2], ..., [x_n, 1].
    Returns:
        ends: ``2 x n``, interpolant at x = -1 and x = 1;
        seg_int: ``(n+1) x n``, exact integral of the interpolant over each node segment;
        sub: ``(n+1) x (n_sub+3) x n``, interpolant at the n_sub + 1 equispaced points of each
            node segment plus one point beyond each end (for the four-point rule);
        sub_h: ``n+1``, the sub-segment length of each node segment.
    """
    x, _ = gauss_legendre_np(n_nodes)
    edges = np.concatenate([[-1.0], x, [1.0]])
    ends = _barycentric_np(n_nodes, np.array([-1.0, 1.0]))
    gx, gw = gauss_legendre_np(n_nodes)  # exact for the degree n-1 interpolant
    seg_int = np.zeros((n_nodes + 1, n_nodes))
    sub = np.zeros((n_nodes + 1, n_sub + 3, n_nodes))
    sub_h = np.zeros(n_nodes + 1)
    for k in range(n_nodes + 1):
        a, b = edges[k], edges[k + 1]
        pts = 0.5 * (a + b) + 0.5 * (b - a) * gx
        seg_int[k] = 0.5 * (b - a) * (gw @ _barycentric_np(n_nodes, pts))
        h = (b - a) / n_sub
        sub[k] = _barycentric_np(n_nodes, a + h * np.arange(-1, n_sub + 2))
        sub_h[k] = h
    return ends, seg_int, sub, sub_h


def crossing_area_cubic(ym: Tensor, y0: Tensor, y1: Tensor, y2: Tensor, newton_steps: int = 2) -> Tensor:
    """Integral over the unit segment [0, 1] of max(p, 0), where p is the cubic through the
    values ``ym, y0, y1, y2`` at s = -1, 0, 1, 2 and y0, y1 have opposite signs (other
    entries give finite, meaningless values, so the function is safe inside ``torch.where``).

    The crossing is the linear one refined by Newton steps on the cubic; the positive side
    is integrated exactly. O(h^4) per segment (the linear rule is O(h^3)).
    """
    b = -ym / 3.0 - 0.5 * y0 + y1 - y2 / 6.0
    c = 0.5 * ym - y0 + 0.5 * y1
    d = (y2 - ym) / 6.0 + 0.5 * (y0 - y1)
    gap = y0 - y1
    s = torch.clamp(y0 / torch.where(gap != 0.0, gap, torch.ones_like(gap)), 0.0, 1.0)
    for _ in range(newton_steps):
        p = y0 + s * (b + s * (c + s * d))
        dp = b + s * (2.0 * c + 3.0 * d * s)
        dp = torch.where(dp.abs() > 1e-300, dp, torch.ones_like(dp))
        s = torch.clamp(s - p / dp, 0.0, 1.0)
    at_root = s * (y0 + s * (0.5 * b + s * (c / 3.0 + 0.25 * d * s)))  # int_0^s p
    full = y0 + 0.5 * b + c / 3.0 + 0.25 * d
    return torch.where(y0 > 0.0, at_root, full - at_root)


@dataclass(frozen=True)
class MidpointTime:
    """t_k = (k + 1/2) T / M, k = 0..M-1, over the full period (docs/model.md §8)."""

    sin_tau: Tensor
    cos_tau: Tensor
    mirrored: bool = False

    @classmethod
    def build(cls, n_time: int, like: Tensor) -> "MidpointTime":
        if n_time < 2 or n_time % 2:
            raise ValueError(f"midpoint rule needs an even n_time >= 2, got {n_time}")
        tau = (2.0 * math.pi) * (torch.arange(n_time, dtype=like.dtype, device=like.device) + 0.5) / n_time
        return cls(torch.sin(tau).reshape(1, 1, -1), torch.cos(tau).reshape(1, 1, -1))

    def mean(self, x: Tensor) -> Tensor:
        return x.mean(-1)

    def positive_mean(self, x: Tensor) -> Tensor:
        return torch.clamp(x, min=0.0).mean(-1)


@dataclass(frozen=True)
class UniformTime:
    """t_k = k T / M, k = 0..M (endpoints included): for plotting histories only."""

    tau: Tensor
    sin_tau: Tensor
    cos_tau: Tensor
    mirrored: bool = False

    @classmethod
    def build(cls, n_time: int, like: Tensor) -> "UniformTime":
        if n_time < 2:
            raise ValueError(f"need n_time >= 2 samples per period, got {n_time}")
        tau = torch.linspace(0.0, 2.0 * math.pi, n_time + 1, dtype=like.dtype, device=like.device)
        s, c = torch.sin(tau), torch.cos(tau)
        # exact zeros at the reversals and mid-strokes keep sign(phi') clean at t = 0, T/2, T
        s = torch.where(s.abs() < 1e-15, torch.zeros_like(s), s)
        c = torch.where(c.abs() < 1e-15, torch.zeros_like(c), c)
        return cls(tau.reshape(1, 1, -1), s.reshape(1, 1, -1), c.reshape(1, 1, -1))

    def mean(self, x: Tensor) -> Tensor:
        return x[..., :-1].mean(-1)

    def positive_mean(self, x: Tensor) -> Tensor:
        return torch.clamp(x[..., :-1], min=0.0).mean(-1)


@dataclass(frozen=True)
class GaussQuarterTime:
    """Two Gauss panels on the first quarter period plus their exact mirror (docs/model.md §8).

    Nodes ``B x 1 x 2P`` with P = 2 n: [panel 1 | panel 2 | mirror of both]. ``weight``
    (``B x 1 x P``) are the Gauss weights in tau on quarter 1; the half-period mean of x is
    sum(w (x_q1 + x_q2)) / pi.
    """

    sin_tau: Tensor
    cos_tau: Tensor
    weight: Tensor
    half_width: Tensor  # B x 2: (b - a)/2 of each panel, in tau
    n_per_panel: int
    n_fine: int
    mirrored: bool = True

    @classmethod
    def build(cls, c_theta: Tensor, n_time: int, n_fine: int = 32) -> "GaussQuarterTime":
        """``c_theta``: ``B x 1 x 1``; ``n_time`` nodes per quarter (even: two panels)."""
        if n_time < 2 or n_time % 2:
            raise ValueError(f"Gauss rule needs an even n_time >= 2 (two panels), got {n_time}")
        if n_fine < 1:
            raise ValueError(f"n_fine must be >= 1, got {n_fine}")
        n = n_time // 2
        x_np, w_np = gauss_legendre_np(n)
        x = torch.as_tensor(x_np, dtype=c_theta.dtype, device=c_theta.device).reshape(1, 1, n)
        w = torch.as_tensor(w_np, dtype=c_theta.dtype, device=c_theta.device).reshape(1, 1, n)
        # split point; arcsin's argument is clamped below 1 so its gradient stays finite
        arg = torch.clamp(1.5 / torch.clamp(c_theta, min=1e-12), max=math.sqrt(0.5))
        split = torch.arcsin(arg)
        h1 = 0.5 * split
        h2 = 0.5 * (HALF_PI - split)
        tau = torch.cat([h1 * (x + 1.0), split + h2 * (x + 1.0)], dim=-1)
        weight = torch.cat([h1 * w, h2 * w], dim=-1)
        s, c = torch.sin(tau), torch.cos(tau)
        return cls(sin_tau=torch.cat([s, s], -1), cos_tau=torch.cat([c, -c], -1), weight=weight,
                   half_width=torch.cat([h1, h2], -1).reshape(-1, 2), n_per_panel=n, n_fine=n_fine)

    def _weights(self) -> Tensor:
        return self.weight.reshape(self.weight.shape[0], -1)

    def mean(self, x: Tensor) -> Tensor:
        """Cycle mean of a T/2-periodic history ``B x 2P`` -> ``B``."""
        p = x.shape[-1] // 2
        return ((x[..., :p] + x[..., p:]) * self._weights()).sum(-1) / math.pi

    def positive_mean(self, x: Tensor) -> Tensor:
        """Cycle mean of max(x, 0) for a T/2-periodic history ``B x 2P`` -> ``B``."""
        return self.positive_mean_quarters(x.unsqueeze(1)).squeeze(1)

    @compile_excluded  # data-dependent gathers: would recompile for every batch under torch.compile
    def positive_mean_quarters(self, x: Tensor) -> Tensor:
        """Cycle means of max(x, 0) for C T/2-periodic histories ``B x C x 2P`` -> ``B x C``.

        Each panel's Gauss values define its interpolating polynomial p. The panel splits
        into node segments (between consecutive Gauss nodes and the panel ends). Where p has
        the same sign at both ends of a node segment, its exact integral counts (or not).
        Only the node segments where p changes sign are gathered; there p is evaluated at
        ``n_fine`` sub-segments, and the positive side of each sub-segment's local cubic is
        integrated exactly (``crossing_area_cubic``), the rest by the four-point rule. One
        known blind spot: two crossings between the same two Gauss nodes (a dip of p below
        zero and back) are missed; such a dip's area is below the rule's own error scale.
        """
        n, m = self.n_per_panel, self.n_fine
        batch, n_comp = x.shape[0], x.shape[1]
        panels = x.reshape(-1, n)  # (B C 2 2) x n: component, quarter, panel
        _, seg_np, sub_np, h_np = _panel_rules_np(n, m)
        to = dict(dtype=x.dtype, device=x.device)
        seg = panels @ torch.as_tensor(seg_np, **to).T  # .. x (n+1)
        # Signs are read at the Gauss nodes only: each end segment takes the sign of its
        # node. Histories that vanish at a panel end (every power does at reversal or at
        # mid-stroke) would otherwise show spurious end crossings from the interpolant's
        # rounding-level excursion; a real crossing inside an end segment (length ~ 1/n^2)
        # is below the rule's error.
        v = torch.cat([panels[:, :1], panels, panels[:, -1:]], dim=-1)
        v0, v1 = v[:, :-1], v[:, 1:]
        cross = (v0 * v1) < 0.0
        pos = (seg * (~cross & ((v0 + v1) > 0.0))).sum(-1)
        rows, k = torch.nonzero(cross, as_tuple=True)
        if rows.numel():
            # the interpolant at the sub-grid of each crossing node segment (fixed linear maps)
            # (all node segments' maps in one GEMM, then the crossing segment's block per row:
            # cheaper than gathering an (m+3) x n matrix per row)
            sub_all = torch.as_tensor(sub_np.reshape(-1, n), **to)  # ((n+1)(m+3)) x n
            y_all = (panels[rows] @ sub_all.T).reshape(rows.shape[0], n + 1, m + 3)
            y = y_all[torch.arange(rows.shape[0], device=x.device), k]  # R x (m+3)
            ym, y0, y1, y2 = y[:, :-3], y[:, 1:-2], y[:, 2:-1], y[:, 3:]
            # four-point rule on every sub-segment, with the positive part where it keeps one sign
            four_point = (-ym + 13.0 * y0 + 13.0 * y1 - y2) / 24.0
            sub_cross = (y0 * y1) < 0.0
            area = torch.where(sub_cross | (y0 + y1 <= 0.0), torch.zeros_like(y0), four_point)
            # exact positive side of the local cubic, only on the sub-segments that cross
            ci, cj = torch.nonzero(sub_cross, as_tuple=True)
            if ci.numel():
                area = area.index_put((ci, cj), crossing_area_cubic(ym[ci, cj], y0[ci, cj], y1[ci, cj], y2[ci, cj]))
            area = area.sum(-1) * torch.as_tensor(h_np, **to)[k]
            pos = pos.index_add(0, rows, area)
        pos = pos.reshape(batch, n_comp, 2, 2)  # reference coordinates
        return (pos * self.half_width.reshape(batch, 1, 1, 2)).sum((-1, -2)) / math.pi
