"""The GP of BO: its training data, its fit (warm start, jitter retries), its hyperparameters.

Model. One batched ``SingleTaskGP`` with independent outputs: the objective (optionally
``log``) and every constraint slack that is not a known closed-form constraint (optionally
``bilog`` = sign(s) log(1 + |s|), which keeps the sign and so the feasible set, and
compresses large margins). Double precision, inputs normalised (``Normalize``), outputs
standardised (``Standardize``), hyperparameters by ``fit_gpytorch_mll``. Failed rows are
imputed with the worst observed values (objective: max, slacks: min).

Warm start. The first fit starts from the default hyperparameters; later fits start from the
previous fit's (``hyperparameters``), which the optimiser keeps in its state, so a refit
after ``load_state_dict`` is the same fit.

Robustness. A failed fit (Cholesky / NotPSD / ModelFittingError / any error in the fit or
in the use of the model: ``fit_errors``) is retried with more jitter
(``with_jitter_retries``); the caller decides what to do when every try fails.
"""

from __future__ import annotations

import contextlib
import warnings
from dataclasses import dataclass
from typing import Any, Callable, Sequence, TypeVar

import torch
from torch import Tensor

from wingbo.optim.base import ObservedData
from wingbo.optim.bo.config import BOConfig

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


#: with ``log_floor``, objective values <= 0 become this fraction of the smallest positive one
LOG_FLOOR_FRACTION = 1e-3


def training_data(data: ObservedData, modelled: Sequence[int], log_objective: bool,
                  constraint_transform: str, objective_tail: float | None = None,
                  log_floor: bool = False, scale_rows: int | None = None) -> TrainingData:
    """``TrainingData`` of the told points: the objective (``log`` when ``log_objective``
    and every usable objective is > 0; with ``log_floor`` also when only infeasible points
    have values <= 0: those are floored at ``LOG_FLOOR_FRACTION`` x the smallest positive
    value before the log, so they stay just below every positive value instead of turning the
    log off for the rest of the run), the slack columns ``modelled`` (``bilog`` when
    ``constraint_transform == "bilog"``, ``bilog(s / slack_scale(s))`` for ``"bilog-scaled"``,
    the scale over the first ``scale_rows`` rows only when given),
    with the objective's low tail compressed (``compress_low_tail``) when ``objective_tail`` is
    given; failed or non-finite rows get the worst usable values (objective: max, slacks: min;
    zeros while no row is usable)."""
    ok = ~data.failed & torch.isfinite(data.objective)
    if modelled:
        ok = ok & torch.isfinite(data.slacks[:, list(modelled)]).all(-1)
    obj = data.objective.clone()
    positive = ok & (obj > 0)
    use_log = log_objective and bool(positive[ok].all())
    floor = 1e-300
    if log_objective and log_floor and not use_log and positive.any() and bool(positive[ok & data.feasible].all()):
        # P* = 0 at f = 0 (hover), cost 0 at zero thickness (pressure-vessel): infeasible points
        # whose raw values would otherwise make the GP model the plain objective for good
        use_log, floor = True, LOG_FLOOR_FRACTION * float(obj[positive].min())
    n_floored = 0
    if use_log:
        n_floored = int((ok & ~positive).sum())
        obj = torch.log(obj.clamp(min=floor))
    if objective_tail is not None:
        obj = compress_low_tail(obj, ok, data.feasible, objective_tail)
    cols = [obj]
    units = slack_units(data.slacks[:, list(modelled)], ok, scale_rows) if constraint_transform == "bilog-scaled" \
        else None
    for c, j in enumerate(modelled):
        s = data.slacks[:, j]
        if constraint_transform == "bilog":
            cols.append(bilog(s))
        elif constraint_transform == "bilog-scaled":
            cols.append(bilog(s / units[c]))
        else:
            cols.append(s.clone())
    Y = torch.stack(cols, -1)
    if (~ok).any():
        worst = (torch.cat([Y[ok, :1].max(0).values, Y[ok, 1:].min(0).values]) if ok.any()
                 else torch.zeros(Y.shape[1], dtype=Y.dtype))
        Y[~ok] = worst
    return TrainingData(data.u.clone(), Y, use_log, n_floored)


