"""Acceptance tests of the singular and degenerate limits (docs/model.md §3, §4.2, §8 guards).

Two limits are checked against independent closed forms computed here from the equations of
docs/model.md (numpy quadrature, no wingbo physics):

* theta_rm = 0 (AoA 90 deg everywhere, no pitching): only the translational force is left.
  Its vertical part is NOT zero: at theta = pi/2 the solver keeps the continuous inflow
  branch psi ~ 0.24 kappa (docs/model.md §4.2), and by (P13) the vertical force then equals the
  momentum thrust 4 rho phi_m r V_i^2 dr > 0 -- small (~0.1 % of chi*'s lift). The added-mass
  vertical force is exactly zero there (cos theta_r = 0 in P20), as are the rotational and
  inertial ones (theta_r' = 0).
* phi_m = 0 with f > 0 (pitching in place): V_T = 0, so translational and rotational forces
  and every flapping power vanish, but the pitch acceleration still drives the added mass
  (P18: a_n = c/2 theta_r''), whose mean vertical force is NOT zero (~0.9 g at chi*'s other
  parameters). docs/model.md §8's remark "all forces vanish anyway when f or phi_m is 0" is only
  true for f = 0 (or for phi_m = 0 together with theta_rm = 0); the implementation follows
  (P17)-(P20) and is tested against them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from wingbo.constants import C_ROT, DEFAULT_CONSTANTS
from wingbo.physics import Resolution, UBETEvaluator
from wingbo.physics.fields import WingDesign, wing_histories
from wingbo.physics.geometry import SpanGrid
from wingbo.space import PAPER_OPTIMUM

F64 = torch.float64
RHO, MU = 1.204, 1.81e-5  # docs/model.md §1
SCHEMES = {
    "gauss": Resolution(),
    "midpoint": Resolution(n_span=60, n_time=120, scheme="midpoint"),
}


def design(**changes) -> torch.Tensor:
    names = ["r0", "L", "C_R", "f", "phi_m", "theta_root", "theta_tip", "c_theta"]
    x = list(PAPER_OPTIMUM)
    for k, v in changes.items():
        x[names.index(k)] = v
    return torch.tensor([x], dtype=F64)


def all_finite(result) -> bool:
    return all(bool(torch.isfinite(t).all()) for t in result.tensors().values())


def history_tensors(h):
    out = [h.time, h.phi, h.theta_r_root, h.theta_r_tip, h.power_aero, h.power_inertial, h.power_total]
    for comp in (h.vertical, h.horizontal, h.flap_power, h.pitch_power):
        out.extend(v for _, v in comp.items())
    return out


POWER_FIELDS = ["power_flap_trans", "power_flap_rot", "power_flap_added", "power_flap_inertial",
                "power_pitch_trans", "power_pitch_rot", "power_pitch_added", "power_pitch_inertial",
                "power", "power_aero", "power_inertial", "power_inertial_net"]
LIFT_FIELDS = ["lift", "lift_translational", "lift_rotational", "lift_added_mass", "lift_inertial"]


def span_nodes(r0, length, c_root, n=200):
    """Gauss-Legendre in beta, r = r0 + L sin beta (numpy): r, c, dr weights."""
    x, w = np.polynomial.legendre.leggauss(n)
    beta = 0.25 * math.pi * (x + 1)
    return r0 + length * np.sin(beta), c_root * np.cos(beta), length * np.cos(beta) * 0.25 * math.pi * w


def coefficients(re):
    re = max(re, 1.0)
    return 1.966 - 3.94 * re**-0.429, re**-0.764, 1.873 - 3.14 * re**-0.369


# ----------------------------------------------------------------------------- f = 0, phi_m = 0
@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("changes", [dict(f=0.0), dict(f=0.0, phi_m=0.0), dict(f=0.0, c_theta=0.0),
                                     dict(phi_m=0.0, theta_root=0.0, theta_tip=0.0)],
                         ids=["f0", "f0-phi0", "f0-c0", "phi0-no-pitch"])
def test_no_motion_gives_zero_force_and_power(scheme, changes):
    r = UBETEvaluator(SCHEMES[scheme]).evaluate(design(**changes))
    assert all_finite(r)
    for name in LIFT_FIELDS + POWER_FIELDS:
        assert float(getattr(r, name)) == 0.0 or abs(float(getattr(r, name))) < 1e-15, name
    assert int(r.nonconverged) == 0
    assert float(r.reynolds) == 0.0  # Re = 0 (f = 0 or phi_m = 0) handled by the Re >= 1 guard


@pytest.mark.parametrize("scheme", list(SCHEMES) + ["gauss-fine"])
def test_pitching_in_place_phi_m_zero(scheme):
    """phi_m = 0, f > 0: only added mass and wing inertia from the pitch motion remain."""
    x = design(phi_m=0.0)
    res = SCHEMES.get(scheme, Resolution(n_span=24, n_time=60))
    r = UBETEvaluator(res).evaluate(x)
    assert all_finite(r) and float(r.reynolds) == 0.0 and int(r.nonconverged) == 0
    for name in ("lift_translational", "lift_rotational", "power_flap_trans", "power_flap_rot", "power_flap_added",
                 "power_flap_inertial", "power_pitch_trans", "power_pitch_rot"):
        assert abs(float(getattr(r, name))) < 1e-15, name
    # zero mean (docs/model.md §6), to quadrature error
    assert abs(float(r.lift_inertial)) < 1e-9 * float(r.lift_added_mass)
    assert float(r.power_pitch_added) > 0 and float(r.power_pitch_inertial) > 0

    # independent closed form: dF_A,zeta = -rho pi/8 c^3 theta_rm G'' sin(gamma) cos(gamma) (P17-P20)
    r0, length, c_root = 72.27e-3, 179.81e-3, 51.95e-3
    th_r, th_t, c_th, f = math.radians(39.01), math.radians(75.96), 3.18, 6.54
    omega = 2 * math.pi * f
    rr, cc, ww = span_nodes(r0, length, c_root)
    th_rm = th_r + (th_t - th_r) * (rr - r0) / length
    tau = 2 * math.pi * (np.arange(4000) + 0.5) / 4000  # smooth periodic: spectral
    w_ = c_th * np.sin(tau)
    sech2 = 1 / np.cosh(w_) ** 2
    g = np.tanh(w_) / np.tanh(c_th)
    g2 = c_th * omega**2 * sech2 / np.tanh(c_th) * (-np.sin(tau) - 2 * c_th * np.cos(tau) ** 2 * np.tanh(w_))
    gamma = th_rm[:, None] * g[None, :]
    integrand = -RHO * math.pi / 8 * cc[:, None] ** 3 * th_rm[:, None] * g2[None, :] * np.sin(gamma) * np.cos(gamma)
    expected = float((integrand.mean(1) * ww).sum())
    assert expected > 0.005  # ~0.9 g: pitching in place lifts in this model
    tol = {"gauss": 2e-5, "gauss-fine": 1e-9, "midpoint": 2e-3}[scheme]  # midpoint span: O(N^-1.5)
    assert float(r.lift_added_mass) == pytest.approx(expected, rel=tol)
    assert float(r.lift) == pytest.approx(expected, rel=tol)


# ----------------------------------------------------------------------------- theta_rm = 0
def test_zero_pitch_amplitude_matches_momentum_closed_form():
    """theta_rm = 0: AoA = 90 deg everywhere. The translational force is the only one left;
    it is computed here from (P11)-(P15) with a bisection inflow solve."""
    x = design(theta_root=0.0, theta_tip=0.0)
    r = UBETEvaluator(Resolution(n_span=24, n_time=20)).evaluate(x)
    assert all_finite(r) and int(r.nonconverged) == 0
    for name in ("lift_rotational", "lift_added_mass", "lift_inertial", "power_flap_rot",
                 "power_pitch_trans", "power_pitch_rot", "power_pitch_added", "power_pitch_inertial"):
        assert abs(float(getattr(r, name))) < 1e-15, name

    r0, length, c_root, f, phi_m = 72.27e-3, 179.81e-3, 51.95e-3, 6.54, math.radians(65.88)
    omega = 2 * math.pi * f
    r2 = math.sqrt(r0**2 + 8 / (3 * math.pi) * r0 * length + length**2 / 4)
    re = RHO * 4 * phi_m * f * r2 * (math.pi * c_root / 4) / MU
    a_l, d0, d1 = coefficients(re)
    rr, cc, ww = span_nodes(r0, length, c_root, 64)
    kappa = cc / (8 * phi_m * rr)
    theta = 0.5 * math.pi - 1e-15  # the continuous branch's limit (g(0) > 0 just below pi/2)

    def g(psi):
        alpha = theta - psi
        cl, cd = a_l * np.sin(2 * alpha), d0 + d1 * (1 - np.cos(2 * alpha))
        return kappa * (cl * np.cos(psi) - cd * np.sin(psi)) - np.sin(psi) ** 2

    lo, hi = np.zeros_like(kappa), np.full_like(kappa, theta)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        pos = g(mid) > 0
        lo, hi = np.where(pos, mid, lo), np.where(pos, hi, mid)
    psi = 0.5 * (lo + hi)
    assert np.all(psi > 0)
    alpha = 0.5 * math.pi - psi
    cl, cd = a_l * np.sin(2 * alpha), d0 + d1 * (1 - np.cos(2 * alpha))
    sec2 = 1 / np.cos(psi) ** 2
    # mean of phi'^2 = omega^2 phi_m^2 / 2; mean of |phi'|^3 = omega^3 phi_m^3 4 / (3 pi)
    lift = 0.5 * RHO * 0.5 * omega**2 * phi_m**2 * float((rr**2 * cc * sec2 * (cl * np.cos(psi) - cd * np.sin(psi))
                                                          * ww).sum())
    p_flap = 0.5 * RHO * omega**3 * phi_m**3 * 4 / (3 * math.pi) * float(
        (rr**3 * cc * sec2 * (cl * np.sin(psi) + cd * np.cos(psi)) * ww).sum())
    # (P13) makes the vertical force the momentum thrust 4 rho phi_m r V_i^2
    momentum = 4 * RHO * phi_m * 0.5 * omega**2 * phi_m**2 * float((rr**3 * np.tan(psi) ** 2 * ww).sum())
    assert lift == pytest.approx(momentum, rel=1e-9)
    assert float(r.lift_translational) == pytest.approx(lift, rel=1e-6)
    assert float(r.lift) == pytest.approx(lift, rel=1e-6)
    assert 0 < float(r.lift) < 0.003 * 0.1482802  # tiny against chi*'s 0.148 N (docs/model.md §10)
    assert float(r.power_flap_trans) == pytest.approx(p_flap, rel=1e-6)
    # the flapping power of the added mass and the wing's inertia are positive parts of
    # a pure r phi'' term: (1/T) int max(P, 0) = half the mean of |P|
    assert float(r.power_flap_added) > 0 and float(r.power_flap_inertial) > 0


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_full_pitch_amplitude_theta_90(scheme):
    x = design(theta_root=90.0, theta_tip=90.0)
    r = UBETEvaluator(SCHEMES[scheme]).evaluate(x)
    assert all_finite(r) and int(r.nonconverged) == 0
    assert float(r.lift) > 0 and float(r.power) > 0
    h = UBETEvaluator(SCHEMES[scheme]).histories(x, n_time=64)
    assert all(bool(torch.isfinite(t).all()) for t in history_tensors(h))


# ----------------------------------------------------------------------------- C_theta -> 0
@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_c_theta_zero_is_finite_and_close_to_tiny_c_theta(scheme):
    ev = UBETEvaluator(SCHEMES[scheme])
    a, b = ev.evaluate(design(c_theta=0.0)), ev.evaluate(design(c_theta=1e-6))
    assert all_finite(a)
    for name in LIFT_FIELDS[:1] + ["lift_translational", "lift_added_mass"] + POWER_FIELDS:
        va, vb = float(getattr(a, name)), float(getattr(b, name))
        assert va == pytest.approx(vb, rel=1e-9, abs=1e-15), name
    # and smoothly connected to a small but "exact-branch" C_theta
    c = ev.evaluate(design(c_theta=1e-3))
    assert float(c.lift) == pytest.approx(float(a.lift), rel=1e-5)
    assert float(c.power) == pytest.approx(float(a.power), rel=1e-5)


# ----------------------------------------------------------------------------- reversal, root, tip
@pytest.mark.parametrize("changes", [dict(), dict(r0=0.0), dict(c_theta=5.0), dict(c_theta=0.0)],
                         ids=["opt", "r0=0", "c5", "c0"])
def test_histories_finite_at_reversal(changes):
    """Histories at t = 0, T/2, T (V_T = 0, sign(phi') = 0) are finite; translational and
    rotational forces vanish there."""
    x = design(**changes)
    h = UBETEvaluator().histories(x, n_time=200)
    assert all(bool(torch.isfinite(t).all()) for t in history_tensors(h))
    for k in (0, 100, 200):
        for comp in (h.vertical, h.horizontal, h.flap_power, h.pitch_power):
            assert float(comp.translational[0, k]) == 0.0
            assert float(comp.rotational[0, k]) == 0.0
    assert float(h.time[0, 0]) == 0.0 and float(h.time[0, -1]) == pytest.approx(1 / x[0, 3].item(), rel=1e-15)


def test_histories_with_f_zero_are_finite():
    h = UBETEvaluator().histories(design(f=0.0), n_time=16)
    assert all(bool(torch.isfinite(t).all()) for t in history_tensors(h))
    assert float(h.power_total.abs().max()) == 0.0


def test_root_at_the_flapping_axis_midpoint():
    """r0 = 0 makes kappa = c / (8 phi_m r) large near the root; the solve still converges."""
    for scheme in SCHEMES.values():
        r = UBETEvaluator(scheme).evaluate(design(r0=0.0))
        assert all_finite(r) and int(r.nonconverged) == 0 and float(r.lift) > 0
    r = UBETEvaluator(Resolution(n_span=400, n_time=40, scheme="midpoint")).evaluate(design(r0=0.0, phi_m=5.0))
    assert all_finite(r) and int(r.nonconverged) == 0


def test_zero_chord_tip_element_is_finite_and_contributes_nothing():
    """A span node exactly at the tip (c = 0, kappa = 0) and at mid-span, on the reference path."""
    x_si = torch.tensor([[72.27e-3, 179.81e-3, 51.95e-3, 6.54, math.radians(65.88), math.radians(39.01),
                          math.radians(75.96), 3.18]], dtype=F64)
    d = WingDesign.from_si(x_si)
    u = torch.tensor([0.5, 1.0], dtype=F64).reshape(1, 2, 1)
    radius = d.root_offset + d.length * u
    chord = d.root_chord * torch.sqrt(torch.clamp(1 - u * u, min=0.0))
    assert float(chord[0, 1, 0]) == 0.0
    tau = torch.linspace(0, 2 * math.pi, 65, dtype=F64).reshape(1, 1, -1)
    both = wing_histories(d, SpanGrid(u, radius, chord, torch.tensor([1.0, 1.0], dtype=F64).reshape(1, 2, 1)),
                          torch.sin(tau), torch.cos(tau), DEFAULT_CONSTANTS)
    mid = wing_histories(d, SpanGrid(u[:, :1], radius[:, :1], chord[:, :1], torch.ones(1, 1, 1, dtype=F64)),
                         torch.sin(tau), torch.cos(tau), DEFAULT_CONSTANTS)
    for a, b in ((both.vertical, mid.vertical), (both.horizontal, mid.horizontal),
                 (both.flap_power, mid.flap_power), (both.pitch_power, mid.pitch_power)):
        for (_, va), (_, vb) in zip(a.items(), b.items()):
            assert bool(torch.isfinite(va).all())
            assert torch.allclose(va, vb, rtol=1e-15, atol=0)
    assert int(both.inflow.nonconverged.sum()) == 0


def test_rotational_power_nonnegative_and_reversal_finite_for_large_c_theta():
    """dP_r,R = x_R rho V_T C_Rot theta_r'^2 c^2 >= 0 (docs/model.md §5) even at C_theta = 5."""
    assert C_ROT == pytest.approx(0.75 * math.pi, rel=1e-15)
    h = UBETEvaluator().histories(design(c_theta=5.0), n_time=400)
    assert float(h.pitch_power.rotational.min()) >= 0.0
    assert float(h.flap_power.translational.min()) >= 0.0  # drag opposes motion (A6)
