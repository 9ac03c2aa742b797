"""Acceptance tests of numerical convergence (docs/model.md §8): span and time resolution of both
schemes, the default resolution's 0.1 % accuracy on a few random designs (the full
256-design check is a benchmark, not a test), and the time quadrature's positive parts."""

from __future__ import annotations

import math

import pytest
import torch

from wingbo.physics import Resolution, UBETEvaluator
from wingbo.physics.quadrature import GaussQuarterTime, MidpointTime, UniformTime, crossing_area_cubic
from wingbo.space import TABLE1_SPACE

F64 = torch.float64
# docs/model.md §8: accuracy box (f >= 1 Hz, phi_m >= 5 deg, C_theta >= 0.05) and error floors
SPACE = TABLE1_SPACE.with_bounds(f=(1.0, 30.0), phi_m=(5.0, 90.0), c_theta=(0.05, 5.0))
LIFT_FLOOR = 0.1e-3 * 9.8  # 0.1 g in N
POWER_FLOOR = 1e-3  # 1 mW
TOL = 1e-3  # 0.1 %


def rel_err(a, b, floor):
    return ((a - b).abs() / torch.clamp(b.abs(), min=floor))


@pytest.fixture(scope="module")
def truth(chi_star, converged_at_optimum):
    return converged_at_optimum


# ----------------------------------------------------------------------------- Resolution
def test_resolution_presets():
    d = Resolution()
    assert (d.n_span, d.n_time, d.scheme) == (6, 20, "gauss")
    ref = Resolution.reference()
    assert (ref.n_span, ref.n_time, ref.scheme) == (100, 600, "midpoint")  # docs/model.md §8 plain baseline
    conv = Resolution.converged()
    assert conv.scheme == "gauss" and conv.n_span >= 24 and conv.n_time >= 200


@pytest.mark.parametrize("kwargs,match", [
    (dict(scheme="simpson"), "scheme"),
    (dict(n_span=0), "n_span"),
    (dict(n_span=2.5), "n_span"),
    (dict(n_time=7), "n_time"),
    (dict(n_time=0), "n_time"),
    (dict(n_fine=0), "n_fine"),
    (dict(newton_min_iter=5, newton_max_iter=4), "newton"),
])
def test_resolution_rejects_bad_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Resolution(**kwargs)


# ----------------------------------------------------------------------------- Gauss scheme
def _errors(x, truth, resolutions, names=("lift", "power")):
    out = []
    for res in resolutions:
        r = UBETEvaluator(res).evaluate(x)
        assert int(r.nonconverged.sum()) == 0
        out.append([abs(float(getattr(r, n) / getattr(truth, n)) - 1) for n in names])
    return list(zip(*out))  # one error sequence per name


def _decreasing(seq):
    return all(b < a for a, b in zip(seq, seq[1:]))


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_gauss_converges_in_span(chi_star, truth):
    # n_time = 40, n_fine = 64 is converged in time to ~1e-12
    lift, power = _errors(chi_star, truth, [Resolution(n_span=n, n_time=40, n_fine=64) for n in (2, 3, 4, 6, 10)])
    assert _decreasing(lift) and _decreasing(power), (lift, power)
    assert lift[-1] < 1e-6 and power[-1] < 1e-6
    assert lift[3] < 1e-4 and power[3] < 1e-4  # 6 nodes (the default): far below 0.1 %


def test_gauss_converges_in_time(chi_star, truth):
    lift, power, pitch_i = _errors(chi_star, truth, [Resolution(n_span=32, n_time=n) for n in (4, 8, 12, 20, 40)],
                                   ("lift", "power", "power_pitch_inertial"))
    assert _decreasing(lift) and _decreasing(power) and _decreasing(pitch_i), (lift, power, pitch_i)
    assert lift[-1] < 1e-10  # forces: spectral
    assert power[-1] < 1e-7
    assert lift[3] < 1e-4 and power[3] < 1e-4  # the default n_time = 20


def test_gauss_converges_in_n_fine(chi_star, truth):
    """The positive parts of the A and I powers converge with the fine grid."""
    (power, pitch_i) = _errors(chi_star, truth, [Resolution(n_span=32, n_time=40, n_fine=m) for m in (1, 4, 16, 64)],
                               ("power", "power_pitch_inertial"))
    assert _decreasing(power) and _decreasing(pitch_i), (power, pitch_i)
    assert power[-1] < 1e-10 and pitch_i[-1] < 1e-8