def fit_gp(X: Tensor, Y: Tensor, cfg: BOConfig, warm: dict[str, Tensor] | None = None, optimise: bool = True):
    """The batched independent-output ``SingleTaskGP`` on ``X`` ``n x d``, ``Y`` ``n x k``, in
    eval mode.

    ``warm``: hyperparameters (``hyperparameters``' output) to start from, then
    ``cfg.warm_fit_maxiter`` L-BFGS-B iterations (``cfg.fit_maxiter`` from the defaults);
    ``optimise=False`` keeps ``warm`` as they are (only conditioning on the data). Without
    usable ``warm`` hyperparameters the fit always optimises. ``cfg.fixed_noise``: a fixed
    noise variance, relative to each output's variance (so, in the standardised units the GP
    sees, ``cfg.fixed_noise`` itself). GPyTorch rounds a fixed noise below
    ``gpytorch.settings.min_fixed_noise`` (1e-6 in float64) up to it, with a warning; the model is
    built with that floor lowered to ``cfg.fixed_noise``, so that a smaller value takes effect.
    ``cfg.infer_noise == "always"``: instead, each output's noise variance (standardised units)
    is a hyperparameter, >= ``cfg.inferred_noise_min``, fitted with the others (cold start: 1e-2);
    ``"slacks"``: only the slacks' (columns 1:), the objective's fixed at ``cfg.fixed_noise``.
    """
    import gpytorch
    from botorch.fit import fit_gpytorch_mll
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Normalize, Standardize
    from gpytorch.mlls import ExactMarginalLogLikelihood

    kw: dict[str, Any] = {}
    floor = gpytorch.settings.min_fixed_noise.value(Y.dtype)
    m = Y.shape[-1]
    infer = cfg.infer_noise == "always" or (cfg.infer_noise == "slacks" and m > 1)
    if infer:
        from gpytorch.constraints import GreaterThan, Interval
        from gpytorch.likelihoods import GaussianLikelihood

        # no prior: the marginal likelihood alone sets each output's noise above the floor
        # (BoTorch's default likelihood bounds it below at 1e-4 with a LogNormal prior)
        if cfg.infer_noise == "always":
            # noise = floor + exp(raw), not GPyTorch's softplus, whose gradient vanishes at small noises
            bound = GreaterThan(cfg.inferred_noise_min, transform=torch.exp, inv_transform=torch.log)
        else:
            # the objective's noise pinned at fixed_noise (a width-1e-6 interval), the slacks' in
            # [floor, 1]; the sigmoid's gradient at small noises is the noise, as exp's
            fixed = cfg.fixed_noise if cfg.fixed_noise is not None else 1e-6
            lo = torch.full((m, 1), cfg.inferred_noise_min, dtype=Y.dtype)
            hi = torch.ones(m, 1, dtype=Y.dtype)
            lo[0], hi[0] = fixed, fixed * (1.0 + 1e-6)
            bound = Interval(lo, hi)
        kw["likelihood"] = GaussianLikelihood(batch_shape=torch.Size([m]) if m > 1 else torch.Size(),
                                              noise_constraint=bound)
    elif cfg.fixed_noise is not None:
        kw["train_Yvar"] = torch.full_like(Y, cfg.fixed_noise) * Y.var(0, keepdim=True).clamp(min=1e-12)
        # at most fixed_noise: a value at or above GPyTorch's floor is rounded as it always was
        floor = min(floor, cfg.fixed_noise)
    if cfg.gp_mean == "linear":
        from gpytorch.means import LinearMean

        mean = LinearMean(X.shape[-1], batch_shape=torch.Size([m]) if m > 1 else torch.Size())
        # GPyTorch starts the trend at a standard normal draw; a cold fit starts at 0 instead,
        # so that it begins from the constant-mean model (the constant mean's start) and not
        # from an arbitrary slope
        mean.weights.data.zero_()
        mean.bias.data.zero_()
        kw["mean_module"] = mean.to(X)
    with gpytorch.settings.min_fixed_noise(float_value=floor, double_value=floor, half_value=floor):
        model = SingleTaskGP(X, Y, input_transform=Normalize(X.shape[-1]),
                             outcome_transform=Standardize(Y.shape[-1]), **kw)
    if infer:
        # cold start at 1e-2: from a small noise, L-BFGS-B ends a noisy output at a short
        # lengthscale that interpolates the noise (a worse local optimum of the likelihood;
        # tests/optim/test_bo_models.py); a smooth output still falls to the floor from there
        start = torch.full_like(model.likelihood.noise, max(1e-2, 10.0 * cfg.inferred_noise_min))
        if cfg.infer_noise == "slacks":
            start[0] = fixed * (1.0 + 5e-7)
        model.likelihood.noise = start
    options: dict[str, Any] = {"maxiter": cfg.fit_maxiter}
    if warm:
        own = model.state_dict()
        if all(k in own and own[k].shape == v.shape for k, v in warm.items()):
            model.load_state_dict(warm, strict=False)
            options = {"maxiter": cfg.warm_fit_maxiter}
            if cfg.warm_fit_ftol is not None:
                options.update(ftol=cfg.warm_fit_ftol, factr=None)
        else:
            optimise = True
    else:
        optimise = True
    if optimise:
        mll = ExactMarginalLogLikelihood(model.likelihood, model)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # warnings (e.g. ABNORMAL line search) keep the parameters reached instead of
            # triggering BoTorch's retries from prior samples (5 fits for one); exceptions still retry
            kwargs: dict[str, Any] = {"options": options}
            if infer and cfg.infer_noise == "slacks":
                # the sigmoid enforces the per-output interval; BoTorch's per-element fit cannot
                # take a tensor of raw bounds (the interval's, inverse-transformed: +-inf anyway)
                kwargs["bounds"] = {"likelihood.noise_covar.raw_noise": (None, None)}
            fit_gpytorch_mll(mll, optimizer_kwargs=kwargs, warning_handler=lambda w: True)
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
    outputs, ``ConstantMean`` or ``LinearMean``, ``RBFKernel`` (optionally inside a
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
            mean = model.mean_module
            if hasattr(mean, "weights"):  # LinearMean on the normalised inputs: c + x w
                self.w = mean.weights.detach().reshape(k, d, 1).clone()
                self.c = mean.bias.detach().reshape(k, 1).clone()
                prior = self.c + (X.detach() @ self.w).squeeze(-1)  # k x n
            else:
                self.w = None
                self.c = mean.constant.detach().reshape(-1, 1).expand(k, 1).clone()
                prior = self.c
            self.alpha = torch.cholesky_solve((y.detach() - prior).unsqueeze(-1), self.L)  # k x n x 1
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
            from gpytorch.means import ConstantMean, LinearMean
        except ImportError:  # pragma: no cover
            return False
        kern = model.covar_module.base_kernel if isinstance(model.covar_module, ScaleKernel) else model.covar_module
        mean = model.mean_module
        return (type(model) is SingleTaskGP and type(kern) is RBFKernel
                and (type(mean) is ConstantMean or (type(mean) is LinearMean and mean.bias is not None))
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
        prior = self.c if self.w is None else self.c + (Xn @ self.w).squeeze(-1)  # k x 1 or k x b
        mean = prior + (Kx @ self.alpha).squeeze(-1)  # k x b
        v = torch.linalg.solve_triangular(self.L, Kx.transpose(-1, -2), upper=False)  # k x n x b
        var = self.scale.reshape(-1, 1) - v.pow(2).sum(-2)
        return (mean * self.ystd.unsqueeze(-1) + self.ymean.unsqueeze(-1)).transpose(0, 1), \
            (var * self.ystd.pow(2).unsqueeze(-1)).transpose(0, 1)
