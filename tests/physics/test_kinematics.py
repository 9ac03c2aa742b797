"""Acceptance tests of the kinematics (docs/model.md §3, P3-P5): the pitch shape G and its analytic
derivatives, its C_theta -> 0 limit, the angle of attack, and the pitch-reversal share."""

from __future__ import annotations

import math

import pytest
import torch

from wingbo.physics import UBETEvaluator
from wingbo.physics.kinematics import SMALL_C_THETA, flapping, pitch_amplitude, pitch_shape

F64 = torch.float64
OMEGA = 2 * math.pi * 6.54  # chi*'s flapping frequency [rad/s]

# docs/model.md §3 / §10 at chi*: mid-stroke AoA root / tip / unweighted span mean [deg]
AOA_ROOT_DEG = 50.99
AOA_TIP_DEG = 14.04
AOA_MEAN_DEG = 32.52  # = 90 - (39.01 + 75.96)/2 = 32.515, printed rounded to 32.52
TWIST_DEG = 36.95  # docs/model.md §3
# docs/model.md §3 / §10 (and §13 E5): duration of one rotation phase (pronation or supination,
# |G| < 0.95) as a fraction of a half cycle at C_theta = 3.18
REVERSAL_FRACTION = 0.19142


def scalar(v: float) -> torch.Tensor:
    return torch.tensor(v, dtype=F64).reshape(1, 1, 1)


def shape_at(c_theta: float, tau: torch.Tensor, omega: float = OMEGA):
    tau = tau.reshape(1, 1, -1)
    return pitch_shape(scalar(c_theta), scalar(omega), torch.sin(tau), torch.cos(tau))


def g_exact(c: float, tau: float) -> float:
    """(P4) written out directly in Python floats."""
    return math.tanh(c * math.sin(tau)) / math.tanh(c)


TAU = torch.linspace(0.0, 2 * math.pi, 721, dtype=F64)


# ----------------------------------------------------------------------------- G itself
@pytest.mark.parametrize("c", [0.05, 0.5, 1.0, 3.18, 5.0])
def test_g_matches_p4(c):
    g = shape_at(c, TAU).value.reshape(-1)
    expected = torch.tensor([g_exact(c, float(t)) for t in TAU], dtype=F64)
    assert torch.allclose(g, expected, rtol=0, atol=2e-15)


@pytest.mark.parametrize("c", [0.0, 1e-6, 0.5, 3.18, 5.0])
def test_g_shape_properties(c):
    s = shape_at(c, TAU)
    g = s.value.reshape(-1)
    assert float(g.abs().max()) == pytest.approx(1.0, abs=1e-14)  # |G| <= 1, = 1 at mid-stroke
    assert float(g[180]) == pytest.approx(1.0, abs=1e-15)  # tau = pi/2
    assert float(g[540]) == pytest.approx(-1.0, abs=1e-15)  # tau = 3 pi/2
    assert abs(float(g[0])) < 1e-15 and abs(float(g[360])) < 1e-15  # reversals
    # G(tau + pi) = -G(tau); G(pi - tau) = G(tau) (quarter-period mirror, docs/model.md §8); the
    # tolerance covers the rounding of sin(tau) on the grid, amplified by G' ~ C
    assert torch.allclose(g[:360], -g[360:720], rtol=0, atol=1e-14)
    assert torch.allclose(g[:181], g[180:361].flip(0), rtol=0, atol=1e-14)


@pytest.mark.parametrize("c", [1e-3, 1e-2])
def test_g_tends_to_sine_as_c_theta_vanishes(c):
    """G = sin + C^2/3 (sin - sin^3) + O(C^4): max |G - sin| / C^2 -> 2 / (9 sqrt 3)."""
    tau = torch.linspace(0, math.pi, 20001, dtype=F64)
    g = shape_at(c, tau).value.reshape(-1)
    dev = float((g - torch.sin(tau)).abs().max()) / c**2
    assert dev == pytest.approx(2 / (9 * math.sqrt(3)), rel=2 * c**2)


def test_g_at_c_theta_zero_is_exactly_the_sine():
    s = shape_at(0.0, TAU)
    assert torch.equal(s.value.reshape(-1), torch.sin(TAU))
    assert torch.allclose(s.rate.reshape(-1), OMEGA * torch.cos(TAU), rtol=1e-15, atol=1e-13)
    assert torch.allclose(s.accel.reshape(-1), -OMEGA**2 * torch.sin(TAU), rtol=1e-15, atol=1e-10)


