"""DACE-style Kriging (Lophaven, Nielsen & Sondergaard 2002; toolbox call
``dacefit(S, Y, 'regpoly1', 'corrgauss', ones(1,d), 0.1*ones(1,d), 20*ones(1,d))``),
batched over independent data sets (cross-validation folds).

Model, in z-scored coordinates (inputs and outputs standardised with the sample mean and
the ``n - 1`` standard deviation; a zero deviation is replaced by 1, as DACE does):

    y(s) = f(s)^T beta + z(s),   f(s) = [1, s],   corr(z(s), z(s')) = exp(-sum_j theta_j (s_j - s'_j)^2)

with the nugget ``(10 + n) * eps`` added to the diagonal of the correlation matrix ``R``.
``beta`` is the generalised least-squares estimate and ``theta`` maximises the
concentrated likelihood, i.e. minimises DACE's objective ``sigma2(theta) * det(R)^(1/n)``
(here its logarithm ``log sigma2 + log det R / n``) over ``theta_j in [0.1, 20]``,
starting at ``theta_j = 1``. Prediction is the Kriging mean (BLUP).

Optimiser (documented deviation from DACE's Hooke-Jeeves ``boxmin``): SciPy's bounded
L-BFGS-B on ``log theta`` with exact analytic gradients (see ``_profile``). For a batch of
``B`` folds, the objective handed to L-BFGS-B is the *sum* of the ``B`` per-fold objectives
over the concatenated ``B * d`` variables; the folds share no variables, so the sum is
minimised exactly where every fold's own objective is (block-separable problem), and one
optimiser run serves all folds with one batched Cholesky per evaluation. (A hand-written
batched projected BFGS with per-fold stopping was tried and dropped: near the many active
lower bounds it needed several times more evaluations than L-BFGS-B's Cauchy-point active
set, and it often stopped in worse local optima.) The shared stopping rule means a fold
may stop a little early or late compared with a fit of its own; in our checks on the
hover data (30-50 leave-one-out folds) the summed objective of the joint run was within
0.02 of that of separate fits, sometimes better (local optima), sometimes worse.

Why hand-vectorised torch instead of GPyTorch/BoTorch: GPyTorch's ``ExactGP`` would learn
the trend weights as hyper-parameters instead of profiling them out by GLS, and it does
not accept DACE's nugget of ~1e-14 (its noise constraints and jitter are orders of
magnitude larger), so it would not be the same model; and the ``m`` leave-one-out refits
per iteration must be batched to meet the time budget.

Robustness (the toolbox would stop with an error instead): an evaluation at which a
fold's Cholesky factorisation fails scores a large constant for that fold; if the final
``R`` cannot be factorised, the nugget is multiplied by 10 until it can.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.optimize import minimize
from torch import Tensor

__all__ = ["KrigingModel", "fit_kriging", "predict_kriging", "THETA_BOUNDS", "kriging_state", "kriging_from_state"]

_EPS = float(torch.finfo(torch.float64).eps)
THETA_BOUNDS = (0.1, 20.0)
_FAIL_OBJECTIVE = 1.0e3  # per-fold objective where R cannot be factorised (objective is O(1-10))


@dataclass
class KrigingModel:
    """A batch of ``B`` fitted Kriging models on ``n`` sites each (float64).

    s_mean, s_std: ``B x d`` input standardisation; y_mean, y_std: ``B``;
    S: ``B x n x d`` standardised sites; theta: ``B x d``; beta: ``B x (d + 1)``;
    gamma: ``B x n`` (``R^-1 (Y - F beta)``, standardised units); nugget: ``B``;
    objective: ``B`` final ``log sigma2 + log det R / n``.
    """

    s_mean: Tensor
    s_std: Tensor
    y_mean: Tensor
    y_std: Tensor
    S: Tensor
    theta: Tensor
    beta: Tensor
    gamma: Tensor
    nugget: Tensor
    objective: Tensor

    def predict(self, Xq: Tensor) -> Tensor:
        """``B x q x d`` (or ``q x d``, broadcast over the batch) -> ``B x q``."""
        return predict_kriging(self, Xq)


def _standardise(X: Tensor, y: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    n = X.shape[-2]
    s_mean = X.mean(-2)
    s_std = X.std(-2, correction=1) if n > 1 else torch.ones_like(s_mean)
    s_std = torch.where(s_std == 0, torch.ones_like(s_std), s_std)
    y_mean = y.mean(-1)
    y_std = y.std(-1, correction=1) if n > 1 else torch.ones_like(y_mean)
    y_std = torch.where(y_std == 0, torch.ones_like(y_std), y_std)
    return s_mean, s_std, y_mean, y_std


def _gls(Ft: Tensor, Yt: Tensor) -> Tensor:
    """Least-squares ``beta`` (``B x p x 1``) of the whitened system ``Ft beta ~ Yt``
    (normal equations by Cholesky; LU fallback where the Gram matrix is not positive definite)."""
    G = Ft.transpose(-1, -2) @ Ft
    rhs = Ft.transpose(-1, -2) @ Yt
    L, info = torch.linalg.cholesky_ex(G)
    if bool((info == 0).all()):
        return torch.cholesky_solve(rhs, L)
    return torch.linalg.lstsq(Ft, Yt).solution


def _profile(log_theta: Tensor, D2T: Tensor, S: Tensor, F: Tensor, Y: Tensor, nugget: Tensor, grad: bool = False):
    """Concentrated-likelihood pieces for ``B`` folds at ``log_theta`` (``B x d``).

    D2T: ``B x d x n*n`` exact squared coordinate differences (pairs flattened); S:
    ``B x n x d`` standardised sites; F: ``B x n x p``; Y: ``B x n``; nugget: ``B``.
    Returns ``(objective B, gradient B x d or None, ok B, C, rho)``.

    The gradient is analytic (cheaper than autograd through the batched Cholesky): with
    ``gamma = R^-1 (Y - F beta)`` and ``dR/dtheta_j = -D2_j o R``, the GLS terms drop out and
    ``d obj / d theta_j = (1/n) sum_ik W_ik (s_ij - s_kj)^2`` with
    ``W = R o (gamma gamma^T / sigma2 - R^-1)``, contracted as
    ``2 sum_i s_ij^2 sum_k W_ik - 2 sum_i s_ij (W S)_ij`` (W is symmetric).
    """
    B, n = Y.shape
    theta = log_theta.exp()
    R = torch.exp(-(theta.unsqueeze(1) @ D2T).reshape(B, n, n))
    R = R + nugget[:, None, None] * torch.eye(n, dtype=R.dtype)
    C, info = torch.linalg.cholesky_ex(R)
    ok = info == 0
    if not bool(ok.all()):
        C = torch.where(ok[:, None, None], C, torch.eye(n, dtype=R.dtype).expand(B, n, n))
    Ft = torch.linalg.solve_triangular(C, F, upper=False)
    Yt = torch.linalg.solve_triangular(C, Y.unsqueeze(-1), upper=False)
    beta = _gls(Ft, Yt)
    rho = (Yt - Ft @ beta).squeeze(-1)
    sigma2 = ((rho ** 2).sum(-1) / n).clamp_min(1e-300)
    logdet = 2.0 * torch.log(torch.diagonal(C, dim1=-2, dim2=-1)).sum(-1)
    obj = torch.log(sigma2) + logdet / n
    ok = ok & torch.isfinite(obj)
    obj = torch.where(ok, obj, torch.full_like(obj, _FAIL_OBJECTIVE))
    g = None
    if grad:
        gam = torch.linalg.solve_triangular(C.transpose(-1, -2), rho.unsqueeze(-1), upper=True)
        gam = gam / sigma2.sqrt()[:, None, None]
        W = R * (gam @ gam.transpose(-1, -2) - torch.cholesky_inverse(C))
        g_theta = 2.0 * ((W.sum(-1, keepdim=True) * S * S).sum(1) - (S * (W @ S)).sum(1)) / n
        g = torch.where(ok[:, None], g_theta * theta, torch.zeros_like(g_theta))
        g = torch.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)
    return obj, g, ok, C, rho


def fit_kriging(X: Tensor, y: Tensor, theta0: float = 1.0, bounds: tuple[float, float] = THETA_BOUNDS,
                max_iter: int = 200) -> KrigingModel:
    """Fit ``B`` DACE Kriging models at once.

    Args:
        X: ``B x n x d`` (or ``n x d``) sites, any units (standardised internally).
        y: ``B x n`` (or ``n``) values.
        theta0: starting value of every ``theta_j``.
        bounds: ``(lower, upper)`` box for every ``theta_j``.
        max_iter: L-BFGS-B iteration limit (the joint run over the batch).

    Returns:
        ``KrigingModel`` with batch size ``B`` (1 for unbatched input).
    """
    X = torch.as_tensor(X, dtype=torch.float64)
    y = torch.as_tensor(y, dtype=torch.float64)
    if X.ndim == 2:
        X, y = X.unsqueeze(0), y.unsqueeze(0)
    B, n, d = X.shape
    if n <= d + 1:
        raise ValueError(f"Kriging with a linear trend needs n > d + 1 = {d + 1} sites, got {n}")
    s_mean, s_std, y_mean, y_std = _standardise(X, y)
    S = (X - s_mean[:, None, :]) / s_std[:, None, :]
    Y = (y - y_mean[:, None]) / y_std[:, None]
    F = torch.cat([torch.ones(B, n, 1, dtype=X.dtype), S], dim=-1)
    D2T = ((S[:, None, :, :] - S[:, :, None, :]) ** 2).permute(0, 3, 1, 2).reshape(B, d, n * n)
    nugget = torch.full((B,), (10 + n) * _EPS, dtype=X.dtype)

    lo, hi = math.log(bounds[0]), math.log(bounds[1])
    x0 = torch.full((B, d), math.log(theta0), dtype=torch.float64).clamp(lo, hi)

    def fun(z: np.ndarray) -> tuple[float, np.ndarray]:
        lt = torch.tensor(z, dtype=torch.float64).reshape(B, d)
        obj, g = _profile(lt, D2T, S, F, Y, nugget, grad=True)[:2]
        return float(obj.sum()), g.reshape(-1).numpy().astype(np.float64)

    res = minimize(fun, x0.reshape(-1).numpy(), jac=True, method="L-BFGS-B", bounds=[(lo, hi)] * (B * d),
                   options={"maxiter": max_iter})
    log_theta = torch.from_numpy(np.clip(res.x, lo, hi)).reshape(B, d)

    obj, _, ok, C, rho = _profile(log_theta, D2T, S, F, Y, nugget)
    tries = 0
    while not bool(ok.all()) and tries < 12:  # safeguard: DACE would raise here
        nugget = torch.where(ok, nugget, nugget * 10.0)
        obj, _, ok, C, rho = _profile(log_theta, D2T, S, F, Y, nugget)
        tries += 1
    gamma = torch.linalg.solve_triangular(C.transpose(-1, -2), rho.unsqueeze(-1), upper=True).squeeze(-1)
    # beta again from the final factorisation (cheap) for prediction
    Ft = torch.linalg.solve_triangular(C, F, upper=False)
    Yt = torch.linalg.solve_triangular(C, Y.unsqueeze(-1), upper=False)
    beta = _gls(Ft, Yt).squeeze(-1)
    return KrigingModel(s_mean, s_std, y_mean, y_std, S, log_theta.exp(), beta, gamma, nugget, obj)


def predict_kriging(model: KrigingModel, Xq: Tensor) -> Tensor:
    """Kriging mean at ``Xq`` (``B x q x d``, or ``q x d`` for every batch member) -> ``B x q``."""
    Xq = torch.as_tensor(Xq, dtype=torch.float64)
    if Xq.ndim == 2:
        Xq = Xq.unsqueeze(0).expand(model.S.shape[0], -1, -1)
    sq = (Xq - model.s_mean[:, None, :]) / model.s_std[:, None, :]
    w = model.theta.sqrt()[:, None, :]
    d2 = torch.cdist(sq * w, model.S * w).pow(2)
    r = torch.exp(-d2)
    trend = model.beta[:, :1] + (sq * model.beta[:, None, 1:]).sum(-1)
    sy = trend + (r @ model.gamma.unsqueeze(-1)).squeeze(-1)
    return model.y_mean[:, None] + model.y_std[:, None] * sy


def kriging_state(model: KrigingModel) -> dict[str, Tensor]:
    """The fitted model's tensors by field name (for ``Surrogate.state_dict``)."""
    return {f: getattr(model, f).clone() for f in KrigingModel.__dataclass_fields__}


def kriging_from_state(state: dict[str, Tensor]) -> KrigingModel:
    """``kriging_state``'s output back to a ``KrigingModel``."""
    return KrigingModel(**{f: state[f] for f in KrigingModel.__dataclass_fields__})
