"""Acceptance tests of the physical-branch inflow solve (docs/model.md §4.2, P13).

Notation: psi = arctan(V_i / V_T), lambda = tan psi, alpha = theta - psi, and the bounded
residual g(psi) = kappa [C_L(alpha) cos psi - C_D(alpha) sin psi] - sin^2 psi. The tests
compute g, C_L and C_D themselves from (P11)-(P13); only the root comes from the solver.
"""

from __future__ import annotations

import math

import pytest
import torch

from wingbo.physics.aero import ForceCoefficients, force_coefficients, reynolds_number, solve_inflow

F64 = torch.float64
RE_OPT = 12735.58  # docs/model.md §10


def coeffs(re: float) -> ForceCoefficients:
    return force_coefficients(torch.tensor(re, dtype=F64).reshape(1, 1, 1))


def cl_cd(alpha, c: ForceCoefficients):
    """(P11), (P12)."""
    return c.lift_slope * torch.sin(2 * alpha), c.drag_base + c.drag_slope * (1 - torch.cos(2 * alpha))


def residual_g(psi, theta, kappa, c):
    cl, cd = cl_cd(theta - psi, c)
    return kappa * (cl * torch.cos(psi) - cd * torch.sin(psi)) - torch.sin(psi) ** 2


def residual_p13(lam, theta, kappa, c):
    cl, cd = cl_cd(theta - torch.atan(lam), c)
    return kappa * torch.sqrt(1 + lam * lam) * (cl - lam * cd) - lam * lam


def solve(theta: torch.Tensor, kappa: torch.Tensor, c: ForceCoefficients, **kw):
    """theta ``1 x 1 x M`` (or broadcastable), kappa ``1 x K x 1`` -> psi ``1 x K x M``."""
    theta = theta.expand(1, kappa.shape[1], theta.shape[-1])
    sol = solve_inflow(theta, torch.sin(theta), torch.cos(theta), kappa, c, **kw)
    return 2 * torch.atan(sol.half_tan), sol


def bisect_root(theta, kappa, c, iters=64):
    """Independent reference: bisection of g on [0, theta] (g(0) >= 0 > g(theta))."""
    theta = theta.expand(1, kappa.shape[1], theta.shape[-1]).clone()
    lo, hi = torch.zeros_like(theta), theta.clone()
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        pos = residual_g(mid, theta, kappa, c) > 0
        lo, hi = torch.where(pos, mid, lo), torch.where(pos, hi, mid)
    return 0.5 * (lo + hi)


THETA = torch.linspace(0, 0.5 * math.pi, 91, dtype=F64)[1:].reshape(1, 1, -1)  # (0, 90] deg, 1 deg steps
KAPPA = torch.logspace(-3, 2, 41, dtype=F64).reshape(1, -1, 1)  # docs/model.md §4.2 scan range


def test_force_coefficients_p11_p12():
    c = coeffs(RE_OPT)
    assert float(c.lift_slope) == pytest.approx(1.966 - 3.94 * RE_OPT**-0.429, rel=1e-15)
    assert float(c.drag_base) == pytest.approx(RE_OPT**-0.764, rel=1e-14)
    assert float(c.drag_slope) == pytest.approx(1.873 - 3.14 * RE_OPT**-0.369, rel=1e-15)
    # Re >= 1 guard inside the coefficients (f = 0 gives Re = 0, docs/model.md §8)
    c0, c1 = force_coefficients(torch.zeros(1, dtype=F64)), force_coefficients(torch.ones(1, dtype=F64))
    for a, b in ((c0.lift_slope, c1.lift_slope), (c0.drag_base, c1.drag_base), (c0.drag_slope, c1.drag_slope)):
        assert torch.isfinite(a).all() and torch.equal(a, b)


def test_reynolds_number_p10():
    # Re = rho 4 phi_m f R2 c_bar / mu (docs/model.md §4.1) at chi* (R2 and c_bar from §10)
    t = lambda v: torch.tensor(v, dtype=F64)  # noqa: E731
    re = reynolds_number(t(math.radians(65.88)), t(6.54), t(0.1560008), t(0.04080143), 1.204, 1.81e-5)
    assert float(re) == pytest.approx(RE_OPT, rel=1e-6)


