"""Acceptance tests of differentiability (docs/model.md §8): ``torch.autograd.gradcheck`` in float64
of lift and power with respect to all 8 inputs, also near the singular limits, and finite
gradients exactly at them.

The positive parts (P48) make the power piecewise smooth; the designs below are generic
points (no positive-part kink within the finite-difference step), and gradcheck's
tolerances (eps = 1e-6, atol = 1e-8, rtol = 1e-4) are far below the size of any kink jump.
"""

from __future__ import annotations

import math

import pytest
import torch

from wingbo.physics import Resolution, UBETEvaluator
from wingbo.space import PAPER_OPTIMUM

F64 = torch.float64
NAMES = ["r0", "L", "C_R", "f", "phi_m", "theta_root", "theta_tip", "c_theta"]


def design(**changes) -> list[float]:
    x = list(PAPER_OPTIMUM)
    for k, v in changes.items():
        x[NAMES.index(k)] = v
    return x


POINTS = {
    "optimum": design(),
    "small-f": design(f=0.05),
    "small-phi_m": design(phi_m=0.5),
    "small-c_theta": design(c_theta=1e-3),
    "series-c_theta": design(c_theta=5e-5),  # below the 1e-4 series switch
    "large-c_theta": design(c_theta=4.9),
    "r0-near-0": design(r0=0.5),
    "theta-near-90": design(theta_root=85.0, theta_tip=89.5),
    "theta-near-0": design(theta_root=0.5, theta_tip=1.0),
    "interior": [50.0, 130.0, 48.0, 15.0, 45.0, 45.0, 45.0, 2.5],
}

EV = UBETEvaluator()


def gradcheck(fn, x):
    return torch.autograd.gradcheck(fn, (x,), eps=1e-6, atol=1e-8, rtol=1e-4, raise_exception=True)


@pytest.mark.parametrize("output", ["lift", "power"])
@pytest.mark.parametrize("point", list(POINTS))
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_gradcheck_default_resolution(point, output):
    x = torch.tensor([POINTS[point]], dtype=F64, requires_grad=True)
    assert gradcheck(lambda x: getattr(EV.evaluate(x), output), x)


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_gradcheck_batch_and_all_power_components():
    """One call over a batch of designs: the Jacobian is block diagonal and each block
    matches finite differences, for the power split too."""
    x = torch.tensor([POINTS["optimum"], POINTS["interior"], POINTS["theta-near-90"]], dtype=F64,
                     requires_grad=True)

    def outputs(x):
        r = EV.evaluate(x)
        return r.power_aero, r.power_inertial, r.lift_added_mass, r.reynolds

    assert torch.autograd.gradcheck(outputs, (x,), eps=1e-6, atol=1e-8, rtol=1e-4)


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_gradcheck_midpoint_scheme():
    ev = UBETEvaluator(Resolution(n_span=16, n_time=40, scheme="midpoint"))
    x = torch.tensor([POINTS["optimum"]], dtype=F64, requires_grad=True)
    assert gradcheck(lambda x: ev.evaluate(x).lift, x)
    assert gradcheck(lambda x: ev.evaluate(x).power, x)


def test_gradcheck_float64_reynolds_closed_form():
    """Re = rho 4 phi_m f R2 c_bar / mu: analytic gradient vs autograd."""
    x = torch.tensor([POINTS["optimum"]], dtype=F64, requires_grad=True)
    re = EV.evaluate(x).reynolds
    (g,) = torch.autograd.grad(re.sum(), x)
    r0, length, c_r, f, phi = [float(v) for v in x.detach()[0, :5]]
    r2 = math.sqrt(r0**2 + 8 / (3 * math.pi) * r0 * length + length**2 / 4)
    v = float(re.detach())
    assert float(g[0, 3]) == pytest.approx(v / f, rel=1e-12)
    assert float(g[0, 4]) == pytest.approx(v / phi, rel=1e-12)
    assert float(g[0, 2]) == pytest.approx(v / c_r, rel=1e-12)
    assert float(g[0, 0]) == pytest.approx(v * (2 * r0 + 8 / (3 * math.pi) * length) / (2 * r2**2), rel=1e-12)
    assert float(g[0, 1]) == pytest.approx(v * (8 / (3 * math.pi) * r0 + length / 2) / (2 * r2**2), rel=1e-12)
    assert float(g[0, 5:].abs().max()) == 0.0


