"""The GPs of BO: one batched ``SingleTaskGP`` of the objective (log, low tail compressed) and each
modelled slack (``bilog(s / median|s|)``), warm-started from the last fit, retried with more
jitter on failure; ``FastPosterior``, the same posterior in plain torch for the acquisition."""

from __future__ import annotations

import contextlib
import warnings
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import gpytorch
import torch
from botorch.exceptions.errors import ModelFittingError
from botorch.fit import fit_gpytorch_mll
from botorch.models import SingleTaskGP
from botorch.models.transforms import Normalize, Standardize
from botorch.utils.sampling import manual_seed
from gpytorch.mlls import ExactMarginalLogLikelihood
from linear_operator.utils.cholesky import psd_safe_cholesky
from linear_operator.utils.errors import NanError, NotPSDError
from torch import Tensor

from wingbo.optim.base import ObservedData
from wingbo.optim.bo.config import ModelConfig

__all__ = ["bilog", "slack_scale", "total_violation", "TrainingData", "training_data", "fit_gp", "hyperparameters",
           "FIT_ERRORS", "with_jitter_retries", "FastPosterior"]


def bilog(y: Tensor) -> Tensor:
    """sign(y) log(1 + |y|): keeps the sign (the feasible set), compresses large margins."""
    return torch.sign(y) * torch.log1p(y.abs())


def slack_scale(s: Tensor) -> float:
    """A slack's unit, median ``|s|`` over its finite values (1 without any; >= 1e-12): ``bilog(s /
    slack_scale(s))`` is linear near the boundary whatever the slack's units."""
    a = s[torch.isfinite(s)].abs()
    return float(a.median().clamp(min=1e-12)) if a.numel() else 1.0


def slack_units(slacks: Tensor, usable: Tensor, n_rows: int | None = None) -> Tensor:
    """``m``: ``slack_scale`` of each column of ``slacks`` (``n x m``) over its ``usable`` rows
    among the first ``n_rows`` (None: all)."""
    head = usable.clone()
    if n_rows is not None:
        head[n_rows:] = False
    return torch.tensor([slack_scale(slacks[head, j]) for j in range(slacks.shape[1])], dtype=torch.float64)


def total_violation(data: ObservedData, n_scale: int | None = None) -> Tensor:
    """``n``: each told point's sum_j max(-bilog(s_j / c_j), 0), ``c_j`` the slack's scale over the
    first ``n_scale`` rows (fixed units as the data grow); failed rows inf."""
    n = len(data)
    if not data.m:
        return torch.zeros(n, dtype=torch.float64)
    ok = ~data.failed & torch.isfinite(data.objective) & torch.isfinite(data.slacks).all(-1)
    scales = slack_units(data.slacks, ok, n_scale)
    v = (-bilog(data.slacks / scales)).clamp(min=0).sum(-1)
    return torch.where(ok & torch.isfinite(v), v, torch.full_like(v, float("inf")))


@dataclass(frozen=True)
class TrainingData:
    """``X`` ``n x d`` (unit cube), ``Y`` ``n x (1 + k)`` (objective, modelled slacks; transformed,
    imputed), whether the objective is logged and how many values <= 0 were floored first."""

    X: Tensor
    Y: Tensor
    log_objective: bool
    n_floored: int = 0


def compress_low_tail(y: Tensor, ok: Tensor, feasible: Tensor, margin: float) -> Tensor:
    """``y`` with values below ``t`` = (best feasible, else median) - ``margin`` robust stds ``r``
    mapped to ``t - r log(1 + (t - y) / r)``: infeasible outliers must not set the GP's scale."""
    yo = y[ok]
    if yo.numel() < 3:
        return y
    med = yo.median()
    r = float(1.4826 * (yo - med).abs().median())
    if not r > 0:
        return y
    fo = ok & feasible
    t = (float(y[fo].min()) if fo.any() else float(med)) - margin * r
    low = ok & (y < t)
    out = y.clone()
    out[low] = t - r * torch.log1p((t - y[low]) / r)
    return out