@pytest.mark.parametrize("re", [100.0, RE_OPT, 1e5])
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_solver_converges_on_theta_kappa_grid_and_matches_bisection(re):
    c = coeffs(re)
    psi, sol = solve(THETA, KAPPA, c)
    assert int(sol.nonconverged.sum()) == 0
    assert sol.nonconverged.dtype == torch.int64
    # physical branch: psi in [0, theta], i.e. lambda >= 0 (downwash)
    theta = THETA.expand_as(psi)
    assert bool((psi >= 0).all()) and bool((psi <= theta).all())
    # the root is the one an independent bisection on [0, theta] finds
    ref = bisect_root(THETA, KAPPA, c)
    assert float((psi - ref).abs().max()) < 1e-10
    # residuals of the bounded form and of (P13) itself are small
    g = residual_g(psi, theta, KAPPA, c)
    cl, cd = cl_cd(theta - psi, c)
    scale = KAPPA * (cl.abs() + cd.abs()) + torch.sin(psi) ** 2
    assert float((g.abs() / scale).max()) < 1e-9
    lam = torch.tan(psi)
    r13 = residual_p13(lam, theta, KAPPA, c)
    scale13 = KAPPA * torch.sqrt(1 + lam * lam) * (cl.abs() + lam * cd.abs()) + lam * lam
    assert float((r13.abs() / scale13).max()) < 1e-9


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_root_is_unique_in_zero_theta():
    """docs/model.md §4.2: over theta in (0, 90) deg and kappa in [1e-3, 1e2] g has one sign change
    on [0, theta] (g(0) = kappa C_L(theta) > 0 > g(theta)). At theta = 90 deg g(0) = 0
    (see the continuous-branch test)."""
    c = coeffs(RE_OPT)
    frac = torch.cat([torch.zeros(1, dtype=F64), torch.logspace(-9, -3, 100, dtype=F64),
                      torch.linspace(0, 1, 1001, dtype=F64)[2:]]).reshape(-1, 1, 1, 1)  # psi = frac * theta
    theta = THETA[..., :-1].expand(1, KAPPA.shape[1], -1)
    g = residual_g(frac * theta, theta, KAPPA, c)  # F x 1 x K x M
    assert bool((g[0] > 0).all()) and bool((g[-1] < 0).all())
    changes = ((g[1:] * g[:-1]) < 0).sum(0)
    assert int(changes.min()) == 1 and int(changes.max()) == 1


def test_spurious_negative_root_exists_but_is_never_returned():
    """(P13) on the whole lambda axis has a negative (upwash) root; the solver never returns it."""
    c = coeffs(RE_OPT)
    theta = torch.tensor([math.radians(80.0)], dtype=F64).reshape(1, 1, 1)
    kappa = torch.tensor([0.5], dtype=F64).reshape(1, 1, 1)
    lam = -torch.logspace(-4, 1, 5001, dtype=F64)
    r = residual_p13(lam, theta.reshape(()), kappa.reshape(()), c)
    r = r.reshape(-1)
    assert bool(((r[1:] * r[:-1]) < 0).any())  # a negative root exists
    psi, _ = solve(theta, kappa, c)
    assert float(psi) > 0
    # the worst case for a naive Newton from lambda = 0 (theta > 75.9 deg, near reversal)
    th = torch.deg2rad(torch.linspace(76, 90, 57, dtype=F64)).reshape(1, 1, -1)
    psi, sol = solve(th, KAPPA, c)
    assert bool((psi >= 0).all()) and int(sol.nonconverged.sum()) == 0


def test_lambda_vanishes_with_kappa():
    """As kappa -> 0, psi^2 ~ kappa C_L(theta): lambda -> 0 like sqrt(kappa)."""
    c = coeffs(RE_OPT)
    theta = torch.deg2rad(torch.tensor([15.0, 45.0, 75.0], dtype=F64)).reshape(1, 1, -1)
    kappa = torch.logspace(-10, -4, 7, dtype=F64).reshape(1, -1, 1)
    psi, sol = solve(theta, kappa, c)
    assert int(sol.nonconverged.sum()) == 0
    lam = torch.tan(psi)
    assert bool((lam[:, 1:] < lam[:, :-1]).logical_not().all())  # increases with kappa
    cl0 = c.lift_slope * torch.sin(2 * theta)
    ratio = lam / torch.sqrt(kappa * cl0)
    assert torch.allclose(ratio[:, :3], torch.ones_like(ratio[:, :3]), rtol=1e-3, atol=0)
    assert float(lam.max()) < 0.05
    # kappa = 0 exactly (a zero-chord tip) gives no inflow
    psi0, _ = solve(theta, torch.zeros(1, 1, 1, dtype=F64), c)
    assert float(psi0.abs().max()) == 0.0


