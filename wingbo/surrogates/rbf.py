"""Cubic radial basis function interpolant with a linear polynomial tail (toolbox ``RBF.m``
with ``'cubic'``), batched over independent data sets (cross-validation folds).

    s(x) = sum_i lambda_i ||x - x_i||^3 + gamma^T [x, 1]

fitted on the raw (unscaled) inputs by solving the saddle-point system

    [Phi  P] [lambda]   [y]
    [P^T  0] [gamma ] = [0],    Phi_ik = ||x_i - x_k||^3,  P = [X, 1]

directly, without regularisation. A few lines of torch do this; SciPy's
``RBFInterpolator`` would rescale nothing either but solves one set at a time, and we need
the batched solve for the leave-one-out folds.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["CubicRBF", "fit_cubic_rbf", "predict_cubic_rbf"]


def _pairwise(a: Tensor, b: Tensor) -> Tensor:
    """Euclidean distances ``... x n x q`` between ``... x n x d`` and ``... x q x d``
    (computed without the matrix-product shortcut, so coincident points give exactly 0)."""
    return torch.cdist(a, b, compute_mode="donot_use_mm_for_euclid_dist")


def fit_cubic_rbf(X: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
    """Coefficients of the cubic RBF interpolant, batched.

    Args:
        X: ``B x n x d`` (or ``n x d``) sites, float64, in the surrogate's input units.
        y: ``B x n`` (or ``n``) values.

    Returns:
        ``(lam, gamma)``: ``B x n`` and ``B x (d + 1)`` (``gamma[..., :d]`` multiplies
        ``x``, ``gamma[..., d]`` is the constant). A singular system (duplicate sites, or
        ``[X, 1]`` rank deficient) falls back to the least-squares (minimum-norm) solution
        of that batch member; the toolbox would fail there.
    """
    unbatched = X.ndim == 2
    if unbatched:
        X, y = X.unsqueeze(0), y.unsqueeze(0)
    B, n, d = X.shape
    phi = _pairwise(X, X) ** 3
    P = torch.cat([X, torch.ones(B, n, 1, dtype=X.dtype)], dim=-1)
    top = torch.cat([phi, P], dim=-1)
    bottom = torch.cat([P.transpose(-1, -2), torch.zeros(B, d + 1, d + 1, dtype=X.dtype)], dim=-1)
    A = torch.cat([top, bottom], dim=-2)
    rhs = torch.cat([y, torch.zeros(B, d + 1, dtype=X.dtype)], dim=-1).unsqueeze(-1)
    sol, info = torch.linalg.solve_ex(A, rhs)
    bad = (info != 0) | ~torch.isfinite(sol).all(dim=-1).all(dim=-1)
    if bad.any():
        sol = sol.clone()
        sol[bad] = torch.linalg.pinv(A[bad]) @ rhs[bad]
    sol = sol.squeeze(-1)
    lam, gamma = sol[:, :n], sol[:, n:]
    if unbatched:
        return lam[0], gamma[0]
    return lam, gamma


def predict_cubic_rbf(Xq: Tensor, X: Tensor, lam: Tensor, gamma: Tensor) -> Tensor:
    """Evaluate the interpolant, batched.

    Args:
        Xq: ``B x q x d`` (or ``q x d``) query points.
        X: ``B x n x d`` (or ``n x d``) fitted sites.
        lam: the radial weights from ``fit_cubic_rbf`` (``B x n``).
        gamma: the linear tail from ``fit_cubic_rbf`` (``B x (d + 1)``).

    Returns:
        ``B x q`` (or ``q``) predictions.
    """
    r = torch.cdist(Xq, X)  # prediction only: the matrix-product shortcut is accurate enough
    radial = ((r ** 3) @ lam.unsqueeze(-1)).squeeze(-1)
    linear = (Xq * gamma[..., None, :-1]).sum(-1) + gamma[..., -1:]
    return radial + linear


@dataclass
class CubicRBF:
    """A fitted cubic RBF on ``n x d`` sites (``fit`` returns a new instance)."""

    X: Tensor
    lam: Tensor
    gamma: Tensor

    @classmethod
    def fit(cls, X: Tensor, y: Tensor) -> "CubicRBF":
        """Fit on ``n x d`` sites and ``n`` values (float64)."""
        X = torch.as_tensor(X, dtype=torch.float64)
        y = torch.as_tensor(y, dtype=torch.float64)
        lam, gamma = fit_cubic_rbf(X, y)
        return cls(X, lam, gamma)

    def predict(self, Xq: Tensor) -> Tensor:
        """``q x d`` -> ``q`` predictions."""
        return predict_cubic_rbf(torch.as_tensor(Xq, dtype=torch.float64), self.X, self.lam, self.gamma)
