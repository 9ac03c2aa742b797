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

__all__ = ["bilog", "TrainingData", "training_data", "fit_gp", "hyperparameters", "fit_errors",
           "with_jitter_retries"]

T = TypeVar("T")


def bilog(y: Tensor) -> Tensor:
    """sign(y) log(1 + |y|): keeps the sign (the feasible set), compresses large margins."""
    return torch.sign(y) * torch.log1p(y.abs())


@dataclass(frozen=True)
class TrainingData:
    """The GP's training data: ``X`` ``n x d`` (unit cube), ``Y`` ``n x (1 + k)`` (the
    objective, then the ``k`` modelled slacks, transformed and imputed), and whether the
    objective column is ``log``-transformed."""

    X: Tensor
    Y: Tensor
    log_objective: bool


def training_data(data: ObservedData, modelled: Sequence[int], log_objective: bool,
                  constraint_transform: str) -> TrainingData:
    """``TrainingData`` of the told points: the objective (``log`` when ``log_objective``
    and every usable objective is > 0), the slack columns ``modelled`` (``bilog`` when
    ``constraint_transform == "bilog"``); failed or non-finite rows get the worst usable
    values (objective: max, slacks: min; zeros while no row is usable)."""
    ok = ~data.failed & torch.isfinite(data.objective)
    if modelled:
        ok = ok & torch.isfinite(data.slacks[:, list(modelled)]).all(-1)
    obj = data.objective.clone()
    use_log = log_objective and bool((obj[ok] > 0).all())
    if use_log:
        obj = torch.log(obj.clamp(min=1e-300))
    cols = [obj]
    for j in modelled:
        s = data.slacks[:, j]
        cols.append(bilog(s) if constraint_transform == "bilog" else s.clone())
    Y = torch.stack(cols, -1)
    if (~ok).any():
        worst = (torch.cat([Y[ok, :1].max(0).values, Y[ok, 1:].min(0).values]) if ok.any()
                 else torch.zeros(Y.shape[1], dtype=Y.dtype))
        Y[~ok] = worst
    return TrainingData(data.u.clone(), Y, use_log)


def fit_gp(X: Tensor, Y: Tensor, cfg: BOConfig, warm: dict[str, Tensor] | None = None, optimise: bool = True):
    """The batched independent-output ``SingleTaskGP`` on ``X`` ``n x d``, ``Y`` ``n x k``, in
    eval mode.

    ``warm``: hyperparameters (``hyperparameters``' output) to start from, then
    ``cfg.warm_fit_maxiter`` L-BFGS-B iterations (``cfg.fit_maxiter`` from the defaults);
    ``optimise=False`` keeps ``warm`` as they are (only conditioning on the data). Without
    usable ``warm`` hyperparameters the fit always optimises. ``cfg.fixed_noise``: a fixed
    noise variance, relative to each output's variance.
    """
    from botorch.fit import fit_gpytorch_mll
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Normalize, Standardize
    from gpytorch.mlls import ExactMarginalLogLikelihood

    kw: dict[str, Any] = {}
    if cfg.fixed_noise is not None:
        kw["train_Yvar"] = torch.full_like(Y, cfg.fixed_noise) * Y.var(0, keepdim=True).clamp(min=1e-12)
    model = SingleTaskGP(X, Y, input_transform=Normalize(X.shape[-1]),
                         outcome_transform=Standardize(Y.shape[-1]), **kw)
    maxiter = cfg.fit_maxiter
    if warm:
        own = model.state_dict()
        if all(k in own and own[k].shape == v.shape for k, v in warm.items()):
            model.load_state_dict(warm, strict=False)
            maxiter = cfg.warm_fit_maxiter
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
            fit_gpytorch_mll(mll, optimizer_kwargs={"options": {"maxiter": maxiter}},
                             warning_handler=lambda w: True)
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