def test_series_branch_is_continuous_across_the_switch():
    below, above = SMALL_C_THETA * (1 - 1e-12), SMALL_C_THETA * (1 + 1e-12)
    a, b = shape_at(below, TAU), shape_at(above, TAU)
    assert SMALL_C_THETA == 1e-4
    assert float((a.value - b.value).abs().max()) < 1e-15
    assert float((a.rate - b.rate).abs().max()) < 1e-15 * OMEGA
    assert float((a.accel - b.accel).abs().max()) < 1e-15 * OMEGA**2


@pytest.mark.parametrize("c", [1e-8, 1e-6, 5e-5, 0.99e-4])
def test_series_branch_is_exact(c):
    """Below the switch the Taylor series replaces (P4); its error O(C^4) is below 1e-16."""
    tau = torch.linspace(0, 2 * math.pi, 97, dtype=F64)
    g = shape_at(c, tau).value.reshape(-1)
    expected = torch.tensor([g_exact(c, float(t)) for t in tau], dtype=F64)
    assert torch.allclose(g, expected, rtol=0, atol=4e-16)


# ----------------------------------------------------------------------------- derivatives
@pytest.mark.parametrize("c", [0.0, 0.99e-4, 1.01e-4, 0.3, 3.18, 5.0])
def test_analytic_derivatives_match_finite_differences(c):
    """G' and G'' (docs/model.md §3) against central differences in time (h = 1e-5 / omega)."""
    tau = torch.linspace(0.01, 2 * math.pi - 0.01, 400, dtype=F64)
    h = 1e-5  # in tau
    s0 = shape_at(c, tau)
    sp, sm = shape_at(c, tau + h), shape_at(c, tau - h)
    fd_rate = (sp.value - sm.value) / (2 * h / OMEGA)
    fd_accel = (sp.rate - sm.rate) / (2 * h / OMEGA)
    scale_rate = float(s0.rate.abs().max())
    scale_accel = float(s0.accel.abs().max())
    assert float((fd_rate - s0.rate).abs().max()) < 1e-7 * scale_rate
    assert float((fd_accel - s0.accel).abs().max()) < 1e-7 * scale_accel
    # second derivative directly from values, independent of the rate formula
    fd2 = (sp.value - 2 * s0.value + sm.value) / (h / OMEGA) ** 2
    assert float((fd2 - s0.accel).abs().max()) < 1e-4 * scale_accel


def test_g_rate_peak_grows_with_c_theta():
    """G'(0) = C omega / tanh C: a faster reversal for a larger C_theta."""
    for c in (0.5, 3.18, 5.0):
        s = shape_at(c, torch.zeros(1, dtype=F64))
        assert float(s.rate) == pytest.approx(c * OMEGA / math.tanh(c), rel=1e-14)


def test_g_gradient_wrt_c_theta_finite_and_zero_at_zero():
    """G is even in C_theta, so dG/dC = 0 at C = 0; finite gradients on both branches."""
    tau = torch.linspace(0, 2 * math.pi, 41, dtype=F64).reshape(1, 1, -1)
    for c0, expect_zero in ((0.0, True), (0.5e-4, False), (2.0, False)):
        c = scalar(c0).requires_grad_(True)
        s = pitch_shape(c, scalar(OMEGA), torch.sin(tau), torch.cos(tau))
        (grad,) = torch.autograd.grad((s.value + s.rate / OMEGA + s.accel / OMEGA**2).sum(), c)
        assert bool(torch.isfinite(grad).all())
        if expect_zero:
            assert float(grad) == 0.0


def test_flapping_p3_and_derivatives():
    phi_m = 65.88 * math.pi / 180
    tau = torch.linspace(0, 2 * math.pi, 200, dtype=F64).reshape(1, 1, -1)
    fl = flapping(scalar(phi_m), scalar(OMEGA), torch.sin(tau), torch.cos(tau))
    assert torch.allclose(fl.phi, phi_m * torch.cos(tau), rtol=1e-15, atol=0)
    h = 1e-5
    plus = flapping(scalar(phi_m), scalar(OMEGA), torch.sin(tau + h), torch.cos(tau + h))
    minus = flapping(scalar(phi_m), scalar(OMEGA), torch.sin(tau - h), torch.cos(tau - h))
    dt = 2 * h / OMEGA
    assert torch.allclose((plus.phi - minus.phi) / dt, fl.rate, rtol=0, atol=1e-7 * OMEGA * phi_m)
    assert torch.allclose((plus.rate - minus.rate) / dt, fl.accel, rtol=0, atol=1e-7 * OMEGA**2 * phi_m)


