"""Acceptance tests of the quarter-elliptic planform (docs/model.md §2, P1-P2) and the span rules
(docs/model.md §8)."""

from __future__ import annotations

import math

import pytest
import torch
from scipy import integrate

from wingbo.physics import Resolution, UBETEvaluator
from wingbo.physics.geometry import Planform, gauss_legendre, span_grid

# docs/model.md §10: mean chord, area, aspect ratio, R2 at chi*
REF_MEAN_CHORD_MM = 40.80143
REF_AREA_MM2 = 7336.506
REF_ASPECT = 4.406953
REF_R2_MM = 156.0008
# docs/model.md §2 rounded values: c_bar = 40.80 mm, S = 7336.5 mm^2, AR = 4.407, R2 = 156.00 mm

# a few planforms [r0, L, C_R] in metres, including r0 = 0 and one far outside the box
PLANFORMS = [
    (0.07227, 0.17981, 0.05195),  # chi*
    (0.0, 0.1, 0.04),
    (0.1, 0.0789, 0.0587),
    (0.003, 0.25, 0.01),
]


def planform(r0, length, chord) -> Planform:
    t = lambda v: torch.tensor(v, dtype=torch.float64).reshape(1, 1, 1)  # noqa: E731
    return Planform(t(r0), t(length), t(chord))


def chord_np(r, r0, length, c_root):
    u = (r - r0) / length
    return c_root * math.sqrt(max(0.0, 1.0 - u * u))


def numeric_area_and_r2(r0, length, c_root):
    """Independent adaptive quadrature of (P1) and the definition of R2 (P2)."""
    area, _ = integrate.quad(chord_np, r0, r0 + length, args=(r0, length, c_root), epsabs=0, epsrel=1e-13,
                             limit=200)
    second, _ = integrate.quad(lambda r: r * r * chord_np(r, r0, length, c_root), r0, r0 + length,
                               epsabs=0, epsrel=1e-13, limit=200)
    return area, math.sqrt(second / area)


@pytest.mark.parametrize("r0,length,chord", PLANFORMS)
def test_closed_forms_vs_independent_quadrature(r0, length, chord):
    p = planform(r0, length, chord)
    area, r2 = numeric_area_and_r2(r0, length, chord)
    # S = L c_bar = L pi C_R / 4 (P1)
    assert float(p.area) == pytest.approx(length * math.pi * chord / 4, rel=1e-15)
    assert float(p.area) == pytest.approx(area, rel=1e-10)
    assert float(p.mean_chord) == pytest.approx(math.pi * chord / 4, rel=1e-15)
    assert float(p.aspect_ratio) == pytest.approx(length / (math.pi * chord / 4), rel=1e-15)
    # R2 = sqrt(r0^2 + 8/(3 pi) r0 L + L^2/4) (P2) equals the definition
    assert float(p.r2) == pytest.approx(math.sqrt(r0 * r0 + 8 / (3 * math.pi) * r0 * length + length**2 / 4),
                                        rel=1e-15)
    assert float(p.r2) == pytest.approx(r2, rel=1e-10)


@pytest.mark.parametrize("r0,length,chord", PLANFORMS)
def test_gauss_span_rule_integrates_planform_spectrally(r0, length, chord):
    p = planform(r0, length, chord)
    area, r2 = numeric_area_and_r2(r0, length, chord)
    for n, tol in ((6, 1e-6), (12, 1e-13), (24, 1e-13)):
        g = span_grid(p, n, "gauss")
        s = float((g.chord * g.weight).sum())
        m2 = float((g.radius**2 * g.chord * g.weight).sum())
        assert s == pytest.approx(area, rel=tol), n
        assert math.sqrt(m2 / s) == pytest.approx(r2, rel=tol), n


@pytest.mark.parametrize("r0,length,chord", PLANFORMS[:2])
def test_midpoint_span_rule_converges_at_order_1p5(r0, length, chord):
    """docs/model.md §8: the sqrt(1 - u^2) tip makes the midpoint rule O(N^-1.5)."""
    p = planform(r0, length, chord)
    area, r2 = numeric_area_and_r2(r0, length, chord)
    errors = []
    for n in (100, 400, 1600):
        g = span_grid(p, n, "midpoint")
        s = float((g.chord * g.weight).sum())
        errors.append(abs(s / area - 1))
    # N x 4 -> error / 4^1.5 = / 8
    for e0, e1 in zip(errors, errors[1:]):
        assert 6.0 < e0 / e1 < 10.0
    assert errors[-1] < 1e-4
    g = span_grid(p, 1600, "midpoint")
    s = float((g.chord * g.weight).sum())
    assert math.sqrt(float((g.radius**2 * g.chord * g.weight).sum()) / s) == pytest.approx(r2, rel=1e-4)


def test_span_grid_nodes_inside_span_and_chord_formula():
    p = planform(*PLANFORMS[0])
    r0, length, c_root = PLANFORMS[0]
    for rule in ("gauss", "midpoint"):
        g = span_grid(p, 9, rule)
        assert g.n == 9
        assert g.u.shape == g.radius.shape == g.chord.shape == g.weight.shape == (1, 9, 1)
        assert bool(((g.u > 0) & (g.u < 1)).all())
        assert torch.allclose(g.radius, r0 + length * g.u, rtol=1e-15, atol=0)
        assert torch.allclose(g.chord, c_root * torch.sqrt(1 - g.u**2), rtol=1e-13, atol=0)
        assert bool((g.weight > 0).all())
    with pytest.raises(ValueError, match="unknown span rule"):
        span_grid(p, 4, "trapezoid")


def test_gauss_legendre_nodes():
    x, w = gauss_legendre(5, torch.float64, "cpu")
    assert float(w.sum()) == pytest.approx(2.0, rel=1e-15)
    assert float((w * x**8).sum()) == pytest.approx(2 / 9, rel=1e-14)  # exact to degree 9
    with pytest.raises(ValueError):
        gauss_legendre(0, torch.float64, "cpu")


def test_reference_geometry_at_optimum(chi_star):
    """docs/model.md §10: c_bar = 40.80143 mm, S = 7336.506 mm^2, AR = 4.406953, R2 = 156.0008 mm."""
    r = UBETEvaluator().evaluate(chi_star)
    assert float(r.mean_chord) * 1e3 == pytest.approx(REF_MEAN_CHORD_MM, rel=1e-6)
    assert float(r.area) * 1e6 == pytest.approx(REF_AREA_MM2, rel=1e-6)
    assert float(r.aspect_ratio) == pytest.approx(REF_ASPECT, rel=1e-6)
    assert float(r.r2) * 1e3 == pytest.approx(REF_R2_MM, rel=1e-6)
    # and the wing mass rho_S S (docs/model.md §9: 0.79 g with rho_S = 0.1081 kg m^-2)
    assert float(r.wing_mass) == pytest.approx(0.1081 * REF_AREA_MM2 * 1e-6, rel=1e-6)
    assert float(r.wing_mass) * 1e3 == pytest.approx(0.79, abs=0.005)


def test_reference_geometry_is_independent_of_resolution(chi_star):
    a = UBETEvaluator(Resolution(n_span=3, n_time=4)).evaluate(chi_star)
    b = UBETEvaluator(Resolution(n_span=7, n_time=10, scheme="midpoint")).evaluate(chi_star)
    for name in ("mean_chord", "area", "aspect_ratio", "r2", "reynolds"):
        assert float(getattr(a, name)) == float(getattr(b, name)), name
