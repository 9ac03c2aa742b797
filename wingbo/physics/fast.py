"""The fast cycle-mean scheme: the forces and powers of docs/model.md §4-§6 in *factored* form.

The reference path (``fields.wing_histories``) builds every force on every blade element at
every time node, as docs/model.md writes them. This module computes the same cycle means with a
fraction of the tensor passes, using two exact facts:

1. **Time-only factors leave the span integral.** Every term is a product of a function of
   time alone (phi', phi'', G', G'') and a field of (r, t) that depends on time only through
   gamma = theta_rm(r) G(t). So e.g. int rho_S c r phi' phi'' r dr = rho_S phi' phi'' int r^2 c dr.
   The span integrals of the remaining fields are batched matrix products
   ``(B x K x N) @ (B x N x P)`` with K span coefficients per field.
2. **The quarter-period mirror is a sign flip.** Under tau -> pi - tau, phi'' and G' change sign
   and everything else is even (docs/model.md §8). Each history is split into an even part E and an
   odd part O on quarter 1; quarter 2 is E - O. Only quarter 1 is evaluated.

Notation below (first half-stroke, phi' <= 0): s = sin gamma, c_ = cos gamma, so
sin theta_r = c_, cos theta_r = -s, AoA theta = pi/2 - gamma (theta_rm >= 0 for physically
meaningful designs). Equation tags refer to docs/model.md (this scheme: §12.5);
``tests/physics/test_symmetry.py`` checks this module against the reference path on the same
quadrature.

Shapes: per design ``B x 1 x 1``; span ``B x N x 1``; quarter-1 time ``B x 1 x P``;
fields ``B x N x P``; histories ``B x P``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from wingbo.constants import C_ROT, PhysicalConstants
from wingbo.physics.aero import ForceCoefficients, InflowSolution, force_coefficients, reynolds_number, solve_inflow
from wingbo.physics.components import Components
from wingbo.physics.fields import PHI_M_GUARD, WingDesign
from wingbo.physics.geometry import SpanGrid
from wingbo.physics.kinematics import flapping, pitch_amplitude, pitch_shape
from wingbo.physics.quadrature import GaussQuarterTime

__all__ = ["FastMeans", "fast_cycle_means"]


@dataclass(frozen=True)
class FastMeans:
    """Cycle means of one wing, ``B`` each: ``lift`` (vertical force components, N),
    ``flap``/``pitch`` (positive-part power means, W), ``inertial_net`` (plain mean of
    P_f,I + P_r,I, W), plus ``reynolds`` (``B``) and the inflow diagnostics."""

    lift: Components
    flap: Components
    pitch: Components
    inertial_net: Tensor
    reynolds: Tensor
    inflow: InflowSolution


def _integrals(field: Tensor, coefficients: list[Tensor]) -> list[Tensor]:
    """Span integrals int k_i(r) field(r, t) dr for span coefficients k_i (weights included),
    ``B x N x 1`` each: ``(k_i * field).sum over N`` -> histories ``B x P``. (A batched matmul
    ``(B x K x N) @ (B x N x P)`` gives the same numbers but is 1.5-2x slower for these tiny
    N = 6, P = 20 matrices on the CPU: measured.)"""
    return [(field * k).sum(-2) for k in coefficients]


def fast_cycle_means(design: WingDesign, span: SpanGrid, grid: GaussQuarterTime,
                     constants: PhysicalConstants, newton_min_iter: int = 3,
                     newton_max_iter: int = 40) -> FastMeans:
    """Cycle means on the Gauss quarter grid (``grid``), span rule ``span`` (Gauss in beta)."""
    rho, rho_s = constants.air_density, constants.wing_areal_density
    p = grid.sin_tau.shape[-1] // 2
    sin_t, cos_t = grid.sin_tau[..., :p], grid.cos_tau[..., :p]  # quarter 1
    plan = design.planform
    omega = design.omega
    reynolds = reynolds_number(design.phi_m, design.frequency, plan.r2, plan.mean_chord,
                               constants.air_density, constants.viscosity)
    coeffs: ForceCoefficients = force_coefficients(reynolds)

    # time-only factors, B x 1 x P -> B x P (quarter-1 values; accel and g1 are odd)
    flap = flapping(design.phi_m, omega, sin_t, cos_t)
    shape = pitch_shape(design.c_theta, omega, sin_t, cos_t)
    rate, accel = flap.rate.squeeze(-2), flap.accel.squeeze(-2)  # phi' (<= 0), phi''
    g1, g2 = shape.rate.squeeze(-2), shape.accel.squeeze(-2)  # G', G''
    rate2 = rate * rate

    # span-only factors, B x N x 1 (quadrature weights folded in)
    r, ch, w = span.radius, span.chord, span.weight
    th = pitch_amplitude(design.theta_root, design.theta_tip, span.u)  # theta_rm(r)
    rw, c2w = r * w, ch * ch * w
    rc2w, c3w = r * c2w, ch * c2w

    # fields of gamma = theta_rm G, B x N x P
    gamma = th * shape.value
    s, c_ = torch.sin(gamma), torch.cos(gamma)
    sc = s * c_
    cc = c_ * c_

    # ---- inflow (P13) and translational force (P14-P16) -------------------------------
    aoa = (0.5 * math.pi) - gamma
    kappa = ch / (8.0 * torch.clamp(design.phi_m, min=PHI_M_GUARD) * r)
    inflow = solve_inflow(aoa, c_, s, kappa, coeffs, newton_min_iter, newton_max_iter)
    # With lambda = tan psi = 2t/(1-t^2) and sec psi = (1+t^2)/(1-t^2), the root of (P13) gives
    # kappa (C_L cos psi - C_D sin psi) = sin^2 psi exactly, hence
    #   (C_L cos psi - C_D sin psi) sec^2 psi = lambda^2 / kappa                (vertical, P15)
    #   (C_L sin psi + C_D cos psi) sec^2 psi = lambda^3 / kappa + C_D sec^3 psi (horizontal, P14)
    # (the momentum balance itself); exact for values and, on the solution manifold, for gradients.
    t = inflow.half_tan
    t2 = t * t
    inv_den = 1.0 / (1.0 - t2)
    sec = (1.0 + t2) * inv_den
    lam = 2.0 * t * inv_den
    inv_kappa = 1.0 / kappa
    z_t = lam * lam * inv_kappa  # dF_T,zeta / (q_0 c), q_0 = rho/2 V_T^2
    cos2p = 2.0 / (sec * sec) - 1.0
    sin2p = 2.0 * lam / (sec * sec)
    cos2a = torch.addcmul((1.0 - 2.0 * cc) * cos2p, 2.0 * sc, sin2p)  # cos 2(theta - psi)
    cd = torch.addcmul(coeffs.drag_base + coeffs.drag_slope, coeffs.drag_slope, cos2a, value=-1.0)  # P12
    e_t = torch.addcmul(z_t * lam, cd, sec * sec * sec)  # -sign(phi') dF_T,eta / (q_0 c)
    arm = (0.82 / math.pi) * aoa + 0.05  # x_T / c (P32)
    m_t = arm * (z_t * s + e_t * c_)
    half_rho = 0.5 * rho
    (lift_t,) = _integrals(z_t, [r * rw * ch])
    (ift,) = _integrals(e_t, [r * r * rw * ch])
    (irt,) = _integrals(m_t, [th * r * rc2w])
    (irr,) = _integrals(arm, [th * th * rc2w * ch])
    lift_t = half_rho * rate2 * lift_t  # (P15, P41)
    flap_t = -half_rho * rate2 * rate * ift  # P_f,T = |phi'| r dF_T,eta r-weighted: even, >= 0 (P30)
    pitch_t = -half_rho * rate2 * g1 * irt  # P_r,T: odd (P31)
    # ---- rotational force (P21-P25): dF_R = rho C_Rot |phi'| r G' theta_rm c^2 --------------
    (ifr,) = _integrals(c_, [th * r * rc2w])
    flap_r = -(rho * C_ROT) * rate2 * g1 * ifr  # P_f,R: odd
    pitch_r = (rho * C_ROT) * (-rate) * g1 * g1 * irr  # P_r,R = x_R theta_r' dF_R >= 0: even
    # ---- added mass (P17-P20): dm_f = rho pi/4 c^2 cos g, a_n = phi'' r c_ + a0 -----------
    # a0 = c/2 (theta_rm G'' - phi'^2 s c_)
    ka = rho * 0.25 * math.pi
    (lam1,) = _integrals(sc, [th * c3w])
    lift_a = -0.5 * ka * (g2 * lam1 - rate2 * _integrals(sc * sc, [c3w])[0])  # even part (P20)
    ia3, ia4 = _integrals(cc * c_, [r * rc2w]) + _integrals(cc, [th * r * c3w])
    (ia5,) = _integrals(cc * sc, [r * c3w])
    flap_a_even = 0.5 * ka * rate * (g2 * ia4 - rate2 * ia5)
    flap_a_odd = ka * rate * accel * ia3
    ia6, ia7 = _integrals(c_, [th * th * c3w * ch]) + _integrals(sc * c_, [th * c3w * ch])
    pitch_a_even = 0.5 * ka * g1 * accel * ia4
    pitch_a_odd = 0.25 * ka * g1 * (g2 * ia6 - rate2 * ia7)
    # ---- wing inertia (P26-P29) --------------------------------------------------------
    j_s = _integrals(s, [c2w * th, rc2w, rc2w * th * th])
    j_c = _integrals(c_, [c2w * th * th, rc2w * th])
    k0 = (r * r * ch * w).sum(-2)  # int r^2 c dr, B x 1
    k1 = (th * th * c3w).sum(-2)  # int theta_rm^2 c^3 dr
    lift_i = -0.5 * rho_s * (g2 * j_s[0] + g1 * g1 * j_c[0])
    flap_i_even = 0.5 * rho_s * rate * (-rate2 * j_s[1] - g1 * g1 * j_s[2] + g2 * j_c[1])
    flap_i_odd = rho_s * rate * accel * k0
    pitch_i_even = 0.5 * rho_s * g1 * accel * j_c[1]
    pitch_i_odd = 0.25 * rho_s * g1 * (g2 * k1 - rate2 * lam1)

    # ---- cycle means ---------------------------------------------------------------------
    wq = grid.weight.squeeze(-2)  # B x P, Gauss weights in tau on quarter 1

    def mean_even(x: Tensor) -> Tensor:  # (1/pi) int_0^pi = (2/pi) int_0^{pi/2} of an even history
        return (x * wq).sum(-1) * (2.0 / math.pi)

    def mean_abs_odd(x: Tensor) -> Tensor:  # positive part of an odd, sign-definite history
        return (x.abs() * wq).sum(-1) / math.pi

    mixed = torch.stack([flap_a_even + flap_a_odd, flap_a_even - flap_a_odd,
                         pitch_a_even + pitch_a_odd, pitch_a_even - pitch_a_odd,
                         flap_i_even + flap_i_odd, flap_i_even - flap_i_odd,
                         pitch_i_even + pitch_i_odd, pitch_i_even - pitch_i_odd], dim=1)  # B x 8 x P
    pos = grid.positive_mean_quarters(mixed.reshape(mixed.shape[0], 4, 2 * p))  # B x 4
    zeros = torch.zeros_like(k0.squeeze(-1))
    return FastMeans(
        lift=Components(mean_even(lift_t), zeros, mean_even(lift_a), mean_even(lift_i)),
        flap=Components(mean_even(torch.clamp(flap_t, min=0.0)), mean_abs_odd(flap_r), pos[:, 0], pos[:, 2]),
        pitch=Components(mean_abs_odd(pitch_t), mean_even(torch.clamp(pitch_r, min=0.0)), pos[:, 1], pos[:, 3]),
        inertial_net=mean_even(flap_i_even + pitch_i_even),
        reynolds=reynolds.reshape(-1),
        inflow=inflow,
    )