def test_pitch_amplitude_linear_in_span():
    u = torch.linspace(0, 1, 11, dtype=F64).reshape(1, -1, 1)
    th = pitch_amplitude(scalar(0.4), scalar(1.3), u)
    assert torch.allclose(th, 0.4 + 0.9 * u, rtol=1e-15, atol=0)
    assert float(th[0, 0, 0]) == 0.4 and float(th[0, -1, 0]) == pytest.approx(1.3, rel=1e-15)


# ----------------------------------------------------------------------------- AoA (docs/model.md §3)
def test_aoa_mid_stroke_and_reversal_at_optimum(chi_star):
    ev = UBETEvaluator()
    u = torch.linspace(0, 1, 10001, dtype=F64)
    tau = torch.tensor([math.pi / 2, 3 * math.pi / 2, 0.0, math.pi], dtype=F64)
    aoa = torch.rad2deg(ev.angle_of_attack(chi_star, u, tau))
    assert aoa.shape == (1, 10001, 4)
    for k in (0, 1):  # mid-downstroke and mid-upstroke
        assert float(aoa[0, 0, k]) == pytest.approx(AOA_ROOT_DEG, abs=1e-9)
        assert float(aoa[0, -1, k]) == pytest.approx(AOA_TIP_DEG, abs=1e-9)
        # unweighted span mean (trapezoid on a uniform u grid: exact for a linear function)
        mean = float(torch.trapezoid(aoa[0, :, k], u))
        assert mean == pytest.approx(90 - (39.01 + 75.96) / 2, abs=1e-9)
        assert mean == pytest.approx(AOA_MEAN_DEG, abs=0.006)
    # 90 deg at both reversals, at every span station
    assert torch.allclose(aoa[0, :, 2:], torch.full_like(aoa[0, :, 2:], 90.0), rtol=0, atol=1e-12)
    assert chi_star[0, 6] - chi_star[0, 5] == pytest.approx(TWIST_DEG, abs=1e-9)


def test_aoa_range_and_formula(chi_star):
    """theta = pi/2 - theta_rm(r) |G(t)| in [pi/2 - theta_rm, pi/2] in both half-strokes."""
    ev = UBETEvaluator()
    u = torch.linspace(0, 1, 21, dtype=F64)
    tau = torch.linspace(0, 2 * math.pi, 257, dtype=F64)
    aoa = ev.angle_of_attack(chi_star, u, tau)
    th_rm = torch.deg2rad(39.01 + (75.96 - 39.01) * u).reshape(1, -1, 1)
    g = shape_at(3.18, tau).value.reshape(1, 1, -1)
    assert torch.allclose(aoa, 0.5 * math.pi - th_rm * g.abs(), rtol=0, atol=1e-14)
    assert bool((aoa <= 0.5 * math.pi + 1e-15).all()) and bool((aoa >= 0.5 * math.pi - th_rm - 1e-15).all())
    # both half-strokes see the same AoA (mirror tau -> tau + pi)
    assert torch.allclose(aoa[..., :128], aoa[..., 128:256], rtol=0, atol=1e-14)


def test_aoa_zero_pitch_is_90_and_full_pitch_is_0(chi_star):
    ev = UBETEvaluator()
    x = chi_star.repeat(2, 1)
    x[0, 5:7] = 0.0
    x[1, 5:7] = 90.0
    aoa = torch.rad2deg(ev.angle_of_attack(x, torch.tensor([0.0, 0.5, 1.0], dtype=F64),
                                           torch.tensor([math.pi / 2], dtype=F64)))
    assert torch.allclose(aoa[0], torch.full_like(aoa[0], 90.0), atol=1e-12, rtol=0)
    assert torch.allclose(aoa[1], torch.zeros_like(aoa[1]), atol=1e-12, rtol=0)


# ----------------------------------------------------------------------------- reversal share
def test_reversal_fraction_at_c_theta_3p18():
    """docs/model.md §3/§10: each rotation phase (|G| < 0.95) lasts 0.19142 of a half cycle
    at C = 3.18."""
    closed = math.asin(math.atanh(0.95 * math.tanh(3.18)) / 3.18) / math.pi
    assert closed == pytest.approx(REVERSAL_FRACTION, abs=5e-6)
    n = 400_000  # midpoint samples over one half cycle, two rotations (start and end)
    tau = (torch.arange(n, dtype=F64) + 0.5) / n * math.pi
    g = shape_at(3.18, tau).value.reshape(-1)
    per_rotation = float((g.abs() < 0.95).double().mean()) / 2
    assert per_rotation == pytest.approx(REVERSAL_FRACTION, abs=2e-5)
    assert per_rotation == pytest.approx(0.2, abs=0.01)  # the paper's "a fifth"
