"""The GPs of BO: their training data, their fit (warm start, jitter retries), their hyperparameters.

One batched ``SingleTaskGP`` with independent outputs: the objective (log, low tail compressed) and
every slack that is not a known constraint, as ``bilog(s / median|s|)``; double precision,
``Normalize`` inputs, ``Standardize`` outputs, a fixed noise. Failed rows get the worst observed
values. Fits start from the previous fit's hyperparameters (kept in the optimizer's state, so a
refit after a resume is the same fit); a failed fit is retried with more jitter
(``with_jitter_retries``). ``FastPosterior``: the same posterior in plain torch, for the acquisition.
"""

from __future__ import annotations

import contextlib
import warnings
from dataclasses import dataclass
from typing import Any, Callable, Sequence, TypeVar

import torch
from torch import Tensor

from wingbo.optim.base import ObservedData
from wingbo.optim.bo.config import ModelConfig

__all__ = ["bilog", "slack_scale", "total_violation", "TrainingData", "training_data", "fit_gp", "hyperparameters", "fit_errors",
           "with_jitter_retries", "FastPosterior"]

T = TypeVar("T")


def bilog(y: Tensor) -> Tensor:
    """sign(y) log(1 + |y|): keeps the sign (the feasible set), compresses large margins."""
    return torch.sign(y) * torch.log1p(y.abs())


def slack_scale(s: Tensor) -> float:
    """A slack's own unit: the median of ``|s|`` over the usable rows (1 while there are none;
    at least 1e-12). ``bilog(s / slack_scale(s))`` is linear within about one such unit of the
    boundary and logarithmic beyond, whatever units the slack comes in."""
    a = s[torch.isfinite(s)].abs()
    return float(a.median().clamp(min=1e-12)) if a.numel() else 1.0


def slack_units(slacks: Tensor, usable: Tensor, n_rows: int | None = None) -> Tensor:
    """``m``: ``slack_scale`` of each column of ``slacks`` (``n x m``) over its ``usable`` rows
    (``n``, bool) among the first ``n_rows`` (None: all rows)."""
    head = usable.clone()
    if n_rows is not None:
        head[n_rows:] = False
    return torch.tensor([slack_scale(slacks[head, j]) for j in range(slacks.shape[1])], dtype=torch.float64)


def total_violation(data: ObservedData, n_scale: int | None = None) -> Tensor:
    """``n``: each told point's total constraint violation, sum_j max(-bilog(s_j / c_j), 0), with
    ``c_j = slack_scale`` of slack j over the first ``n_scale`` rows (the initial design: fixed
    units, so that violations stay comparable as the data grow; None: all rows). Failed or
    non-finite rows: inf; no constraints: 0."""
    n = len(data)
    if not data.m:
        return torch.zeros(n, dtype=torch.float64)
    ok = ~data.failed & torch.isfinite(data.objective) & torch.isfinite(data.slacks).all(-1)
    scales = slack_units(data.slacks, ok, n_scale)
    v = (-bilog(data.slacks / scales)).clamp(min=0).sum(-1)
    return torch.where(ok & torch.isfinite(v), v, torch.full_like(v, float("inf")))


@dataclass(frozen=True)
class TrainingData:
    """The GP's training data: ``X`` ``n x d`` (unit cube), ``Y`` ``n x (1 + k)`` (the
    objective, then the ``k`` modelled slacks, transformed and imputed), whether the
    objective column is ``log``-transformed, and how many values <= 0 it floored first."""

    X: Tensor
    Y: Tensor
    log_objective: bool
    n_floored: int = 0


def compress_low_tail(y: Tensor, ok: Tensor, feasible: Tensor, margin: float) -> Tensor:
    """The objective values far below the best feasible one, log-compressed: with ``t`` = (the
    best feasible value, else the median) - ``margin`` robust standard deviations (1.4826 MAD
    of the usable values), ``y < t`` becomes ``t - log(1 + (t - y) / r)`` r (r the robust std):
    monotone, continuous, unchanged above ``t``. Points that are much better than anything
    feasible are infeasible ones; their exact values (log P* = -100 at f = 0 on the hover
    problem) would otherwise dominate the GP's standardisation and lengthscales."""
    yo = y[ok]
    if yo.numel() < 3:
        return y
    med = yo.median()
    r = float(1.4826 * (yo - med).abs().median())
    if not r > 0:
        return y
    fo = ok & feasible
    t = float(y[fo].min()) if fo.any() else float(med)
    t -= margin * r
    low = ok & (y < t)
    out = y.clone()
    out[low] = t - r * torch.log1p((t - y[low]) / r)
    return out


#: objective values <= 0 (at infeasible points only) become this fraction of the smallest positive one
LOG_FLOOR_FRACTION = 1e-3