# ----------------------------------------------------------------------------- midpoint scheme
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_midpoint_converges_in_span(chi_star, truth):
    """O(N^-1.5) (docs/model.md §8): doubling N cuts the error by ~2^1.5 = 2.8 (the lift converges
    spectrally in time, so M = 200 does not limit it)."""
    (lift,) = _errors(chi_star, truth, [Resolution(n_span=n, n_time=200, scheme="midpoint") for n in (25, 50, 100, 200)],
                      ("lift",))
    assert _decreasing(lift), lift
    for a, b in zip(lift, lift[1:]):
        assert 2.0 < a / b < 4.0, lift
    assert lift[-1] < 1e-4


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_midpoint_converges_in_time(chi_star, truth):
    """Powers converge at about second order in time (positive-part kinks, docs/model.md §8)."""
    power, pitch_i = _errors(chi_star, truth,
                             [Resolution(n_span=200, n_time=m, scheme="midpoint") for m in (20, 40, 80, 160, 320)],
                             ("power", "power_pitch_inertial"))
    assert _decreasing(pitch_i), pitch_i
    assert pitch_i[-1] < 5e-3 and pitch_i[0] > 30 * pitch_i[-1], pitch_i
    # the total power reaches the span-error floor (~6e-5 at N = 200)
    assert power[0] > 50 * power[-1] and power[-1] < 2e-4, power


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_midpoint_and_gauss_agree_at_high_resolution(chi_star, truth):
    r = UBETEvaluator(Resolution(n_span=200, n_time=800, scheme="midpoint")).evaluate(chi_star)
    for name in ("lift", "power", "power_aero", "power_inertial", "power_pitch_rot", "lift_added_mass"):
        assert float(getattr(r, name)) == pytest.approx(float(getattr(truth, name)), rel=1.5e-4), name


# ----------------------------------------------------------------------------- default accuracy
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_default_resolution_within_0p1_percent_of_converged(converged_evaluator):
    """docs/model.md §8: the default resolution is within 0.1 % (floors 0.1 g, 1 mW) of converged,
    here on 8 random designs of the accuracy box (the 256-design check is a benchmark)."""
    u = torch.rand(8, 8, dtype=F64, generator=torch.Generator().manual_seed(2024))
    x = SPACE.from_unit(u)
    conv = converged_evaluator.evaluate(x)
    default = UBETEvaluator().evaluate(x)
    assert int(conv.nonconverged.sum()) == 0 and int(default.nonconverged.sum()) == 0
    assert float(rel_err(default.lift, conv.lift, LIFT_FLOOR).max()) < TOL
    assert float(rel_err(default.power, conv.power, POWER_FLOOR).max()) < TOL
    assert float(rel_err(default.power_aero, conv.power_aero, POWER_FLOOR).max()) < TOL
    assert float(rel_err(default.power_inertial, conv.power_inertial, POWER_FLOOR).max()) < TOL
    # and the plain midpoint baseline 100 x 600 agrees with the converged scheme too
    ref = UBETEvaluator(Resolution.reference()).evaluate(x[:3])
    assert float(rel_err(ref.lift, conv.lift[:3], LIFT_FLOOR).max()) < TOL
    assert float(rel_err(ref.power, conv.power[:3], POWER_FLOOR).max()) < TOL


# ----------------------------------------------------------------------------- time quadrature
def _grid_values(grid, fn):
    return fn(grid.sin_tau, grid.cos_tau).reshape(grid.sin_tau.shape[0], -1)


@pytest.mark.parametrize("c_theta", [0.5, 3.18, 5.0])
def test_gauss_time_mean_is_spectral(c_theta):
    grid = GaussQuarterTime.build(torch.tensor(c_theta, dtype=F64).reshape(1, 1, 1), 20, 8)
    # (1/pi) int_0^pi sin^4 = 3/8; int of cos(2 tau)^2 sin^2 (T/2-periodic, mirror-even)
    v = _grid_values(grid, lambda s, c: s**4)
    assert float(grid.mean(v)) == pytest.approx(3 / 8, rel=1e-14)
    v = _grid_values(grid, lambda s, c: (c * c - s * s) ** 2 * s * s)
    assert float(grid.mean(v)) == pytest.approx(1 / 4, rel=1e-13)  # (1/pi) int cos^2 2t sin^2 t = 1/4


