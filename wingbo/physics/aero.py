"""Aerodynamics of one blade element: Reynolds number, force coefficients and the
physical-branch inflow solve (docs/model.md §4.1-4.2, P6-P13).

Shapes: per-design ``B x 1 x 1``; fields ``B x N x M`` (broadcasting allowed). SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from wingbo.physics.compile_support import compile_excluded

__all__ = ["ForceCoefficients", "force_coefficients", "reynolds_number", "InflowSolution", "solve_inflow"]


def reynolds_number(phi_m: Tensor, frequency: Tensor, r2: Tensor, mean_chord: Tensor,
                    air_density: float, viscosity: float) -> Tensor:
    """Re = rho U_ref c_bar / mu with U_ref = 4 phi_m f R2 (P9, P10, P39); phi_m in rad."""
    return (air_density / viscosity) * 4.0 * phi_m * frequency * r2 * mean_chord


@dataclass(frozen=True)
class ForceCoefficients:
    """C_L = a_L sin 2a (P11); C_D = d0 + d1 (1 - cos 2a) (P12). Each ``B x 1 x 1``."""

    lift_slope: Tensor  # a_L
    drag_base: Tensor  # d0
    drag_slope: Tensor  # d1


def force_coefficients(reynolds: Tensor) -> ForceCoefficients:
    """a_L = 1.966 - 3.94 Re^-0.429, d0 = Re^-0.764, d1 = 1.873 - 3.14 Re^-0.369 (P11, P12),
    with Re >= 1 inside the coefficients (docs/model.md §8 guard; f = 0 gives Re = 0)."""
    re = torch.clamp(reynolds, min=1.0)
    return ForceCoefficients(
        lift_slope=1.966 - 3.94 * re.pow(-0.429),
        drag_base=re.pow(-0.764),
        drag_slope=1.873 - 3.14 * re.pow(-0.369),
    )


@dataclass(frozen=True)
class InflowSolution:
    """Inflow angle psi = arctan(V_i / V_T) as t = tan(psi/2), ``B x N x M``, plus
    solver diagnostics: ``iterations`` (Newton steps taken), ``nonconverged`` (per design,
    ``B`` int64: points whose last step exceeded the tolerance)."""

    half_tan: Tensor
    iterations: int
    nonconverged: Tensor

    @property
    def sin(self) -> Tensor:
        t = self.half_tan
        return 2.0 * t / (1.0 + t * t)

    @property
    def cos(self) -> Tensor:
        t = self.half_tan
        t2 = t * t
        return (1.0 - t2) / (1.0 + t2)


def _coefficients(kappa_lift: Tensor, kappa_drag0: Tensor, kappa_drag1: Tensor, s2th: Tensor,
                  c2th: Tensor) -> tuple[Tensor, ...]:
    """Coefficients p0..p4 of P(t) = g(psi) (1 + t^2)^3, t = tan(psi/2), a polynomial of degree 6.

    With g(psi) = kappa [C_L(theta - psi) cos psi - C_D(theta - psi) sin psi] - sin^2 psi (the
    bounded form of P13, docs/model.md §4.2), sin psi = 2t/(1+t^2), cos psi = (1-t^2)/(1+t^2), and
    X = kappa a_L sin 2theta, V = kappa a_L cos 2theta, W = kappa d1 cos 2theta,
    Z = kappa d1 sin 2theta, K0 = kappa (d0 + d1):

        P(t) = X + p1 t + p2 t^2 + p3 t^3 + p4 t^4 + p1 t^5 - X t^6,
        p1 = 2W - 4V - 2K0,  p2 = 8Z - 7X - 4,  p3 = 8V - 12W - 4K0,  p4 = -p2 - 8

    (expanded symbolically and checked against g numerically). Same roots as g in
    t in [0, tan(theta/2)], and Newton on P needs ~18 tensor passes per step against ~42 for
    g with its trigonometric identities.
    """
    x = kappa_lift * s2th
    v = kappa_lift * c2th
    w = kappa_drag1 * c2th
    z = kappa_drag1 * s2th
    p1 = torch.add(w - kappa_drag0, v, alpha=-2.0).mul_(2.0)
    p2 = torch.add(8.0 * z - 4.0, x, alpha=-7.0)
    p3 = torch.add(8.0 * v - 4.0 * kappa_drag0, w, alpha=-12.0)
    return x, p1, p2, p3, -8.0 - p2


def _poly(t: Tensor, p: tuple[Tensor, ...]) -> tuple[Tensor, Tensor]:
    """P(t) and P'(t) by Horner's scheme (coefficients p0..p6 = X, p1, p2, p3, p4, p1, -X)."""
    x, p1, p2, p3, p4 = p
    val = torch.addcmul(p1, x, t, value=-1.0)  # p6 t + p5
    der = -x
    for a in (p4, p3, p2, p1, x):  # p4 .. p0
        der = torch.addcmul(val, der, t)
        val = torch.addcmul(a, val, t)
    return val, der


def _newton_step(t: Tensor, half_t_max: Tensor, p: tuple[Tensor, ...]) -> Tensor:
    """One safeguarded Newton step on P, limited to [t/2, (t + tan(theta/2))/2] (docs/model.md §4.2);
    ``half_t_max`` = tan(theta/2) / 2. (Fused ops: this runs on every point, several times.)"""
    val, der = _poly(t, p)
    der = torch.clamp(der, max=-1e-300)  # P decreases through the root: keeps the step's direction
    return torch.clamp(torch.addcdiv(t, val, der, value=-1.0), min=0.5 * t, max=torch.add(half_t_max, t, alpha=0.5))


def solve_inflow(theta: Tensor, sin_theta: Tensor, cos_theta: Tensor, kappa: Tensor,
                 coeffs: ForceCoefficients, min_iter: int = 3, max_iter: int = 40,
                 tol: float | None = None) -> InflowSolution:
    """Solve (P13) on the physical branch psi in [0, theta] (lambda = tan psi >= 0).

    Newton's method in t = tan(psi/2) as recommended in docs/model.md §4.2, applied to the degree-6
    polynomial P(t) = g (1 + t^2)^3 (``_coefficients``): initial guess psi0 = min(psi_hat,
    theta), psi_hat the positive root of a0 + b psi - psi^2 = 0; each new iterate limited to
    [t/2, (t + tan(theta/2))/2] (a bracket that keeps psi inside (0, theta)). ``min_iter``
    steps run on every point; the points whose last step still exceeds ``sqrt(tol)``
    (a few per cent, at large kappa near stroke reversal) continue alone, gathered into a
    small tensor, until their step is below ``tol`` or ``max_iter`` is reached. With quadratic
    convergence a last step below sqrt(tol) leaves an error of order tol. Points that miss the
    tolerance are counted per design in ``nonconverged``, never hidden.

    The iteration runs without autograd. When gradients are needed, one more Newton step
    with autograd on applies the implicit-function theorem, dt = -P_x / P_t dx: the gradient
    is exact at the converged root and costs one polynomial evaluation.

    Special cases: psi = 0 where theta <= 0 or a_L <= 0 (docs/model.md §4.2). At theta = pi/2 the
    quadratic guess already sits on the continuous branch psi ~ (2a_L - d0 - 2d1) kappa,
    so no decision by the sign of g(0) is needed.

    Args:
        theta: geometric AoA in [0, pi/2], ``B x N x M``; sin_theta, cos_theta its sine/cosine.
        kappa: c / (8 phi_m r), ``B x N x 1``.
        coeffs: force coefficients, ``B x 1 x 1``.
        tol: step tolerance on t, relative to 1 + t; default 1e-12 (float64), 1e-6 (float32).
    """
    if tol is None:
        tol = 1e-12 if theta.dtype == torch.float64 else 1e-6
    loose = math.sqrt(tol)
    s2th = 2.0 * sin_theta * cos_theta
    c2th = 1.0 - 2.0 * sin_theta * sin_theta
    zero = (theta <= 0.0) | (coeffs.lift_slope <= 0.0)
    a_l, d0, d1 = coeffs.lift_slope, coeffs.drag_base, coeffs.drag_slope
    k_lift, k_drag0, k_drag1 = kappa * a_l, kappa * (d0 + d1), kappa * d1
    with torch.no_grad():
        p = _coefficients(k_lift.detach(), k_drag0.detach(), k_drag1.detach(), s2th.detach(), c2th.detach())
        x = p[0]
        half_t_max = (0.5 * sin_theta / (1.0 + cos_theta)).detach()  # tan(theta/2) / 2
        b = 0.5 * p[1]  # kappa (-C_L'(theta) - C_D(theta)) = W - 2V - K0 = p1 / 2; a0 = X = kappa C_L(theta)
        psi_hat = 0.5 * (b + torch.sqrt(torch.add(b * b, torch.clamp(x, min=0.0), alpha=4.0)))
        t = torch.tan(0.5 * torch.minimum(psi_hat, theta.detach()))
        for _ in range(min_iter - 1):
            t = _newton_step(t, half_t_max, p)
        t_new = _newton_step(t, half_t_max, p)
        step = (t_new - t).abs()
        t = t_new
        iterations = min_iter
        slow = (step > loose * (1.0 + t)) & ~zero
        if max_iter > min_iter and bool(slow.any()):
            t, step, iterations = _refine(t, step, slow, half_t_max, p, tol, min_iter, max_iter)
        else:
            step = torch.where(slow, step, torch.zeros_like(step))
        bad = (step > tol * (1.0 + t)) & ~zero
        nonconverged = bad.reshape(bad.shape[0], -1).sum(-1)
    if torch.is_grad_enabled() and any(x.requires_grad for x in (k_lift, k_drag0, k_drag1, s2th, c2th)):
        val, der = _poly(t, _coefficients(k_lift, k_drag0, k_drag1, s2th, c2th))
        t = t - val / torch.where(der < -1e-300, der, torch.full_like(der, -1e-300))  # implicit-function step
    t = torch.where(zero, torch.zeros_like(t), t)
    return InflowSolution(half_tan=t, iterations=iterations, nonconverged=nonconverged)


@compile_excluded  # data-dependent sizes: would recompile for every batch under torch.compile
def _refine(t: Tensor, step: Tensor, slow: Tensor, half_t_max: Tensor, p: tuple[Tensor, ...], tol: float,
            done: int, max_iter: int) -> tuple[Tensor, Tensor, int]:
    """Continue Newton on the slow points only (gathered), until ``tol`` or ``max_iter``."""
    shape = t.shape
    idx = torch.nonzero(slow.reshape(-1)).squeeze(-1)
    sub = lambda x: x.expand(shape).reshape(-1)[idx]  # noqa: E731
    ts, tm = t.reshape(-1)[idx], sub(half_t_max)
    ps = tuple(sub(x) for x in p)
    steps = step.reshape(-1)[idx]
    iterations = done
    while iterations < max_iter:
        t_new = _newton_step(ts, tm, ps)
        steps = (t_new - ts).abs()
        ts = t_new
        iterations += 1
        if bool((steps <= tol * (1.0 + ts)).all()):
            break
    t = t.reshape(-1).index_copy(0, idx, ts).reshape(shape)
    step = torch.zeros(shape, dtype=t.dtype, device=t.device).reshape(-1).index_copy(0, idx, steps).reshape(shape)
    return t, step, iterations