def training_data(data: ObservedData, modelled: Sequence[int], log_objective: bool,
                  objective_tail: float | None = None) -> TrainingData:
    """``TrainingData`` of the told points: the objective (``log`` when ``log_objective`` and every
    usable objective is > 0, or when only infeasible points have values <= 0: those are floored at
    ``LOG_FLOOR_FRACTION`` x the smallest positive value first, as P* = 0 at f = 0 on the hover
    problem), its low tail compressed (``compress_low_tail``) when ``objective_tail`` is given, and
    the slack columns ``modelled`` as ``bilog(s / slack_scale(s))`` (unit-free); failed or
    non-finite rows get the worst usable values (objective: max, slacks: min; zeros while no row
    is usable)."""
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


#: L-BFGS-B iterations of a cold fit (from the default hyperparameters)
FIT_MAXITER = 200
#: relative tolerance that ends a warm-started fit early
WARM_FIT_FTOL = 1e-7
#: Cholesky jitters of the retries after a failed fit (``with_jitter_retries``)
FIT_JITTERS = (1e-6, 1e-4)


def fit_gp(X: Tensor, Y: Tensor, cfg: ModelConfig, warm: dict[str, Tensor] | None = None):
    """The batched independent-output ``SingleTaskGP`` on ``X`` ``n x d``, ``Y`` ``n x k``, in
    eval mode, with the fixed noise variance ``cfg.fixed_noise`` x each output's variance
    (GPyTorch's floor of 1e-6 on fixed noises lowered to it, so that a smaller value takes
    effect). ``warm``: hyperparameters (``hyperparameters``' output) to start from, then
    ``cfg.warm_fit_maxiter`` L-BFGS-B iterations to ``WARM_FIT_FTOL`` (``FIT_MAXITER`` from the
    defaults, also when ``warm`` does not fit the model's shapes)."""
    import gpytorch
    from botorch.fit import fit_gpytorch_mll
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Normalize, Standardize
    from gpytorch.mlls import ExactMarginalLogLikelihood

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
        # warnings (e.g. ABNORMAL line search) keep the parameters reached instead of
        # triggering BoTorch's retries from prior samples (5 fits for one); exceptions still retry
        fit_gpytorch_mll(mll, optimizer_kwargs={"options": options}, warning_handler=lambda w: True)
    model.eval()
    return model


def hyperparameters(model) -> dict[str, Tensor]:
    """Copies of the fitted model's hyperparameters (likelihood, kernel, mean): what a warm
    start loads and the optimiser's state keeps."""
    return {k: v.detach().clone() for k, v in model.state_dict().items()
            if k.startswith(("likelihood.", "covar_module.", "mean_module."))}


