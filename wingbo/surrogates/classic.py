"""The CAND family's single models under the ``Surrogate`` interface: cubic RBF, DACE Kriging,
additive MARS (the mixture is ``wingbo.surrogates.mixture.MixtureSurrogate``).

The numerics are those of ``rbf``, ``kriging`` and ``mars`` unchanged (the functions the
CAND baseline replicates from the 2012 toolbox); these classes only add the interface:
several target columns (RBF and Kriging fit them as one batch, MARS one model per column),
state dicts and the config dataclasses. Inputs are used as given (the unit cube for
datasets; any coordinates work, the models are what the toolbox fits on them).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import torch
from torch import Tensor

from wingbo._util.threads import torch_threads
from wingbo.surrogates.base import Prediction, Surrogate, SurrogateConfig, check_config_fields
from wingbo.surrogates.kriging import (THETA_BOUNDS, fit_kriging, kriging_from_state, kriging_state,
                                      predict_kriging)
from wingbo.surrogates.mars import AdditiveMARS, mars_from_state, mars_state
from wingbo.surrogates.rbf import fit_cubic_rbf, predict_cubic_rbf

__all__ = ["RBFConfig", "RBFSurrogate", "KrigingConfig", "KrigingSurrogate", "MARSConfig", "MARSSurrogate"]


def _threads(threads: int | None) -> None:
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        from wingbo.errors import ConfigError

        raise ConfigError(f"threads must be an integer >= 1 or None, got {threads!r}")


# ---------------------------------------------------------------------------------------- RBF
@dataclass(frozen=True)
class RBFConfig(SurrogateConfig):
    """Cubic RBF with a linear tail (no settings of its own; ``threads``: torch threads
    during the solve, None leaves the global setting; default 1: batched LU of size >= 160
    deadlocks in torch 2.13's MKL with 2 threads, see ``wingbo._util.threads``)."""

    threads: int | None = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        _threads(self.threads)


class RBFSurrogate(Surrogate):
    """Cubic RBF interpolant (``wingbo.surrogates.rbf``), all target columns in one batched solve."""

    name = "rbf"
    config_class = RBFConfig
    max_n = 10_000  # a dense (n + d + 1)^2 saddle-point solve: 10^4 is ~0.8 GB and ~10 s here

    def _fit(self, X: Tensor, Y: Tensor, dY: Tensor | None) -> None:
        X, Y = X.to(torch.float64), Y.to(torch.float64)
        k = Y.shape[1]
        with torch_threads(self.config.threads):
            self._X = X
            self._lam, self._gamma = fit_cubic_rbf(X.expand(k, *X.shape), Y.T.contiguous())

    def _predict(self, X: Tensor) -> Prediction:
        k = self._lam.shape[0]
        X = X.to(torch.float64)
        with torch_threads(self.config.threads):
            out = predict_cubic_rbf(X.expand(k, *X.shape), self._X.expand(k, *self._X.shape), self._lam, self._gamma)
        return Prediction(out.T)

    def _model_state(self) -> dict[str, Any]:
        return {"X": self._X, "lam": self._lam, "gamma": self._gamma}

    def _load_model_state(self, state: Mapping[str, Any]) -> None:
        self._X, self._lam, self._gamma = state["X"], state["lam"], state["gamma"]


# ---------------------------------------------------------------------------------------- Kriging
@dataclass(frozen=True)
class KrigingConfig(SurrogateConfig):
    """DACE Kriging (linear trend, Gaussian correlation, ``theta`` in ``theta_bounds`` from
    ``theta0``; L-BFGS-B with ``max_iter`` iterations), see ``wingbo.surrogates.kriging``."""

    theta0: float = 1.0
    theta_bounds: tuple[float, float] = THETA_BOUNDS
    max_iter: int = 200
    threads: int | None = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        check_config_fields(self, positive_ints=("max_iter",), positive_floats=("theta0",))
        lo, hi = self.theta_bounds
        if not (0 < lo < hi):
            from wingbo.errors import ConfigError

            raise ConfigError(f"KrigingConfig.theta_bounds must be 0 < lower < upper, got {self.theta_bounds}")
        _threads(self.threads)


class KrigingSurrogate(Surrogate):
    """DACE Kriging (``wingbo.surrogates.kriging``): all target columns in one batched
    likelihood optimisation (the outputs share no hyperparameters)."""

    name = "kriging"
    config_class = KrigingConfig
    max_n = 1_000  # n^2 d squared differences and an n^3 Cholesky per likelihood evaluation

    def _fit(self, X: Tensor, Y: Tensor, dY: Tensor | None) -> None:
        X, Y = X.to(torch.float64), Y.to(torch.float64)
        c = self.config
        with torch_threads(c.threads):
            self._model = fit_kriging(X.expand(Y.shape[1], *X.shape), Y.T.contiguous(), theta0=c.theta0,
                                      bounds=tuple(c.theta_bounds), max_iter=c.max_iter)

    def _fit_info(self) -> dict[str, Any]:
        return {"theta": self._model.theta.tolist(), "objective": self._model.objective.tolist()}

    def _predict(self, X: Tensor) -> Prediction:
        k = self._model.S.shape[0]
        with torch_threads(self.config.threads):
            return Prediction(predict_kriging(self._model, X.to(torch.float64).expand(k, *X.shape)).T)

    def _model_state(self) -> dict[str, Any]:
        return kriging_state(self._model)

    def _load_model_state(self, state: Mapping[str, Any]) -> None:
        self._model = kriging_from_state(dict(state))


# ---------------------------------------------------------------------------------------- MARS
@dataclass(frozen=True)
class MARSConfig(SurrogateConfig):
    """Additive MARS as ARESLab builds it by default (``wingbo.surrogates.mars``):
    ``max_funcs`` basis functions at most, GCV penalty ``c``, forward-pass ``threshold``,
    piecewise-cubic final model (``cubic``)."""

    max_funcs: int = 21
    c: float = 3.0
    threshold: float = 1e-4
    cubic: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        check_config_fields(self, positive_ints=("max_funcs",), positive_floats=("c", "threshold"))


class MARSSurrogate(Surrogate):
    """Additive MARS, one model per target column."""

    name = "mars"
    config_class = MARSConfig
    max_n = 10_000

    def _fit(self, X: Tensor, Y: Tensor, dY: Tensor | None) -> None:
        c = self.config
        X = X.to(torch.float64)
        self._models = [AdditiveMARS.fit(X, Y[:, j].to(torch.float64), max_funcs=c.max_funcs, c=c.c,
                                         threshold=c.threshold, cubic=c.cubic) for j in range(Y.shape[1])]

    def _fit_info(self) -> dict[str, Any]:
        return {"basis_functions": [len(m.basis) for m in self._models], "gcv": [m.gcv for m in self._models]}

    def _predict(self, X: Tensor) -> Prediction:
        X = X.to(torch.float64)
        return Prediction(torch.stack([m.predict(X) for m in self._models], dim=1))

    def _model_state(self) -> dict[str, Any]:
        return {"models": [mars_state(m) for m in self._models]}

    def _load_model_state(self, state: Mapping[str, Any]) -> None:
        self._models = [mars_from_state(s) for s in state["models"]]