def test_theta_half_pi_takes_the_continuous_branch():
    """At theta = pi/2 psi = 0 is also a root; the solver keeps the continuous branch
    psi ~ (2 a_L - d0 - 2 d1) kappa (docs/model.md §4.2)."""
    c = coeffs(RE_OPT)
    slope = float(2 * c.lift_slope - c.drag_base - 2 * c.drag_slope)
    assert slope == pytest.approx(0.24, abs=0.005)
    kappa = torch.tensor([1e-6, 1e-4, 1e-2, 0.1, 1.0], dtype=F64).reshape(1, -1, 1)
    eps = [0.0, 1e-14, 1e-12, 1e-10, 1e-8]
    theta = torch.tensor([0.5 * math.pi - e for e in eps], dtype=F64).reshape(1, 1, -1)
    psi, sol = solve(theta, kappa, c)
    assert int(sol.nonconverged.sum()) == 0
    at_half_pi = psi[..., 0]
    assert bool((at_half_pi > 0).all())
    # continuous in theta across pi/2 (the root moves like sqrt(kappa eps) below pi/2)
    assert float(((psi[..., 1:3] - psi[..., :1]).abs() / psi[..., :1]).max()) < 1e-4
    # small-kappa slope
    assert float(at_half_pi[0, 0]) / 1e-6 == pytest.approx(slope, rel=1e-4)
    # just below pi/2 (where g(0) > 0 is unambiguous) it is the root bisection finds
    ref = bisect_root(theta[..., 2:], kappa, c)
    assert torch.allclose(psi[..., 2:], ref, rtol=1e-6, atol=0)
    # a spurious psi = 0 would give no lift at all: the continuous root is bisection's limit
    ref_limit = bisect_root(torch.tensor([0.5 * math.pi - 1e-15], dtype=F64).reshape(1, 1, 1), kappa, c)
    assert torch.allclose(at_half_pi, ref_limit[..., 0], rtol=1e-5, atol=0)


def test_special_cases_zero_theta_and_negative_lift_slope():
    kappa = KAPPA
    # theta = 0: psi = 0 exactly
    psi, _ = solve(torch.zeros(1, 1, 1, dtype=F64), kappa, coeffs(RE_OPT))
    assert float(psi.abs().max()) == 0.0
    # a_L <= 0 happens only for Re < 5: psi = 0 there
    c = coeffs(4.0)
    assert float(c.lift_slope) <= 0
    psi, sol = solve(THETA, kappa, c)
    assert float(psi.abs().max()) == 0.0 and int(sol.nonconverged.sum()) == 0


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_float32_solver():
    c = force_coefficients(torch.tensor(RE_OPT, dtype=torch.float32).reshape(1, 1, 1))
    th = THETA.float().expand(1, KAPPA.shape[1], -1)
    sol = solve_inflow(th, torch.sin(th), torch.cos(th), KAPPA.float(), c)
    assert sol.half_tan.dtype == torch.float32
    assert int(sol.nonconverged.sum()) == 0
    ref = bisect_root(THETA, KAPPA, coeffs(RE_OPT))
    assert float((2 * torch.atan(sol.half_tan.double()) - ref).abs().max()) < 1e-5


def test_inflow_gradient_is_the_implicit_function_gradient():
    """d psi / d(theta, kappa) by autograd equals -g_x / g_psi at the root (docs/model.md §8)."""
    c = coeffs(RE_OPT)
    theta = torch.deg2rad(torch.tensor([20.0, 50.0, 85.0], dtype=F64)).reshape(1, 1, 3).requires_grad_(True)
    kappa = torch.tensor([0.01, 0.3, 3.0], dtype=F64).reshape(1, 3, 1).requires_grad_(True)
    th = theta.expand(1, 3, 3)
    psi = 2 * torch.atan(solve_inflow(th, torch.sin(th), torch.cos(th), kappa, c).half_tan)
    d_theta, d_kappa = torch.autograd.grad(psi.sum(), (theta, kappa))
    # partial derivatives of the test's own g, elementwise on the 3 x 3 grid
    p0, t0, k0 = psi.detach(), th.detach(), kappa.detach().expand(1, 3, 3)
    g_psi = _elementwise(lambda x: residual_g(x, t0, k0, c), p0)
    g_th = _elementwise(lambda x: residual_g(p0, x, k0, c), t0)
    g_k = _elementwise(lambda x: residual_g(p0, t0, x, c), k0)
    assert torch.allclose(d_theta, (-g_th / g_psi).sum(1, keepdim=True), rtol=1e-8, atol=0)
    assert torch.allclose(d_kappa, (-g_k / g_psi).sum(2, keepdim=True), rtol=1e-8, atol=0)


def _elementwise(fn, x):
    """Derivative of an elementwise function fn(x) with respect to each element of x."""
    x = x.clone().requires_grad_(True)
    (d,) = torch.autograd.grad(fn(x).sum(), x)
    return d


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_gradcheck_solve_inflow():
    c = coeffs(RE_OPT)

    def psi_of(theta, kappa):
        th = theta.expand(1, 2, 3)
        return 2 * torch.atan(solve_inflow(th, torch.sin(th), torch.cos(th), kappa, c).half_tan)

    theta = torch.deg2rad(torch.tensor([10.0, 45.0, 89.0], dtype=F64)).reshape(1, 1, 3).requires_grad_(True)
    kappa = torch.tensor([0.05, 2.0], dtype=F64).reshape(1, 2, 1).requires_grad_(True)
    assert torch.autograd.gradcheck(psi_of, (theta, kappa), eps=1e-7, atol=1e-9, rtol=1e-6)