# ----------------------------------------------------------------------------- at the limits
AT_LIMITS = {
    "f=0": design(f=0.0),
    "phi_m=0": design(phi_m=0.0),
    "c_theta=0": design(c_theta=0.0),
    "r0=0": design(r0=0.0),
    "theta=0": design(theta_root=0.0, theta_tip=0.0),
    "theta=90": design(theta_root=90.0, theta_tip=90.0),
    "f=0,phi_m=0,c_theta=0": design(f=0.0, phi_m=0.0, c_theta=0.0),
}


def grads(ev, x_list):
    x = torch.tensor([x_list], dtype=F64, requires_grad=True)
    r = ev.evaluate(x)
    out = {}
    for name in ("lift", "power", "power_aero", "power_inertial"):
        (out[name],) = torch.autograd.grad(getattr(r, name).sum(), x, retain_graph=True)
    return out


@pytest.mark.parametrize("res", [Resolution(), Resolution(n_span=20, n_time=40, scheme="midpoint")],
                         ids=["gauss", "midpoint"])
@pytest.mark.parametrize("point", list(AT_LIMITS))
def test_gradients_finite_at_singular_limits(point, res):
    for name, g in grads(UBETEvaluator(res), AT_LIMITS[point]).items():
        assert bool(torch.isfinite(g).all()), (point, name)


def test_gradient_at_f_zero_is_zero_and_correct():
    """Lift ~ f^2 and power ~ f^3 near f = 0: every derivative vanishes there."""
    g = grads(EV, AT_LIMITS["f=0"])
    for name, v in g.items():
        assert float(v.abs().max()) == 0.0, name
    h = 1e-4
    r = EV.evaluate(torch.tensor([design(f=h)], dtype=F64))
    assert float(r.lift) / h < 1e-4 * float(EV.evaluate(torch.tensor([design(f=1.0)], dtype=F64)).lift)


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_gradient_at_c_theta_zero():
    """Every output is even in C_theta, so d/dC_theta = 0 at 0; the other derivatives are
    smooth there and match central differences."""
    g = grads(EV, AT_LIMITS["c_theta=0"])
    for name, v in g.items():
        assert float(v[0, 7]) == 0.0, name
    x0 = torch.tensor([AT_LIMITS["c_theta=0"]], dtype=F64)
    for j in range(7):
        h = 1e-6 * max(1.0, abs(float(x0[0, j])))
        xp, xm = x0.clone(), x0.clone()
        xp[0, j] += h
        xm[0, j] -= h
        fd = (EV.evaluate(xp).lift - EV.evaluate(xm).lift) / (2 * h)
        assert float(g["lift"][0, j]) == pytest.approx(float(fd), rel=1e-5, abs=1e-12), NAMES[j]


def one_sided(ev, x_list, j, h=1e-6):
    """Second-order forward difference of the lift in variable j."""
    x0 = torch.tensor([x_list], dtype=F64)
    x1, x2 = x0.clone(), x0.clone()
    x1[0, j] += h
    x2[0, j] += 2 * h
    f0, f1, f2 = (float(ev.evaluate(x).lift) for x in (x0, x1, x2))
    return (-3 * f0 + 4 * f1 - f2) / (2 * h)


def test_lift_gradient_at_zero_pitch_amplitude_is_the_one_sided_derivative():
    """At theta_rm = 0 (the box edge) the lift is smooth from inside the box; the default
    scheme's gradient equals the one-sided derivative."""
    g = grads(EV, AT_LIMITS["theta=0"])["lift"]
    for j in (5, 6):
        fd = one_sided(EV, AT_LIMITS["theta=0"], j)
        assert fd > 1e-3
        assert float(g[0, j]) == pytest.approx(fd, rel=1e-4), NAMES[j]


def test_lift_gradient_at_zero_pitch_amplitude_midpoint_scheme():
    ev = UBETEvaluator(Resolution(n_span=20, n_time=40, scheme="midpoint"))
    g = grads(ev, AT_LIMITS["theta=0"])["lift"]
    for j in (5, 6):
        fd = one_sided(ev, AT_LIMITS["theta=0"], j)
        assert float(g[0, j]) == pytest.approx(fd, rel=1e-3), NAMES[j]
