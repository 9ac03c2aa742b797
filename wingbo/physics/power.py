"""Actuator power of one blade element (docs/model.md §5, P30-P31).

The powers are those that the flapping and pitching actuators must *supply* for the force
``F`` acting on the wing:

    dP_f = -phi' r dF_eta                                   (P30)
    dP_r = theta_r' x (dF_zeta cos theta_r - dF_eta sin theta_r)   (P31, A9)

with ``x`` the force's chordwise arm aft of the leading edge (P32, P33).
"""

from __future__ import annotations

from torch import Tensor

from wingbo.physics.forces import ElementForce, ElementState

__all__ = ["flapping_power", "pitching_power"]


def flapping_power(state: ElementState, force: ElementForce) -> Tensor:
    """dP_f = -phi' r dF_eta  [W/m], ``B x N x M`` (P30, A10)."""
    return -(state.rate * state.radius) * force.eta


def pitching_power(state: ElementState, force: ElementForce) -> Tensor:
    """dP_r = theta_r' x (dF_zeta cos theta_r - dF_eta sin theta_r)  [W/m] (P31, A9)."""
    return state.pitch_rate * force.arm * (force.zeta * state.cos_r - force.eta * state.sin_r)