def fit_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that count as a failed fit (or a failed use of the fitted model)."""
    errs: list[type[BaseException]] = [RuntimeError, ValueError, ArithmeticError]
    try:
        from linear_operator.utils.errors import NanError, NotPSDError

        errs += [NotPSDError, NanError]
    except ImportError:  # pragma: no cover
        pass
    try:
        from botorch.exceptions.errors import ModelFittingError

        errs.append(ModelFittingError)
    except ImportError:  # pragma: no cover
        pass
    return tuple(errs)


def with_jitter_retries(attempt: Callable[[int], T], jitters: Sequence[float], seed: int) -> tuple[T | None, list[str]]:
    """``attempt(i)`` for ``i = 0, 1, ...``: first with GPyTorch's own Cholesky jitter, then
    with each of ``jitters``, until one returns without raising one of ``fit_errors()``.

    Each try runs inside ``botorch.utils.sampling.manual_seed(seed)`` (the same global RNG
    state every time) with warnings silenced. Returns (the first result, or None when every
    try failed; the messages of the failed tries).
    """
    import gpytorch
    from botorch.utils.sampling import manual_seed

    errors: list[str] = []
    for i, jitter in enumerate((None,) + tuple(jitters)):
        try:
            ctx = (gpytorch.settings.cholesky_jitter(float_value=jitter, double_value=jitter)
                   if jitter is not None else contextlib.nullcontext())
            with ctx, manual_seed(seed), warnings.catch_warnings(record=True):
                warnings.simplefilter("ignore")
                return attempt(i), errors
        except fit_errors() as exc:  # noqa: PERF203
            errors.append(f"{type(exc).__name__}: {str(exc)[:200]}")
    return None, errors


class FastPosterior:
    """The exact posterior mean and variance of a ``fit_gp`` model, in plain torch.

    GPyTorch's posterior costs milliseconds per call whatever the batch (dispatch through its
    lazy linear operators); an acquisition optimisation makes a hundred or more calls per
    proposal. This class computes the same quantities from the fitted model once conditioned:
    the Cholesky factor ``L`` of ``K + diag(noise)`` and ``alpha = (K + diag(noise))^-1 (y - c)``
    per output, then, for test points, ``mean = c + k_x alpha`` and ``var = k(x, x) - |L^-1 k_x|^2``
    (the latent function's posterior, as ``model.posterior(X)``), mapped back through the
    ``Standardize`` outcome transform. Differentiable in ``X``.

    Supports the model ``fit_gp`` builds (``SingleTaskGP``: ``Normalize`` inputs, ``Standardize``
    outputs, ``ConstantMean``, ``RBFKernel`` (optionally inside a
    ``ScaleKernel``), Gaussian or fixed-noise likelihood); ``supports(model)`` says whether a model is of that form (otherwise
    use BoTorch's acquisition functions).
    """

    def __init__(self, model) -> None:
        from gpytorch.kernels import ScaleKernel
        from linear_operator.utils.cholesky import psd_safe_cholesky

        X = model.train_inputs[0]
        y = model.train_targets
        if X.dim() == 2:
            X, y = X.unsqueeze(0), y.unsqueeze(0)
        k, n, d = X.shape
        kern = model.covar_module
        scale = torch.ones(k, dtype=X.dtype)
        if isinstance(kern, ScaleKernel):
            scale = kern.outputscale.detach().reshape(-1).expand(k).clone()
            kern = kern.base_kernel
        with torch.no_grad():
            self.ls = kern.lengthscale.detach().reshape(-1, 1, d).expand(k, 1, d).clone()
            self.scale = scale
            self.Z = X.detach() / self.ls
            noise = model.likelihood.noise.detach()
            # one value per training point and output (fixed noise), or one per output (inferred)
            noise = noise.reshape(k, n) if noise.numel() == k * n else noise.reshape(-1, 1).expand(k, n)
            K = self._kernel(self.Z, self.Z) + torch.diag_embed(noise)
            self.L = psd_safe_cholesky(K)
            self.c = model.mean_module.constant.detach().reshape(-1, 1).expand(k, 1).clone()
            self.alpha = torch.cholesky_solve((y.detach() - self.c).unsqueeze(-1), self.L)  # k x n x 1
            tf = model.input_transform
            self.offset, self.coef = tf.offset.detach().reshape(d), tf.coefficient.detach().reshape(d)
            ot = model.outcome_transform
            self.ymean, self.ystd = ot.means.detach().reshape(k), ot.stdvs.detach().reshape(k)

    @staticmethod
    def supports(model) -> bool:
        """Whether ``model`` has the structure this class computes (see the class docstring)."""
        try:
            from botorch.models import SingleTaskGP
            from botorch.models.transforms import Normalize, Standardize
            from gpytorch.kernels import RBFKernel, ScaleKernel
            from gpytorch.likelihoods import FixedNoiseGaussianLikelihood, GaussianLikelihood
            from gpytorch.means import ConstantMean
        except ImportError:  # pragma: no cover
            return False
        kern = model.covar_module.base_kernel if isinstance(model.covar_module, ScaleKernel) else model.covar_module
        mean = model.mean_module
        return (type(model) is SingleTaskGP and type(kern) is RBFKernel
                and type(mean) is ConstantMean
                and type(model.likelihood) in (FixedNoiseGaussianLikelihood, GaussianLikelihood)
                and type(getattr(model, "input_transform", None)) is Normalize
                and type(getattr(model, "outcome_transform", None)) is Standardize
                and kern.active_dims is None)

    def _kernel(self, A: Tensor, B: Tensor) -> Tensor:
        """RBF of lengthscale-divided points ``k x a x d``, ``k x b x d`` -> ``k x a x b``
        (GPyTorch's squared distance: |a|^2 + |b|^2 - 2 a.b, clamped at 0)."""
        sq = (A.pow(2).sum(-1, keepdim=True) + B.pow(2).sum(-1).unsqueeze(-2) - 2.0 * A @ B.transpose(-1, -2))
        return self.scale.reshape(-1, 1, 1) * torch.exp(-0.5 * sq.clamp_min(0.0))

    def __call__(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """Mean and variance, ``b x k`` each, at ``b x d`` points (unit cube, as the training data)."""
        Xn = ((X - self.offset) / self.coef).unsqueeze(0)  # 1 x b x d
        Kx = self._kernel(Xn / self.ls, self.Z)  # k x b x n
        mean = self.c + (Kx @ self.alpha).squeeze(-1)  # k x b
        v = torch.linalg.solve_triangular(self.L, Kx.transpose(-1, -2), upper=False)  # k x n x b
        var = self.scale.reshape(-1, 1) - v.pow(2).sum(-2)
        return (mean * self.ystd.unsqueeze(-1) + self.ymean.unsqueeze(-1)).transpose(0, 1), \
            (var * self.ystd.pow(2).unsqueeze(-1)).transpose(0, 1)
