"""Flapping and pitching kinematics with analytic time derivatives (docs/model.md §3, P3-P5).

Time enters only through ``sin(tau)`` and ``cos(tau)``, tau = 2 pi f t, so the quarter-period
mirror (tau -> pi - tau) is exact in floating point: the mirrored grid reuses sin and
negates cos.

Shapes: per-design ``B x 1 x 1``; time ``B x 1 x M``; span ``B x N x 1``; fields ``B x N x M``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["Flapping", "PitchShape", "flapping", "pitch_shape", "pitch_amplitude", "SMALL_C_THETA"]

SMALL_C_THETA = 1e-4
"""Below this C_theta the pitch shape uses its Taylor series (error O(C^4) < 1e-16), which
is exact at C_theta = 0 (G = sin) and has finite gradients there."""


@dataclass(frozen=True)
class Flapping:
    """phi, dphi/dt, d2phi/dt2 (P3) [rad, rad/s, rad/s^2], ``B x 1 x M``."""

    phi: Tensor
    rate: Tensor
    accel: Tensor


def flapping(phi_m: Tensor, omega: Tensor, sin_tau: Tensor, cos_tau: Tensor) -> Flapping:
    """phi = phi_m cos(wt), phi' = -w phi_m sin(wt), phi'' = -w^2 phi_m cos(wt)  (P3)."""
    amp_rate = omega * phi_m
    return Flapping(phi=phi_m * cos_tau, rate=-amp_rate * sin_tau, accel=-(omega * amp_rate) * cos_tau)


@dataclass(frozen=True)
class PitchShape:
    """G(t) and its derivatives (P4), ``B x 1 x M``; theta_r = pi/2 + theta_rm(r) G."""

    value: Tensor
    rate: Tensor
    accel: Tensor


def pitch_shape(c_theta: Tensor, omega: Tensor, sin_tau: Tensor, cos_tau: Tensor) -> PitchShape:
    """G = tanh(C sin wt)/tanh C and its analytic derivatives (P4, docs/model.md §3):

    G'  = C w cos(wt) sech^2(w_) / tanh C,
    G'' = C w^2 sech^2(w_) / tanh C * (-sin wt - 2 C cos^2(wt) tanh w_),  w_ = C sin wt.

    As C -> 0, G -> sin(wt). The only singular factor is C / tanh C, and G itself; both use
    their series below ``SMALL_C_THETA`` (the clamped exact branch keeps gradients finite).
    """
    small = c_theta < SMALL_C_THETA
    c_safe = torch.clamp(c_theta, min=SMALL_C_THETA)
    tanh_c = torch.tanh(c_safe)
    c2 = c_theta * c_theta
    ratio = torch.where(small, 1.0 + c2 / 3.0, c_safe / tanh_c)  # C / tanh C
    arg = c_theta * sin_tau
    th = torch.tanh(arg)
    sech2 = 1.0 - th * th
    value = torch.where(small, sin_tau + (c2 / 3.0) * sin_tau * (1.0 - sin_tau * sin_tau),
                        torch.tanh(c_safe * sin_tau) / tanh_c)
    k1 = ratio * omega * sech2
    rate = k1 * cos_tau
    accel = (k1 * omega) * (-sin_tau - 2.0 * c_theta * cos_tau * cos_tau * th)
    return PitchShape(value=value, rate=rate, accel=accel)


def pitch_amplitude(theta_root: Tensor, theta_tip: Tensor, u: Tensor) -> Tensor:
    """theta_rm(r) = theta_rm,r + (theta_rm,t - theta_rm,r) (r - r0)/L  (P5, A3) [rad].

    ``theta_root``, ``theta_tip``: ``B x 1 x 1``; ``u = (r - r0)/L``: ``B x N x 1``.
    """
    return theta_root + (theta_tip - theta_root) * u