#: objective values <= 0 (at infeasible points only) become this fraction of the smallest positive one
LOG_FLOOR_FRACTION = 1e-3


def training_data(data: ObservedData, modelled: Sequence[int], log_objective: bool,
                  objective_tail: float | None = None) -> TrainingData:
    """The GP's ``TrainingData``: log objective when every usable value (or every feasible one, the
    rest floored) is > 0, low tail compressed, slacks ``modelled`` as ``bilog(s / slack_scale(s))``;
    unusable rows get the worst usable values."""
    ok = ~data.failed & torch.isfinite(data.objective)
    if modelled:
        ok = ok & torch.isfinite(data.slacks[:, list(modelled)]).all(-1)
    obj = data.objective.clone()
    positive = ok & (obj > 0)
    use_log = log_objective and bool(positive[ok].all())
    floor = 1e-300
    if log_objective and not use_log and positive.any() and bool(positive[ok & data.feasible].all()):
        use_log, floor = True, LOG_FLOOR_FRACTION * float(obj[positive].min())
    n_floored = 0
    if use_log:
        n_floored = int((ok & ~positive).sum())
        obj = torch.log(obj.clamp(min=floor))
    if objective_tail is not None:
        obj = compress_low_tail(obj, ok, data.feasible, objective_tail)
    units = slack_units(data.slacks[:, list(modelled)], ok)
    Y = torch.stack([obj] + [bilog(data.slacks[:, j] / units[c]) for c, j in enumerate(modelled)], -1)
    if (~ok).any():
        worst = (torch.cat([Y[ok, :1].max(0).values, Y[ok, 1:].min(0).values]) if ok.any()
                 else torch.zeros(Y.shape[1], dtype=Y.dtype))
        Y[~ok] = worst
    return TrainingData(data.u.clone(), Y, use_log, n_floored)


#: L-BFGS-B iterations of a cold fit; relative tolerance of a warm one; jitters of the retries
FIT_MAXITER, WARM_FIT_FTOL, FIT_JITTERS = 200, 1e-7, (1e-6, 1e-4)


