"""Acceptance tests of the model's symmetries (docs/model.md §5, §6, §8) and of the factored fast
scheme against the reference per-element path on the same quadrature."""

from __future__ import annotations

import math

import pytest
import torch

from wingbo.constants import DEFAULT_CONSTANTS, PhysicalConstants
from wingbo.physics import Resolution, UBETEvaluator
from wingbo.physics.evaluator import reference_cycle_means
from wingbo.physics.fast import fast_cycle_means
from wingbo.physics.fields import WingDesign, wing_histories
from wingbo.physics.geometry import span_grid
from wingbo.physics.quadrature import GaussQuarterTime, MidpointTime
from wingbo.space import PAPER_OPTIMUM, TABLE1_SPACE

F64 = torch.float64
# the box of docs/model.md §8's accuracy statement (f >= 1 Hz, phi_m >= 5 deg, C_theta >= 0.05)
SPACE = TABLE1_SPACE.with_bounds(f=(1.0, 30.0), phi_m=(5.0, 90.0), c_theta=(0.05, 5.0))


def designs(n: int, seed: int) -> torch.Tensor:
    u = torch.rand(n, 8, dtype=F64, generator=torch.Generator().manual_seed(seed))
    return torch.cat([torch.tensor([PAPER_OPTIMUM], dtype=F64), SPACE.from_unit(u)])


X = designs(5, 11)


# ----------------------------------------------------------------------------- zero means
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_rotational_and_inertial_vertical_means_vanish_midpoint():
    """The reference path integrates every component; R and I average to zero (docs/model.md §6)."""
    r = UBETEvaluator(Resolution(n_span=40, n_time=200, scheme="midpoint")).evaluate(X)
    scale = r.lift.abs().max()
    assert float(r.lift_rotational.abs().max()) < 1e-12 * float(scale)
    assert float(r.lift_inertial.abs().max()) < 1e-12 * float(scale)
    assert bool((r.lift_translational > 0).all())  # sanity: the test is not on a zero design


def test_rotational_and_inertial_vertical_means_vanish_in_histories():
    h = UBETEvaluator().histories(X, n_time=400)
    mean = lambda v: v[..., :-1].mean(-1)  # noqa: E731 - uniform grid, endpoint dropped
    scale = h.vertical.translational.abs().max()
    # the histories themselves are far from zero ...
    assert float(h.vertical.rotational.abs().max()) > 1e-3 * float(scale)
    assert float(h.vertical.inertial.abs().max()) > 1e-3 * float(scale)
    # ... but their cycle means vanish (odd about the mid-stroke / exact time derivatives)
    assert float(mean(h.vertical.rotational).abs().max()) < 1e-12 * float(scale)
    assert float(mean(h.vertical.inertial).abs().max()) < 1e-12 * float(scale)


def test_fast_scheme_zero_means_in_result():
    """The fast scheme sets the rotational mean to zero and integrates the inertial one; the
    latter is zero up to the 20-node quadrature error (largest for a sharp C_theta = 4.5)."""
    r = UBETEvaluator().evaluate(X)
    assert float(r.lift_rotational.abs().max()) == 0.0
    assert float((r.lift_inertial.abs() / r.lift.abs()).max()) < 1e-6