@pytest.mark.parametrize("a", [0.1, 0.3, 0.7])
def test_gauss_positive_mean_of_crossing_history(a):
    """(1/pi) int_0^pi max(sin^2 - a, 0) dtau has a closed form; the rule converges to it."""
    ta = math.asin(math.sqrt(a))
    exact = ((math.pi - 2 * ta) * (0.5 - a) + math.sin(2 * ta) / 2) / math.pi
    errs = []
    for n_fine in (2, 8, 32):
        grid = GaussQuarterTime.build(torch.tensor(3.18, dtype=F64).reshape(1, 1, 1), 20, n_fine)
        v = _grid_values(grid, lambda s, c: s * s - a)
        errs.append(abs(float(grid.positive_mean(v)) / exact - 1))
    assert errs[-1] < 1e-7, errs
    # the midpoint rule converges much more slowly
    mid = MidpointTime.build(400, torch.zeros(1, dtype=F64))
    v = (mid.sin_tau**2 - a).reshape(1, -1)
    assert float(mid.positive_mean(v)) == pytest.approx(exact, rel=1e-4)


def test_gauss_positive_mean_of_strictly_positive_history_is_the_mean():
    grid = GaussQuarterTime.build(torch.tensor(3.18, dtype=F64).reshape(1, 1, 1), 14, 8)
    v = _grid_values(grid, lambda s, c: 1.5 + s * c * c)
    assert float(grid.positive_mean(v)) == pytest.approx(float(grid.mean(v)), rel=1e-15)
    assert float(grid.positive_mean(-v)) == 0.0


def test_gauss_positive_mean_exact_for_nonnegative_history_touching_zero():
    grid = GaussQuarterTime.build(torch.tensor(5.0, dtype=F64).reshape(1, 1, 1), 14, 8)
    v = _grid_values(grid, lambda s, c: torch.tanh(5 * s) ** 2 * c * c)
    assert bool((v >= 0).all())
    fine = GaussQuarterTime.build(torch.tensor(5.0, dtype=F64).reshape(1, 1, 1), 200, 8)
    exact = float(fine.mean(_grid_values(fine, lambda s, c: torch.tanh(5 * s) ** 2 * c * c)))
    assert float(grid.mean(v)) == pytest.approx(exact, rel=5e-6)  # Gauss alone: 2e-6
    assert float(grid.positive_mean(v)) == pytest.approx(float(grid.mean(v)), rel=1e-12)


def test_crossing_area_cubic_is_exact_for_cubics():
    # p(s) = (s - r)(1 + s^2 / 4) with its root r inside [0, 1]; positive side integrated exactly
    for r in (0.2, 0.5, 0.83):
        for sign in (1.0, -1.0):
            p = lambda s: sign * (s - r) * (1.0 + 0.25 * s * s)  # noqa: E731
            ys = [torch.tensor([p(s)], dtype=F64) for s in (-1.0, 0.0, 1.0, 2.0)]
            got = float(crossing_area_cubic(*ys, newton_steps=4))
            grid = torch.linspace(0.0, 1.0, 200001, dtype=F64)
            ref = float(torch.trapezoid(torch.clamp(sign * (grid - r) * (1 + 0.25 * grid * grid), min=0), grid))
            assert got == pytest.approx(ref, rel=1e-8), (r, sign)


def test_uniform_and_midpoint_grids():
    u = UniformTime.build(8, torch.zeros(1, dtype=F64))
    assert u.sin_tau.shape == (1, 1, 9) and float(u.sin_tau[0, 0, 4]) == 0.0  # exact zero at T/2
    m = MidpointTime.build(8, torch.zeros(1, dtype=F64))
    tau = (torch.arange(8, dtype=F64) + 0.5) * 2 * math.pi / 8
    assert torch.allclose(m.sin_tau.reshape(-1), torch.sin(tau), rtol=0, atol=1e-16)
    with pytest.raises(ValueError):
        MidpointTime.build(7, torch.zeros(1, dtype=F64))
    with pytest.raises(ValueError):
        GaussQuarterTime.build(torch.ones(1, 1, 1, dtype=F64), 5, 8)
