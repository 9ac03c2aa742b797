"""Additive MARS (multivariate adaptive regression splines, Friedman 1991), as the toolbox
uses it: ARESLab's ``aresbuild(X, Y)`` with its default parameters (G. Jekabsons, ARESLab
1.x, 2009-2010).

Written by hand because no maintained Python MARS exists (py-earth is unmaintained and does
not install on current Python/NumPy). Kept small; the behaviour follows ARESLab:

* **Basis**: an intercept and hinge functions ``max(0, x_j - t)`` / ``max(0, t - x_j)``
  added as reflected pairs; additive (``maxInteractions = 1``: no products).
* **Forward pass**: at most ``max_funcs = 21`` functions (intercept included), i.e. at most
  10 pairs. Knot candidates per variable are data values, skipping ``endSpan - 1`` values at
  each end of the sorted column and keeping every ``minSpan``-th sorted position (Friedman's
  automatic rules: ``endSpan = floor(7.32193 + ln d / 0.69315)``,
  ``minSpan = floor((2.9702 + ln(d n)) / 1.7329)``). Each step adds the pair that most
  reduces the residual sum of squares; it stops when no candidate is left, the normalised
  error drops by less than ``threshold = 1e-4`` or falls below it, or the next pair would
  make more coefficients than data. A used candidate is removed from the list.
* **Backward pass**: remove one basis function at a time (the one whose removal increases
  the RSS least), recording ``GCV = MSE / (1 - enp / n)^2`` with
  ``enp = (#coefficients) + c' * (#basis functions) / 2`` and ``c' = 2c/3 = 2`` for
  additive models (``c = 3``); keep the sequence member with the smallest GCV.
* **Piecewise-cubic smoothing** (``cubic = true``, ``cubicFastLevel = 2``): both passes run
  piecewise-linear; the final model's hinges are then replaced by Friedman's (1991, eq. 34-35)
  C1 cubics with side knots halfway to the neighbouring central knots of the same variable
  (or to the data minimum / maximum), and the coefficients are refitted by least squares.
* If ``2 * endSpan >= n`` the model is the constant mean (as in ARESLab).

Least squares: the forward pass scores all candidate pairs at once by their exact RSS
reduction against an orthonormal basis of the current model; the backward pass gets all
deletion RSS values of a step from one eigen-decomposition of the Gram matrix (see
``_backward``); the final cubic model is refitted with ``numpy.linalg.lstsq``. Reflected
pairs in one variable are linearly dependent with the intercept in the linear phase;
these are handled as minimum-norm least squares (ARESLab solves the singular normal
equations with MATLAB's backslash there, which reaches the same RSS). Where deleting any
of several dependent columns leaves the RSS unchanged, the first is deleted (ARESLab's
choice among such ties is decided by rounding noise).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

try:  # tiny matrices: BLAS threads only cost time (badly so on a busy machine)
    from threadpoolctl import ThreadpoolController as _ThreadpoolController
except ImportError:  # pragma: no cover - optional dependency
    _ThreadpoolController = None
_CONTROLLER = None


def _single_thread_blas():
    """Context limiting NumPy's BLAS to one thread (no-op without threadpoolctl); the
    library scan is done once per process."""
    global _CONTROLLER
    if _ThreadpoolController is None:
        return contextlib.nullcontext()
    if _CONTROLLER is None:
        _CONTROLLER = _ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")

__all__ = ["AdditiveMARS", "hinge_cubic", "mars_state", "mars_from_state"]


def _end_span(d: int) -> int:
    return max(1, math.floor(7.32193 + math.log(d) / 0.69315))


def _min_span(d: int, nz: int) -> int:
    return max(1, math.floor((2.9702 + math.log(d * nz)) / 1.7329))


def hinge_linear(x: Tensor, knot: float, direction: int) -> Tensor:
    """``max(0, x - t)`` (direction +1) or ``max(0, t - x)`` (direction -1); ``x``: ``n``."""
    return torch.clamp(x - knot if direction > 0 else knot - x, min=0.0)


def hinge_cubic(x: Tensor, knot: float, direction: int, t1: float, t2: float, x_min: float,
                x_max: float) -> Tensor:
    """Friedman's (1991) piecewise-cubic version of a hinge with side knots ``t1 < t < t2``.

    direction +1: 0 for ``x <= t1``, ``p (x - t1)^2 + r (x - t1)^3`` on ``(t1, t2)``,
    ``x - t`` for ``x >= t2``, with ``p = (2 t2 + t1 - 3 t) / (t2 - t1)^2`` and
    ``r = (2 t - t2 - t1) / (t2 - t1)^3``. direction -1 is the mirror image. A knot on the
    data edge (where the hinge would be linear over the whole data) is treated as linear,
    as in ARESLab. ``x``: ``n`` -> ``n``.
    """
    if direction > 0 and knot <= x_min:
        return x - knot
    if direction < 0 and knot >= x_max:
        return knot - x
    if direction > 0:
        w = t2 - t1
        p = (2 * t2 + t1 - 3 * knot) / (w * w)
        r = (2 * knot - t2 - t1) / (w * w * w)
        z = x - t1
        mid = p * z * z + r * z * z * z
        return torch.where(x <= t1, torch.zeros_like(x), torch.where(x < t2, mid, x - knot))
    w = t1 - t2
    p = (3 * knot - 2 * t1 - t2) / (w * w)
    r = (t1 + t2 - 2 * knot) / (w * w * w)
    z = x - t2
    mid = p * z * z + r * z * z * z
    return torch.where(x <= t1, knot - x, torch.where(x < t2, mid, torch.zeros_like(x)))


@dataclass
class AdditiveMARS:
    """An additive MARS model (fit with ``AdditiveMARS.fit``).

    basis: list of ``(variable, knot, direction)``; coefs: ``1 + len(basis)`` (intercept
    first); t1, t2: side knots per basis function; x_min, x_max: ``d`` data range;
    gcv, mse: of the final model.
    """

    basis: list[tuple[int, float, int]]
    coefs: Tensor
    t1: list[float] = field(default_factory=list)
    t2: list[float] = field(default_factory=list)
    x_min: Tensor | None = None
    x_max: Tensor | None = None
    gcv: float = math.inf
    mse: float = math.inf
    cubic: bool = True

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(cls, X: Tensor, y: Tensor, max_funcs: int = 21, c: float = 3.0, threshold: float = 1e-4,
            cubic: bool = True) -> "AdditiveMARS":
        """Fit on ``n x d`` inputs (any units) and ``n`` targets (float64)."""
        X = torch.as_tensor(X, dtype=torch.float64)
        y = torch.as_tensor(y, dtype=torch.float64)
        n, d = X.shape
        c_eff = 2.0 * c / 3.0  # additive modelling (ARESLab)
        x_min, x_max = X.min(0).values, X.max(0).values
        Xn, yn = X.numpy(), y.numpy()
        y_mean = float(yn.mean())
        yss = float(((yn - y_mean) ** 2).sum())
        end_span = _end_span(d)
        const = cls([], torch.tensor([y_mean], dtype=torch.float64), [], [], x_min, x_max, cubic=cubic)
        if 2 * end_span >= n or yss == 0.0:
            const.mse = yss / n
            const.gcv = _gcv(1, 0, const.mse, n, c_eff)
            return const

        with _single_thread_blas():
            basis, err = _forward(Xn, yn, yss, d, n, end_span, max_funcs, threshold)
            final = _backward(Xn, yn, basis, err * yss / n, n, c_eff)

        model = cls(final, torch.empty(0), [], [], x_min, x_max, cubic=cubic)
        if cubic:
            model.t1, model.t2 = _side_knots(final, x_min, x_max)
        B = model._design(X).numpy()
        coefs = np.linalg.lstsq(B, yn, rcond=None)[0]
        model.coefs = torch.from_numpy(coefs)
        model.mse = float(((yn - B @ coefs) ** 2).sum()) / n
        model.gcv = _gcv(1 + len(final), len(final), model.mse, n, c_eff)
        return model

    # ------------------------------------------------------------------ prediction
    def _design(self, X: Tensor) -> Tensor:
        cols = [torch.ones(X.shape[0], dtype=torch.float64)]
        for i, (j, t, s) in enumerate(self.basis):
            if self.cubic:
                cols.append(hinge_cubic(X[:, j], t, s, self.t1[i], self.t2[i], float(self.x_min[j]),
                                        float(self.x_max[j])))
            else:
                cols.append(hinge_linear(X[:, j], t, s))
        return torch.stack(cols, dim=1)

    def predict(self, Xq: Tensor) -> Tensor:
        """``q x d`` -> ``q`` predictions."""
        Xq = torch.as_tensor(Xq, dtype=torch.float64)
        return self._design(Xq) @ self.coefs


def _gcv(n_coefs: int, n_basis: int, mse: float, n: int, c_eff: float) -> float:
    enp = n_coefs + c_eff * n_basis / 2.0
    if enp >= n:
        return math.inf
    p = 1.0 - enp / n
    return mse / (p * p)


def _side_knots(basis: list[tuple[int, float, int]], x_min: Tensor, x_max: Tensor) -> tuple[list[float], list[float]]:
    """Side knots ``t1, t2`` per basis function: halfway to the neighbouring distinct central
    knots of the same variable, or to the data minimum / maximum (ARESLab ``findsideknots``)."""
    t1 = [math.inf] * len(basis)
    t2 = [math.inf] * len(basis)
    by_var: dict[int, list[float]] = {}
    for j, t, _ in basis:
        by_var.setdefault(j, []).append(t)
    for j, knots in by_var.items():
        uniq = sorted(set(knots))
        for i, (jj, t, _) in enumerate(basis):
            if jj != j:
                continue
            r = uniq.index(t)
            t1[i] = (float(x_min[j]) + t) / 2.0 if r == 0 else (uniq[r - 1] + t) / 2.0
            t2[i] = (t + float(x_max[j])) / 2.0 if r == len(uniq) - 1 else (t + uniq[r + 1]) / 2.0
    return t1, t2


# Tolerance (relative to a column's squared norm) below which a new direction counts as
# linearly dependent on the current basis (exactly dependent hinge pairs leave ~1e-30).
_DEP_TOL = 1e-12


def _forward(X: np.ndarray, y: np.ndarray, yss: float, d: int, n: int, end_span: int, max_funcs: int,
             threshold: float) -> tuple[list[tuple[int, float, int]], float]:
    """Forward pass (piecewise-linear). Returns the basis list and the final normalised error.

    Every candidate pair is scored by the exact least-squares RSS reduction it would bring,
    computed against an orthonormal basis ``Q`` of the current model, all candidates at
    once (their columns are kept orthogonalised against ``Q``); dependent directions are
    skipped (min-norm least squares).
    NumPy rather than torch here: the many tiny operations are several times cheaper.
    """
    min_span = _min_span(d, n)
    sorted_x = np.sort(X, axis=0)
    cj, ct = [], []
    for j in range(d):
        last = math.inf
        for pos in range(end_span, n - end_span + 2):  # 1-based sorted positions kept
            if pos % min_span != 0:
                continue
            t = float(sorted_x[pos - 1, j])
            if t != last:
                last = t
                cj.append(j)
                ct.append(t)
    if not cj:
        return [], 1.0
    cj_a, ct_a = np.array(cj), np.array(ct)
    xc = X[:, cj_a]  # n x C
    pos_ok = ct_a < X.max(0)[cj_a]  # max(0, x - t) not identically zero
    neg_ok = ct_a > X.min(0)[cj_a]
    H = np.stack([np.maximum(xc - ct_a, 0.0) * pos_ok, np.maximum(ct_a - xc, 0.0) * neg_ok], axis=2)  # n x C x 2
    hn2 = (H ** 2).sum(0)  # C x 2
    C = len(cj)
    alive = np.ones(C, dtype=bool)

    Q = np.full((n, 1), 1.0 / math.sqrt(n))
    res = y - y.mean()
    rss = float(res @ res)
    # candidate columns with the current basis projected out, kept up to date by rank-1
    # (modified Gram-Schmidt) updates as directions join Q
    Hp = H.reshape(n, 2 * C) - H.reshape(n, 2 * C).mean(0)
    err = 1.0
    basis: list[tuple[int, float, int]] = []
    n_coefs = 1
    for _ in range(max_funcs // 2):
        if not alive.any():
            break
        a, b = Hp[:, 0::2], Hp[:, 1::2]
        g11, g12, g22 = (a * a).sum(0), (a * b).sum(0), (b * b).sum(0)
        v1, v2 = res @ a, res @ b
        use1 = g11 > _DEP_TOL * np.maximum(hn2[:, 0], 1e-300)
        safe11 = np.where(use1, g11, 1.0)
        red1 = np.where(use1, v1 * v1 / safe11, 0.0)
        k12 = np.where(use1, g12 / safe11, 0.0)
        g22p = g22 - k12 * g12
        v2p = v2 - k12 * v1
        use2 = g22p > _DEP_TOL * np.maximum(hn2[:, 1], 1e-300)
        red2 = np.where(use2, v2p * v2p / np.where(use2, g22p, 1.0), 0.0)
        errs = np.maximum(rss - red1 - red2, 0.0) / yss
        errs[~alive] = np.inf
        k = int(np.argmin(errs))
        new_err = float(errs[k])
        if math.isnan(new_err) or err - new_err < threshold:
            break
        alive[k] = False
        new_q = []
        if use1[k]:
            new_q.append(a[:, k].copy())
        if use2[k]:
            new_q.append(b[:, k] - k12[k] * a[:, k])
        for q in new_q:  # join the orthonormal basis (re-orthogonalised against Q)
            q = q - Q @ (Q.T @ q)
            nq = math.sqrt(float(q @ q))
            if nq == 0:
                continue
            q = q / nq
            Q = np.concatenate([Q, q[:, None]], axis=1)
            Hp -= np.outer(q, q @ Hp)
            res = res - q * float(q @ res)
        rss = float(res @ res)
        if pos_ok[k]:
            basis.append((int(cj[k]), float(ct[k]), +1))
            n_coefs += 1
        if neg_ok[k]:
            basis.append((int(cj[k]), float(ct[k]), -1))
            n_coefs += 1
        err = new_err
        if new_err < threshold or n_coefs + 2 > n:
            break
    return basis, err


def _backward(X: np.ndarray, y: np.ndarray, basis: list[tuple[int, float, int]], full_mse: float, n: int,
              c_eff: float) -> list[tuple[int, float, int]]:
    """Backward pass (piecewise-linear): delete one basis function at a time (smallest RSS),
    keep the sequence member with the smallest GCV (first on ties).

    All deletion RSS values of a step come from one symmetric eigen-decomposition of the
    (column-equilibrated) Gram matrix: with ``beta = G^+ A^T y``, deleting a column that is
    not in the span of the others raises the RSS by ``beta_k^2 / (G^+)_kk``; deleting one
    that is (a null-space direction touches it) leaves the RSS unchanged.
    """
    if not basis:
        return []
    cols = [np.ones(n)] + [np.maximum(X[:, j] - t, 0.0) if s > 0 else np.maximum(t - X[:, j], 0.0)
                           for j, t, s in basis]
    A_all = np.stack(cols, axis=1)
    A_all = A_all / np.sqrt((A_all ** 2).sum(0))  # equilibrate (hinges are never all zero here)
    seq = [list(range(len(basis)))]
    gcvs = [_gcv(1 + len(basis), len(basis), full_mse, n, c_eff)]
    cur = list(range(len(basis)))
    while cur:
        A = A_all[:, [0] + [1 + i for i in cur]]
        G = A.T @ A
        lam, V = np.linalg.eigh(G)
        keep = lam > 1e-13 * lam.max()
        Gp = (V[:, keep] / lam[keep]) @ V[:, keep].T
        beta = Gp @ (A.T @ y)
        rss = float(((y - A @ beta) ** 2).sum())
        null = V[:, ~keep]
        redundant = (null ** 2).sum(1) > 1e-10 if null.size else np.zeros(A.shape[1], dtype=bool)
        diag = np.diag(Gp)
        inc = np.where(redundant, 0.0, beta ** 2 / np.where(diag > 0, diag, np.inf))
        trial = rss + inc[1:]  # never delete the intercept
        k = int(np.argmin(trial))
        cur = [i for idx, i in enumerate(cur) if idx != k]
        seq.append(list(cur))
        gcvs.append(_gcv(1 + len(cur), len(cur), float(trial[k]) / n, n, c_eff))
    best = min(range(len(gcvs)), key=lambda i: (gcvs[i], i))
    return [basis[i] for i in seq[best]]


def mars_state(model: AdditiveMARS) -> dict:
    """The fitted model as tensors and JSON values (for ``Surrogate.state_dict``)."""
    return {"basis": [list(b) for b in model.basis], "coefs": model.coefs.clone(), "t1": list(model.t1),
            "t2": list(model.t2), "x_min": model.x_min, "x_max": model.x_max, "gcv": model.gcv, "mse": model.mse,
            "cubic": model.cubic}


def mars_from_state(state: dict) -> AdditiveMARS:
    """``mars_state``'s output back to an ``AdditiveMARS``."""
    return AdditiveMARS([(int(j), float(t), int(s)) for j, t, s in state["basis"]], state["coefs"], list(state["t1"]),
                        list(state["t2"]), state["x_min"], state["x_max"], float(state["gcv"]), float(state["mse"]),
                        bool(state["cubic"]))
