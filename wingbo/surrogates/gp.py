"""Gaussian processes: the exact GP of BoTorch (``SingleTaskGP``) and a GP with derivative
observations (GPyTorch's ``RBFKernelGrad`` / ``Matern52KernelGrad``).

``ExactGPSurrogate``: one batched ``SingleTaskGP`` with independent outputs on the unit cube
(BoTorch's defaults: ARD kernel with its dimension-scaled priors, a learned homoskedastic
noise), outputs standardised (``Standardize``), hyperparameters by ``fit_gpytorch_mll``
(L-BFGS-B on the exact marginal likelihood), float64. Linear algebra is forced to be exact
(``max_cholesky_size``): GPyTorch would otherwise switch to conjugate gradients above 800
points. Cost: an ``n^3`` Cholesky per likelihood evaluation; on the 2-core machine of this
project a fit takes about two minutes at n = 1,000 (``max_n``; about n^3 beyond).

``GradientGPSurrogate``: one GPyTorch ``ExactGP`` per output, observing the value and its
``d`` partial derivatives (``ConstantMeanGrad``, ``ScaleKernel(RBFKernelGrad)`` or
``Matern52KernelGrad``, a ``MultitaskGaussianLikelihood`` over the ``d + 1`` tasks), fitted by
``fit_gpytorch_mll``. Its kernel matrix is dense ``n (d + 1)`` square, so one Cholesky costs
``(9 n)^3 / 3`` for the hover problem's d = 8: measured in docs/surrogates.md, practical up to
a few hundred designs here (``max_n``).

Both predict a mean and a standard deviation (the latent function's, without the noise),
differentiable in the inputs by autograd.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
import warnings
from dataclasses import dataclass
from typing import Any, Mapping

import torch
from torch import Tensor

from wingbo.errors import ConfigError
from wingbo.surrogates.base import Prediction, Surrogate, SurrogateConfig, check_config_fields

__all__ = ["ExactGPConfig", "ExactGPSurrogate", "GradientGPConfig", "GradientGPSurrogate", "exact_gp_settings"]

_EXACT_LIMIT = 10**7  # max_cholesky_size: always Cholesky, never CG/Lanczos


def exact_gp_settings():
    """GPyTorch settings for exact GP algebra (Cholesky solves, exact predictive variances)."""
    import gpytorch

    stack = contextlib.ExitStack()
    stack.enter_context(gpytorch.settings.max_cholesky_size(_EXACT_LIMIT))
    stack.enter_context(gpytorch.settings.fast_pred_var(False))
    stack.enter_context(gpytorch.settings.fast_computations(covar_root_decomposition=False, log_prob=False,
                                                            solves=False))
    return stack


#: the exact GP's default time budget for ``n`` designs (``max_seconds = None``), for its
#: ``n^3`` cost: ``GP_BUDGET_BASE_S + GP_BUDGET_S_AT_1000 (n / 1000)^3`` seconds
GP_BUDGET_BASE_S, GP_BUDGET_S_AT_1000 = 20.0, 160.0
GP_BUDGET_RULE = f"{GP_BUDGET_BASE_S:g} + {GP_BUDGET_S_AT_1000:g} (n / 1000)^3 s"


def gp_budget_seconds(max_seconds: float | None, n: int) -> float | None:
    """The exact GP's time budget [s]: ``max_seconds``, the rule ``GP_BUDGET_RULE`` where it is
    None, no budget (None) where it is inf."""
    if max_seconds is None:
        return GP_BUDGET_BASE_S + GP_BUDGET_S_AT_1000 * (n / 1000.0) ** 3
    return None if math.isinf(max_seconds) else float(max_seconds)


#: likelihood evaluations per L-BFGS-B iteration in a GP's plan (line searches take one or two);
#: the fewest iterations a plan gives the likelihood fit
GP_EVALS_PER_ITER, GP_MIN_ITER = 1.5, 10


def _mll_eval_seconds(mll) -> float:
    """Seconds of one evaluation of the negative marginal likelihood and its gradient (the cost
    of an L-BFGS-B step of ``fit_gpytorch_mll``); the gradients are cleared after it."""
    model = mll.model
    mll.train()
    t = time.perf_counter()
    with exact_gp_settings():
        out = mll(model(*model.train_inputs), model.train_targets)
        (-out.sum()).backward()
    seconds = time.perf_counter() - t
    for p in mll.parameters():
        p.grad = None
    return seconds


def _fit_mll(mll, maxiter: int, seed: int, budget: float | None = None, progress: str | None = None) -> dict:
    """``fit_gpytorch_mll`` (L-BFGS-B) for at most ``maxiter`` iterations, fewer where one
    measured likelihood evaluation says that ``maxiter`` would not fit in ``budget`` seconds
    (BoTorch's own ``timeout_sec`` is ignored by its batched fit of independent outputs, which
    ``SingleTaskGP`` with several outputs uses); ``progress``: a tqdm bar of that name on
    stderr. Returns the plan (``planned_iterations``, ``eval_seconds``) and the seconds taken."""
    from botorch.fit import fit_gpytorch_mll
    from botorch.utils.sampling import manual_seed

    t0 = time.perf_counter()
    planned, eval_s = maxiter, None
    if budget is not None:
        eval_s = _mll_eval_seconds(mll)
        fits = int(max(0.0, 0.9 * budget - (time.perf_counter() - t0)) / (GP_EVALS_PER_ITER * eval_s))
        planned = max(min(GP_MIN_ITER, maxiter), min(maxiter, fits))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=planned, unit="it", desc=progress, dynamic_ncols=True, file=sys.stderr, mininterval=0.5,
                   postfix="" if budget is None else f"budget {budget:.0f} s")
    count = {"n": 0}

    def callback(*_) -> None:  # scipy's per-iteration callback
        count["n"] += 1
        if bar is not None:
            bar.update(min(planned, count["n"]) - bar.n)

    try:
        with manual_seed(seed), warnings.catch_warnings(), exact_gp_settings():
            warnings.simplefilter("ignore")
            fit_gpytorch_mll(mll, optimizer_kwargs={"options": {"maxiter": planned}, "callback": callback},
                             warning_handler=lambda w: True)
    finally:
        if bar is not None:
            bar.close()
    return {"planned_iterations": planned, "eval_seconds": eval_s, "mll_seconds": time.perf_counter() - t0}


# ---------------------------------------------------------------------------------------- exact GP
@dataclass(frozen=True)
class ExactGPConfig(SurrogateConfig):
    """Settings of ``ExactGPSurrogate``: ``fit_maxiter`` L-BFGS-B iterations of the
    likelihood fit; ``kernel``: ``"rbf"`` (BoTorch's default) or ``"matern52"``;
    ``max_seconds``: the likelihood fit's time budget (None: ``GP_BUDGET_RULE`` by n; inf: none);
    the card records it (``fit_info["budget_seconds"]``); ``threads``: torch threads during the
    fit (None: leave the global setting; 1 by default, as the MLPs: robust on shared cores)."""

    fit_maxiter: int = 200
    kernel: str = "rbf"
    max_seconds: float | None = None
    threads: int | None = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        check_config_fields(self, positive_ints=("fit_maxiter",) + (() if self.threads is None else ("threads",)))
        if self.max_seconds is not None and (isinstance(self.max_seconds, bool) or not isinstance(
                self.max_seconds, (int, float)) or not self.max_seconds > 0):
            raise ConfigError(f"ExactGPConfig.max_seconds must be a number > 0 (inf: no time budget; None: the "
                              f"default budget by n), got {self.max_seconds!r}")
        if self.kernel not in ("rbf", "matern52"):
            raise ConfigError(f"ExactGPConfig.kernel must be 'rbf' or 'matern52', got {self.kernel!r}")


class ExactGPSurrogate(Surrogate):
    """Exact GP (BoTorch ``SingleTaskGP``, independent outputs), mean and standard deviation."""

    name = "gp"
    config_class = ExactGPConfig
    has_std = True
    cuda = True
    max_n = 1_000  # measured: 134 s at n = 1,000 (2 outputs) on the shared 2-core machine; ~n^3 beyond

    def _build(self, X: Tensor, Y: Tensor):
        from botorch.models import SingleTaskGP
        from botorch.models.transforms import Standardize

        kw: dict[str, Any] = {}
        if self.config.kernel == "matern52":
            from gpytorch.kernels import MaternKernel, ScaleKernel

            kw["covar_module"] = ScaleKernel(MaternKernel(nu=2.5, ard_num_dims=X.shape[1],
                                                          batch_shape=torch.Size([Y.shape[1]]) if Y.shape[1] > 1
                                                          else torch.Size()))
        return SingleTaskGP(X, Y, outcome_transform=Standardize(Y.shape[1]), **kw)

    def _fit(self, X: Tensor, Y: Tensor, dY: Tensor | None) -> None:
        from gpytorch.mlls import ExactMarginalLogLikelihood

        dev = self.device
        X, Y = X.to(dev, torch.float64), Y.to(dev, torch.float64)
        self._X, self._Y = X, Y
        model = self._build(X, Y)
        budget = gp_budget_seconds(self.config.max_seconds, X.shape[0])
        from wingbo._util.threads import torch_threads

        with torch_threads(self.config.threads):
            info = _fit_mll(ExactMarginalLogLikelihood(model.likelihood, model), self.config.fit_maxiter,
                            int(self.config.seed), budget, f"{self.name} likelihood fit" if self.progress else None)
        self._info = {**info, "budget_seconds": budget,
                      "budget_rule": GP_BUDGET_RULE if self.config.max_seconds is None else "max_seconds"}
        self._model = model.eval()

    def _fit_info(self) -> dict[str, Any]:
        k = self._model.covar_module
        ls = getattr(getattr(k, "base_kernel", k), "lengthscale", None)
        return {**getattr(self, "_info", {}), "lengthscale": None if ls is None else ls.detach().cpu().tolist(),
                "noise": self._model.likelihood.noise.detach().cpu().tolist()}

    def _predict(self, X: Tensor) -> Prediction:
        dev = self._X.device
        means, stds = [], []
        with exact_gp_settings():
            for lo in range(0, X.shape[0], 16384):
                post = self._model.posterior(X[lo:lo + 16384].to(dev, torch.float64))
                means.append(post.mean.to(X.device))
                stds.append(post.variance.clamp_min(0).sqrt().to(X.device))
        return Prediction(torch.cat(means), torch.cat(stds))

    def _model_state(self) -> dict[str, Any]:
        return {"X": self._X.cpu(), "Y": self._Y.cpu(),
                "model": {k: v.detach().cpu() for k, v in self._model.state_dict().items()}}

    def _load_model_state(self, state: Mapping[str, Any]) -> None:
        dev = self.device
        self._X, self._Y = state["X"].to(dev), state["Y"].to(dev)
        model = self._build(self._X, self._Y)
        model.load_state_dict({k: v.to(dev) for k, v in state["model"].items()})
        self._model = model.eval()


# ---------------------------------------------------------------------------------------- gradient GP
@dataclass(frozen=True)
class GradientGPConfig(SurrogateConfig):
    """Settings of ``GradientGPSurrogate``: ``kernel`` ``"rbf"`` (``RBFKernelGrad``) or
    ``"matern52"`` (``Matern52KernelGrad``); ``fit_maxiter`` L-BFGS-B iterations."""

    kernel: str = "rbf"
    fit_maxiter: int = 100

    def __post_init__(self) -> None:
        super().__post_init__()
        check_config_fields(self, positive_ints=("fit_maxiter",))
        if self.kernel not in ("rbf", "matern52"):
            raise ConfigError(f"GradientGPConfig.kernel must be 'rbf' or 'matern52', got {self.kernel!r}")


def _grad_gp_class():
    import gpytorch

    class _GradGP(gpytorch.models.ExactGP):
        """Values and gradients jointly: targets ``n x (d + 1)``."""

        def __init__(self, X: Tensor, T: Tensor, likelihood, kernel: str) -> None:
            super().__init__(X, T, likelihood)
            d = X.shape[-1]
            self.mean_module = gpytorch.means.ConstantMeanGrad()
            base = (gpytorch.kernels.RBFKernelGrad(ard_num_dims=d) if kernel == "rbf"
                    else gpytorch.kernels.Matern52KernelGrad(ard_num_dims=d))
            self.covar_module = gpytorch.kernels.ScaleKernel(base)

        def forward(self, x: Tensor):
            return gpytorch.distributions.MultitaskMultivariateNormal(self.mean_module(x), self.covar_module(x))

        def transform_inputs(self, X: Tensor, input_transform=None) -> Tensor:
            """No input transform (BoTorch's fitting closure asks for one)."""
            return X

    return _GradGP


class GradientGPSurrogate(Surrogate):
    """GP with derivative observations, one per output (mean and standard deviation)."""

    name = "gp-grad"
    config_class = GradientGPConfig
    has_std = True
    cuda = True
    uses_gradients = True
    max_n = 100  # dense n (d + 1) kernel: 900 x 900 at n = 100 already takes ~1 min to fit here (docs/surrogates.md)

    def _build(self, X: Tensor, T: Tensor):
        import gpytorch

        lik = gpytorch.likelihoods.MultitaskGaussianLikelihood(num_tasks=X.shape[1] + 1).to(X)
        return _grad_gp_class()(X, T, lik, self.config.kernel).to(X)

    def _targets(self, Y: Tensor, dY: Tensor) -> tuple[list[Tensor], Tensor, Tensor]:
        mean, std = Y.mean(0), Y.std(0).clamp_min(1e-12)
        T = [torch.cat([((Y[:, j] - mean[j]) / std[j]).unsqueeze(-1), dY[:, j, :] / std[j]], dim=-1)
             for j in range(Y.shape[1])]
        return T, mean, std

    def _fit(self, X: Tensor, Y: Tensor, dY: Tensor | None) -> None:
        import gpytorch

        dev = self.device
        X, Y, dY = X.to(dev, torch.float64), Y.to(dev, torch.float64), dY.to(dev, torch.float64)
        T, self._mean, self._std = self._targets(Y, dY)
        self._X, self._T = X, T
        self._models = []
        for t in T:
            model = self._build(X, t)
            _fit_mll(gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model), self.config.fit_maxiter,
                     int(self.config.seed))
            self._models.append(model.eval())

    def _fit_info(self) -> dict[str, Any]:
        return {"lengthscale": [m.covar_module.base_kernel.lengthscale.detach().cpu().tolist() for m in self._models]}

    def _predict(self, X: Tensor) -> Prediction:
        dev = self._X.device
        means, stds = [], []
        with exact_gp_settings():
            # small chunks: GPyTorch forms the (q (d + 1))^2 test covariance of a chunk for its variance
            for lo in range(0, X.shape[0], 256):
                xb = X[lo:lo + 256].to(dev, torch.float64)
                mu, sd = [], []
                for j, m in enumerate(self._models):
                    f = m(xb)
                    mu.append(f.mean[:, 0] * self._std[j] + self._mean[j])
                    sd.append(f.variance[:, 0].clamp_min(0).sqrt() * self._std[j])
                means.append(torch.stack(mu, -1).to(X.device))
                stds.append(torch.stack(sd, -1).to(X.device))
        return Prediction(torch.cat(means), torch.cat(stds))

    def _model_state(self) -> dict[str, Any]:
        return {"X": self._X.cpu(), "T": [t.cpu() for t in self._T], "mean": self._mean.cpu(), "std": self._std.cpu(),
                "models": [{k: v.detach().cpu() for k, v in m.state_dict().items()} for m in self._models]}

    def _load_model_state(self, state: Mapping[str, Any]) -> None:
        dev = self.device
        self._X, self._T = state["X"].to(dev), [t.to(dev) for t in state["T"]]
        self._mean, self._std = state["mean"].to(dev), state["std"].to(dev)
        self._models = []
        for t, sd in zip(self._T, state["models"]):
            m = self._build(self._X, t)
            m.load_state_dict({k: v.to(dev) for k, v in sd.items()})
            self._models.append(m.eval())