# ----------------------------------------------------------------------------- half-period symmetry
@pytest.mark.parametrize("group", ["vertical", "horizontal", "flap_power", "pitch_power"])
def test_half_period_symmetry_of_histories(group):
    """zeta forces and powers are T/2-periodic, eta forces T/2-antiperiodic (docs/model.md §8)."""
    m = 240
    h = UBETEvaluator().histories(X, n_time=m)
    for name, v in getattr(h, group).items():
        first, second = v[..., : m // 2], v[..., m // 2: m]
        scale = float(v.abs().max())
        assert scale > 0, (group, name)
        if group == "horizontal":
            err = (first + second).abs().max()
            assert float((first - second).abs().max()) > 1e-3 * scale  # not trivially periodic
        else:
            err = (first - second).abs().max()
        assert float(err) < 1e-13 * scale, (group, name)
    # positive-part sums inherit the periodicity
    for v in (h.power_aero, h.power_inertial, h.power_total):
        assert torch.allclose(v[..., : m // 2], v[..., m // 2: m], rtol=0, atol=1e-13 * float(v.abs().max()))


def test_quarter_period_mirror_of_translational_power():
    """t -> T/2 - t: theta, V_T, psi are even about T/4, so the translational flapping power
    (a function of them only) is mirror-symmetric in each half-stroke (docs/model.md §8)."""
    m = 240
    h = UBETEvaluator().histories(X, n_time=m)
    v = h.flap_power.translational[..., : m // 2 + 1]
    assert torch.allclose(v, v.flip(-1), rtol=0, atol=1e-12 * float(v.abs().max()))
    z = h.vertical.translational[..., : m // 2 + 1]
    assert torch.allclose(z, z.flip(-1), rtol=0, atol=1e-12 * float(z.abs().max()))


def test_half_period_means_equal_full_period_means():
    """Evaluating (0, T/2) only gives the same means (docs/model.md §8)."""
    ev = UBETEvaluator()
    m = 400
    h = ev.histories(X, n_time=m)
    for group in (h.vertical, h.flap_power, h.pitch_power):
        for name, v in group.items():
            full = v[..., :m].mean(-1)
            half = v[..., : m // 2].mean(-1)
            assert torch.allclose(full, half, rtol=0, atol=1e-14 * float(v.abs().max())), name


def test_time_grid_of_histories():
    ev = UBETEvaluator()
    h = ev.histories(X[:1], n_time=8)
    f = float(X[0, 3])
    assert torch.allclose(h.time[0], torch.arange(9, dtype=F64) / (8 * f), rtol=1e-14, atol=0)
    assert torch.allclose(h.phi[0], math.radians(65.88) * torch.cos(2 * math.pi * torch.arange(9, dtype=F64) / 8),
                          rtol=0, atol=1e-15)
    # theta_r = pi/2 + theta_rm G: pi/2 at the reversals, pi/2 +- theta_rm at mid-stroke
    assert float(h.theta_r_root[0, 0]) == pytest.approx(0.5 * math.pi, abs=1e-15)
    assert float(h.theta_r_root[0, 2]) == pytest.approx(0.5 * math.pi + math.radians(39.01), abs=1e-14)
    assert float(h.theta_r_tip[0, 6]) == pytest.approx(0.5 * math.pi - math.radians(75.96), abs=1e-14)


def test_history_shapes_follow_batch_shape():
    ev = UBETEvaluator()
    h = ev.histories(X[:4].reshape(2, 2, 8), n_time=10, n_span=8)
    assert h.time.shape == (2, 2, 11)
    for group in (h.vertical, h.horizontal, h.flap_power, h.pitch_power):
        for _, v in group.items():
            assert v.shape == (2, 2, 11)


# ----------------------------------------------------------------------------- fast == reference
GRIDS = [(6, 20, 8), (9, 14, 16)]
X_FAST = torch.cat([X, designs(6, 23)[1:]])


def _same_grid(n_span, n_time, n_fine, x=X_FAST):
    design = WingDesign.from_si(TABLE1_SPACE.to_si(x))
    span = span_grid(design.planform, n_span, "gauss")
    grid = GaussQuarterTime.build(design.c_theta, n_time, n_fine)
    return design, span, grid


@pytest.mark.parametrize("n_span,n_time,n_fine", GRIDS)
def test_fast_scheme_equals_reference_physics_on_same_gauss_grid(n_span, n_time, n_fine):
    """``fast_cycle_means`` (factored) against the reference per-element path
    (``wing_histories``, every force on every element) on the same Gauss quarter grid, with
    the same positive-part rule: nodewise for T and R (sign-definite on each quarter,
    docs/model.md §8, as the fast scheme integrates them) and ``grid.positive_mean`` for A
    and I. Agreement ~1e-10 relative, i.e. the factorisation is exact."""
    design, span, grid = _same_grid(n_span, n_time, n_fine)
    fast = fast_cycle_means(design, span, grid, DEFAULT_CONSTANTS)
    h = wing_histories(design, span, grid.sin_tau, grid.cos_tau, DEFAULT_CONSTANTS, grid.mirrored)
    assert int(fast.inflow.nonconverged.sum()) == 0 and int(h.inflow.nonconverged.sum()) == 0
    assert torch.allclose(fast.reynolds, h.reynolds.reshape(-1), rtol=1e-15, atol=0)
    lift = h.vertical.map(grid.mean)
    lift_scale = float(lift.total().abs().max())
    for (name, a), (_, b) in zip(fast.lift.items(), lift.items()):
        assert torch.allclose(a, b, rtol=0, atol=1e-10 * lift_scale), ("lift", name)
        if name in ("translational", "added_mass"):
            assert torch.allclose(a, b, rtol=1e-10, atol=0), ("lift", name)
    nodewise = lambda v: grid.mean(torch.clamp(v, min=0.0))  # noqa: E731
    for label, fc, hist in (("flap", fast.flap, h.flap_power), ("pitch", fast.pitch, h.pitch_power)):
        for name, a in fc.items():
            v = getattr(hist, name)
            b = nodewise(v) if name in ("translational", "rotational") else grid.positive_mean(v)
            assert float(((a - b).abs() / b.abs()).max()) < 1e-10, (label, name)
            assert bool((b > 0).all()), (label, name)  # non-trivial comparison
    p_net = grid.mean(h.flap_power.inertial + h.pitch_power.inertial)
    assert torch.allclose(fast.inertial_net, p_net, rtol=1e-10, atol=0)


@pytest.mark.parametrize("n_span,n_time,n_fine", GRIDS)
def test_fast_scheme_equals_reference_cycle_means_added_mass_and_inertia(n_span, n_time, n_fine):
    """``reference_cycle_means`` on the Gauss grid: lift and the A and I powers equal the
    fast scheme's to ~1e-10 (both use ``positive_mean`` for A and I)."""
    design, span, grid = _same_grid(n_span, n_time, n_fine)
    fast = fast_cycle_means(design, span, grid, DEFAULT_CONSTANTS)
    lift, flap, pitch, p_net, _, _ = reference_cycle_means(design, span, grid, DEFAULT_CONSTANTS)
    assert torch.allclose(fast.lift.total(), lift.total(), rtol=1e-10, atol=0)
    for fc, rc in ((fast.flap, flap), (fast.pitch, pitch)):
        assert torch.allclose(fc.added_mass, rc.added_mass, rtol=1e-10, atol=0)
        assert torch.allclose(fc.inertial, rc.inertial, rtol=1e-10, atol=0)
    assert torch.allclose(fast.inertial_net, p_net, rtol=1e-10, atol=0)


@pytest.mark.parametrize("n_span,n_time,n_fine", GRIDS[1:])
def test_fast_scheme_equals_reference_cycle_means_all_components(n_span, n_time, n_fine):
    design, span, grid = _same_grid(n_span, n_time, n_fine)
    fast = fast_cycle_means(design, span, grid, DEFAULT_CONSTANTS)
    _, flap, pitch, _, _, _ = reference_cycle_means(design, span, grid, DEFAULT_CONSTANTS)
    for fc, rc in ((fast.flap, flap), (fast.pitch, pitch)):
        for (name, a), (_, b) in zip(fc.items(), rc.items()):
            assert float(((a - b).abs() / b.abs()).max()) < 1e-10, name


def test_evaluator_gauss_scheme_is_the_fast_scheme():
    res = Resolution()
    r = UBETEvaluator(res).evaluate(X)
    design = WingDesign.from_si(TABLE1_SPACE.to_si(X))
    span = span_grid(design.planform, res.n_span, "gauss")
    grid = GaussQuarterTime.build(design.c_theta, res.n_time, res.n_fine)
    fast = fast_cycle_means(design, span, grid, DEFAULT_CONSTANTS)
    assert torch.equal(r.lift, fast.lift.total())
    p_fast = sum(a + b for (_, a), (_, b) in zip(fast.flap.items(), fast.pitch.items()))
    assert torch.allclose(r.power, p_fast, rtol=1e-14, atol=0)
    assert torch.equal(r.power_inertial_net, fast.inertial_net)


def test_midpoint_evaluator_is_reference_path_on_midpoint_grid():
    res = Resolution(n_span=20, n_time=40, scheme="midpoint")
    r = UBETEvaluator(res).evaluate(X)
    design = WingDesign.from_si(TABLE1_SPACE.to_si(X))
    lift, flap, pitch, p_net, _, _ = reference_cycle_means(design, span_grid(design.planform, 20, "midpoint"),
                                                           MidpointTime.build(40, X), DEFAULT_CONSTANTS)
    assert torch.equal(r.lift, lift.total())
    assert torch.equal(r.power_flap_trans, flap.translational)
    assert torch.equal(r.power_inertial_net, p_net)


def test_mirror_symmetry_of_the_stroke():
    """The two half-strokes mirror each other: shifting the time origin by T/2 (phi -> -phi)
    leaves every cycle mean unchanged; a second check of the symmetry with other constants."""
    consts = PhysicalConstants(air_density=1.225, viscosity=1.789e-5, wing_areal_density=0.05)
    design = WingDesign.from_si(TABLE1_SPACE.to_si(X))
    span = span_grid(design.planform, 12, "midpoint")
    grid = MidpointTime.build(48, X)
    shifted = MidpointTime(-grid.sin_tau, -grid.cos_tau)  # tau + pi
    a = reference_cycle_means(design, span, grid, consts)
    b = reference_cycle_means(design, span, shifted, consts)
    for ca, cb in zip(a[:3], b[:3]):
        for (name, va), (_, vb) in zip(ca.items(), cb.items()):
            assert torch.allclose(va, vb, rtol=1e-12, atol=1e-18), name