def fit_gp(X: Tensor, Y: Tensor, cfg: ModelConfig, warm: dict[str, Tensor] | None = None):
    """The batched ``SingleTaskGP`` on ``X`` ``n x d``, ``Y`` ``n x k`` (eval mode), noise ``fixed_noise``
    x each output's variance; from ``warm`` hyperparameters when their shapes fit."""
    yvar = torch.full_like(Y, cfg.fixed_noise) * Y.var(0, keepdim=True).clamp(min=1e-12)
    floor = min(gpytorch.settings.min_fixed_noise.value(Y.dtype), cfg.fixed_noise)
    with gpytorch.settings.min_fixed_noise(float_value=floor, double_value=floor, half_value=floor):
        model = SingleTaskGP(X, Y, train_Yvar=yvar, input_transform=Normalize(X.shape[-1]),
                             outcome_transform=Standardize(Y.shape[-1]))
    options: dict[str, Any] = {"maxiter": FIT_MAXITER}
    if warm:
        own = model.state_dict()
        if all(k in own and own[k].shape == v.shape for k, v in warm.items()):
            model.load_state_dict(warm, strict=False)
            options = {"maxiter": cfg.warm_fit_maxiter, "ftol": WARM_FIT_FTOL, "factr": None}
    mll = ExactMarginalLogLikelihood(model.likelihood, model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # a warning keeps the parameters reached instead of BoTorch's retries from prior samples
        fit_gpytorch_mll(mll, optimizer_kwargs={"options": options}, warning_handler=lambda w: True)
    model.eval()
    return model


def hyperparameters(model) -> dict[str, Tensor]:
    """Copies of the fitted hyperparameters (likelihood, kernel, mean): a warm start's input."""
    return {k: v.detach().clone() for k, v in model.state_dict().items()
            if k.startswith(("likelihood.", "covar_module.", "mean_module."))}


#: the exceptions that count as a failed fit (or a failed use of the fitted model)
FIT_ERRORS = (RuntimeError, ValueError, ArithmeticError, NotPSDError, NanError, ModelFittingError)


def with_jitter_retries(attempt: Callable[[int], Any], jitters: Sequence[float], seed: int) -> tuple[Any, list[str]]:
    """(``attempt(i)`` with GPyTorch's jitter, then each of ``jitters``, until one raises none of
    ``FIT_ERRORS``, each under ``manual_seed(seed)``, or None; the failed tries' messages)."""
    errors: list[str] = []
    for i, jitter in enumerate((None,) + tuple(jitters)):
        try:
            ctx = (gpytorch.settings.cholesky_jitter(float_value=jitter, double_value=jitter)
                   if jitter is not None else contextlib.nullcontext())
            with ctx, manual_seed(seed), warnings.catch_warnings(record=True):
                warnings.simplefilter("ignore")
                return attempt(i), errors
        except FIT_ERRORS as exc:  # noqa: PERF203
            errors.append(f"{type(exc).__name__}: {str(exc)[:200]}")
    return None, errors


class FastPosterior:
    """The posterior mean and variance of a ``fit_gp`` model in plain torch, differentiable in ``X``:
    GPyTorch's costs milliseconds a call (lazy operators), an acquisition optimisation makes hundreds."""

    def __init__(self, model) -> None:
        X, y = model.train_inputs[0], model.train_targets
        if X.dim() == 2:  # one output
            X, y = X.unsqueeze(0), y.unsqueeze(0)
        k, n, d = X.shape
        with torch.no_grad():
            self.ls = model.covar_module.lengthscale.detach().reshape(-1, 1, d).expand(k, 1, d).clone()
            self.Z = X.detach() / self.ls
            noise = model.likelihood.noise.detach().reshape(k, n)  # fixed: one per point and output
            K = self._kernel(self.Z, self.Z) + torch.diag_embed(noise)
            self.L = psd_safe_cholesky(K)
            self.c = model.mean_module.constant.detach().reshape(-1, 1).expand(k, 1).clone()
            self.alpha = torch.cholesky_solve((y.detach() - self.c).unsqueeze(-1), self.L)  # k x n x 1
            tf, ot = model.input_transform, model.outcome_transform
            self.offset, self.coef = tf.offset.detach().reshape(d), tf.coefficient.detach().reshape(d)
            self.ymean, self.ystd = ot.means.detach().reshape(k), ot.stdvs.detach().reshape(k)

    @staticmethod
    def _kernel(A: Tensor, B: Tensor) -> Tensor:
        """RBF of lengthscale-divided ``k x a x d``, ``k x b x d`` -> ``k x a x b`` (GPyTorch's distance)."""
        sq = (A.pow(2).sum(-1, keepdim=True) + B.pow(2).sum(-1).unsqueeze(-2) - 2.0 * A @ B.transpose(-1, -2))
        return torch.exp(-0.5 * sq.clamp_min(0.0))

    def __call__(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """Mean and variance, ``b x k`` each, at ``b x d`` points (unit cube)."""
        Xn = ((X - self.offset) / self.coef).unsqueeze(0)  # 1 x b x d
        Kx = self._kernel(Xn / self.ls, self.Z)  # k x b x n
        mean = self.c + (Kx @ self.alpha).squeeze(-1)  # k x b
        v = torch.linalg.solve_triangular(self.L, Kx.transpose(-1, -2), upper=False)  # k x n x b
        var = 1.0 - v.pow(2).sum(-2)
        return (mean * self.ystd.unsqueeze(-1) + self.ymean.unsqueeze(-1)).transpose(0, 1), \
            (var * self.ystd.pow(2).unsqueeze(-1)).transpose(0, 1)
