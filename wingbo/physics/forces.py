"""Blade-element forces (docs/model.md §4.3-4.6): translational (P14-P16), added mass (P17-P20),
rotational (P21-P25) and wing inertia (P26-P29), and their pitch-moment arms (P32-P33).

Every force is the force *on the wing*, per unit span [N/m], in the co-rotating frame:
``eta`` horizontal in the stroke plane, ``zeta`` vertical (up). Shapes ``B x N x M``
(broadcast from span ``B x N x 1`` and time ``B x 1 x M``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from wingbo.constants import C_ROT
from wingbo.physics.aero import ForceCoefficients, InflowSolution

__all__ = ["ElementState", "ElementForce", "translational_force", "rotational_force",
           "added_mass_force", "inertial_force"]


@dataclass(frozen=True)
class ElementState:
    """Kinematic state of every blade element at every time sample (SI).

    radius, chord: ``B x N x 1``; rate, accel (flapping phi', phi''): ``B x 1 x M``;
    the rest ``B x N x M``: ``sin_r``/``cos_r`` of the rotation angle theta_r, its rate and
    acceleration, and the geometric angle of attack ``aoa`` = pi/2 - theta_rm |G| in
    [0, pi/2] (docs/model.md §3) with its sine and cosine.
    """

    radius: Tensor
    chord: Tensor
    rate: Tensor
    accel: Tensor
    sin_r: Tensor
    cos_r: Tensor
    pitch_rate: Tensor
    pitch_accel: Tensor
    aoa: Tensor
    sin_aoa: Tensor
    cos_aoa: Tensor

    @property
    def tangential_speed(self) -> Tensor:
        """V_T = |phi'| r (P6)."""
        return self.rate.abs() * self.radius


@dataclass(frozen=True)
class ElementForce:
    """Force per unit span [N/m] and the chordwise position of its pitch-moment arm [m]."""

    eta: Tensor
    zeta: Tensor
    arm: Tensor


def translational_force(state: ElementState, inflow: InflowSolution, coeffs: ForceCoefficients,
                        air_density: float) -> ElementForce:
    """Quasi-steady translational force (P14-P16) with q = rho/2 V_T^2 sec^2 psi:

    dF_eta  = -sign(phi') q [C_L sin psi + C_D cos psi] c,
    dF_zeta =             q [C_L cos psi - C_D sin psi] c,

    C_L, C_D at the effective AoA alpha = theta - psi (P8, P11, P12). Arm x_T = c (0.82/pi
    |theta| + 0.05) (P32), theta the geometric AoA.
    """
    s_psi, c_psi = inflow.sin, inflow.cos
    s2p = 2.0 * s_psi * c_psi
    c2p = c_psi * c_psi - s_psi * s_psi
    s2th = 2.0 * state.sin_aoa * state.cos_aoa
    c2th = state.cos_aoa * state.cos_aoa - state.sin_aoa * state.sin_aoa
    s2a = s2th * c2p - c2th * s2p
    c2a = c2th * c2p + s2th * s2p
    cl = coeffs.lift_slope * s2a
    cd = coeffs.drag_base + coeffs.drag_slope * (1.0 - c2a)
    v_t = state.tangential_speed
    qc = (0.5 * air_density) * v_t * v_t / (c_psi * c_psi) * state.chord
    eta = -torch.sign(state.rate) * qc * (cl * s_psi + cd * c_psi)
    zeta = qc * (cl * c_psi - cd * s_psi)
    arm = state.chord * ((0.82 / math.pi) * state.aoa + 0.05)
    return ElementForce(eta=eta, zeta=zeta, arm=arm)


def rotational_force(state: ElementState, air_density: float, arm: Tensor) -> ElementForce:
    """Rotational (Kramer) force dF_R = rho V_T C_Rot theta_r' c^2 (P21-P23), along -n theta_r':

    dF_eta = -dF_R sin theta_r, dF_zeta = dF_R cos theta_r (P24, P25). Arm x_R = x_T (P32).
    """
    f_r = (air_density * C_ROT) * state.tangential_speed * state.pitch_rate * state.chord * state.chord
    return ElementForce(eta=-f_r * state.sin_r, zeta=f_r * state.cos_r, arm=arm)


def added_mass_force(state: ElementState, air_density: float) -> ElementForce:
    """Added-mass reaction -dm_f a_n n (P17-P20):

    dm_f = rho pi/4 c^2 sin theta,
    a_n  = r phi'' sin theta_r + c/2 (phi'^2 cos theta_r sin theta_r + theta_r'')  (mid-chord),
    dF_eta = -dm_f a_n sin theta_r, dF_zeta = dm_f a_n cos theta_r. Arm x_A = c/2 (P33).
    """
    c = state.chord
    dm_f = (air_density * 0.25 * math.pi) * c * c * state.sin_aoa
    a_n = state.radius * state.accel * state.sin_r + 0.5 * c * (
        state.rate * state.rate * state.cos_r * state.sin_r + state.pitch_accel)
    force_n = dm_f * a_n
    return ElementForce(eta=-force_n * state.sin_r, zeta=force_n * state.cos_r, arm=0.5 * c)


def inertial_force(state: ElementState, areal_density: float) -> ElementForce:
    """d'Alembert force of the uniform wing, -rho_S c (accel. at mid-chord) (P26-P29):

    eta''  = r phi'' + x (phi'^2 cos th_r + th_r'' sin th_r + th_r'^2 cos th_r),
    zeta'' = -x (th_r'' cos th_r - th_r'^2 sin th_r),  x = c/2 (LE above TE, A2).
    Arm x_I = c/2 (P33).
    """
    c = state.chord
    half = 0.5 * c
    w2 = state.pitch_rate * state.pitch_rate
    acc_eta = state.radius * state.accel + half * (
        (state.rate * state.rate + w2) * state.cos_r + state.pitch_accel * state.sin_r)
    acc_zeta = -half * (state.pitch_accel * state.cos_r - w2 * state.sin_r)
    mass = areal_density * c
    return ElementForce(eta=-mass * acc_eta, zeta=-mass * acc_zeta, arm=half)
