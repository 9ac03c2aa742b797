"""Assemble the blade-element state and the span-integrated force and power histories.

One function, ``wing_histories``, does the physics for any time grid: the evaluator's
schemes differ only in their span and time quadratures (``geometry.span_grid``,
``quadrature``). Shapes: per-design ``B x 1 x 1``, span ``B x N x 1``, time ``B x 1 x M``,
fields ``B x N x M``, histories ``B x M``. SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from wingbo.constants import PhysicalConstants
from wingbo.physics.aero import ForceCoefficients, InflowSolution, force_coefficients, reynolds_number, solve_inflow
from wingbo.physics.components import Components
from wingbo.physics.forces import ElementState, added_mass_force, inertial_force, rotational_force, translational_force
from wingbo.physics.geometry import Planform, SpanGrid
from wingbo.physics.kinematics import flapping, pitch_amplitude, pitch_shape
from wingbo.physics.power import flapping_power, pitching_power

__all__ = ["WingDesign", "WingHistories", "wing_histories", "PHI_M_GUARD"]

PHI_M_GUARD = 1e-9
"""phi_m >= 1e-9 rad inside kappa = c / (8 phi_m r) (docs/model.md §8, §12.7); the translational
force that kappa feeds vanishes with phi_m anyway (V_T = 0)."""


@dataclass(frozen=True)
class WingDesign:
    """One design per batch row, SI, each ``B x 1 x 1``."""

    root_offset: Tensor
    length: Tensor
    root_chord: Tensor
    frequency: Tensor
    phi_m: Tensor
    theta_root: Tensor
    theta_tip: Tensor
    c_theta: Tensor

    @classmethod
    def from_si(cls, x_si: Tensor) -> "WingDesign":
        """``B x 8`` SI tensor in design-vector order -> per-design ``B x 1 x 1`` fields."""
        cols = x_si.unsqueeze(-1).unsqueeze(-1).unbind(-3)
        return cls(*cols)

    @property
    def planform(self) -> Planform:
        return Planform(self.root_offset, self.length, self.root_chord)

    @property
    def omega(self) -> Tensor:
        return (2.0 * math.pi) * self.frequency


@dataclass(frozen=True)
class WingHistories:
    """Span-integrated histories of one wing, ``B x M`` each.

    vertical / horizontal: force on the wing [N] in zeta (up) and eta (stroke plane);
    flap_power / pitch_power: actuator power [W] (P44, P45); ``inflow``: solver diagnostics.
    """

    vertical: Components
    horizontal: Components
    flap_power: Components
    pitch_power: Components
    inflow: InflowSolution
    reynolds: Tensor  # B x 1 x 1
    coefficients: ForceCoefficients


def wing_histories(design: WingDesign, span: SpanGrid, sin_tau: Tensor, cos_tau: Tensor,
                   constants: PhysicalConstants, mirrored: bool = False,
                   newton_min_iter: int = 3, newton_max_iter: int = 40) -> WingHistories:
    """Forces and powers of every element at every time node, integrated over the span.

    ``mirrored=True`` declares that the second half of the time nodes is the mirror
    tau -> pi - tau of the first half; the inflow (which depends only on theta, even about
    T/4) is then solved on the first half only and reused.
    """
    planform = design.planform
    omega = design.omega
    reynolds = reynolds_number(design.phi_m, design.frequency, planform.r2, planform.mean_chord,
                               constants.air_density, constants.viscosity)
    coeffs = force_coefficients(reynolds)

    flap = flapping(design.phi_m, omega, sin_tau, cos_tau)
    shape = pitch_shape(design.c_theta, omega, sin_tau, cos_tau)
    theta_rm = pitch_amplitude(design.theta_root, design.theta_tip, span.u)  # B x N x 1, >= 0
    # theta_r = pi/2 + gamma, gamma = theta_rm G (P4, A1); AoA theta = pi/2 - theta_rm |G| in both
    # half-strokes (docs/model.md §3). |G| (not |gamma|) keeps d theta / d theta_rm = -|G| also at
    # theta_rm = 0.
    gamma_abs = theta_rm * shape.value.abs()
    sin_abs, cos_g = torch.sin(gamma_abs), torch.cos(gamma_abs)
    sin_g = torch.sign(shape.value) * sin_abs
    state = ElementState(
        radius=span.radius, chord=span.chord, rate=flap.rate, accel=flap.accel,
        sin_r=cos_g, cos_r=-sin_g,
        pitch_rate=theta_rm * shape.rate, pitch_accel=theta_rm * shape.accel,
        aoa=(0.5 * math.pi) - gamma_abs, sin_aoa=cos_g, cos_aoa=sin_abs,
    )
    kappa = span.chord / (8.0 * torch.clamp(design.phi_m, min=PHI_M_GUARD) * span.radius)  # P13
    if mirrored:
        half = gamma_abs.shape[-1] // 2
        inflow = solve_inflow(state.aoa[..., :half], state.sin_aoa[..., :half], state.cos_aoa[..., :half],
                              kappa, coeffs, newton_min_iter, newton_max_iter)
        inflow = InflowSolution(torch.cat([inflow.half_tan, inflow.half_tan], -1), inflow.iterations,
                                inflow.nonconverged)
    else:
        inflow = solve_inflow(state.aoa, state.sin_aoa, state.cos_aoa, kappa, coeffs,
                              newton_min_iter, newton_max_iter)

    trans = translational_force(state, inflow, coeffs, constants.air_density)
    forces = Components(
        translational=trans,
        rotational=rotational_force(state, constants.air_density, trans.arm),
        added_mass=added_mass_force(state, constants.air_density),
        inertial=inertial_force(state, constants.wing_areal_density),
    )
    w = span.weight

    def integrate(x: Tensor) -> Tensor:  # span integral, dim -2 (P41, P44, P45)
        return (x * w).sum(-2)

    return WingHistories(
        vertical=forces.map(lambda f: integrate(f.zeta)),
        horizontal=forces.map(lambda f: integrate(f.eta)),
        flap_power=forces.map(lambda f: integrate(flapping_power(state, f))),
        pitch_power=forces.map(lambda f: integrate(pitching_power(state, f))),
        inflow=inflow,
        reynolds=reynolds,
        coefficients=coeffs,
    )
