"""The peer: SMT's Kriging (``KRG``), Kriging with partial least squares (``KPLS``) and the
gradient-enhanced neural network (``GENN``), behind the ``Surrogate`` interface, so that the
surrogate benchmark runs them on the same splits as wingbo's models.

SMT (the Surrogate Modeling Toolbox, Bouhlel et al. 2019; Saves et al. 2024) is optional:
``pip install 'wingbo[smt]'``. Without it, making one of these models raises
``DependencyError`` saying so, and the benchmark skips them with that reason.

Each target column gets its own SMT model (SMT's Kriging is single-output). Predictions are
NumPy (float64): not differentiable by autograd (``differentiable = False``). A saved model
stores its training data and settings, and ``load_state_dict`` refits it (deterministic:
SMT's own ``seed`` option is set from ``config.seed``); SMT objects are not stored, so a
saved file stays readable with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import torch
from torch import Tensor

from wingbo.errors import DependencyError
from wingbo.surrogates.base import Prediction, Surrogate, SurrogateConfig, check_config_fields

__all__ = ["SMTKrigingConfig", "SMTKRGSurrogate", "SMTKPLSSurrogate", "SMTGENNConfig", "SMTGENNSurrogate",
           "smt_available", "smt_missing_reason"]


def smt_missing_reason() -> str | None:
    """Why SMT cannot be used here (None when it can); looks the package up without importing it
    (importing SMT takes seconds)."""
    import importlib.util

    if importlib.util.find_spec("smt") is None:
        return "SMT is not installed (pip install 'wingbo[smt]')"
    return None


def smt_available() -> bool:
    return smt_missing_reason() is None


def _models():
    why = smt_missing_reason()
    if why:
        raise DependencyError(why)
    import smt.surrogate_models as sm

    return sm


@dataclass(frozen=True)
class SMTKrigingConfig(SurrogateConfig):
    """SMT Kriging settings: ``corr`` correlation (``squar_exp``, ``matern52``, ...), ``poly``
    trend (``constant``, ``linear``), ``n_start`` likelihood restarts, ``n_comp`` PLS
    components (KPLS only). The rest are SMT's defaults."""

    corr: str = "squar_exp"
    poly: str = "constant"
    n_start: int = 10
    n_comp: int = 2

    def __post_init__(self) -> None:
        super().__post_init__()
        check_config_fields(self, positive_ints=("n_start", "n_comp"))


class _SMTBase(Surrogate):
    differentiable = False

    def _new(self, n: int, d: int):
        raise NotImplementedError

    def _train_one(self, sm, X: np.ndarray, y: np.ndarray, dy: np.ndarray | None) -> None:
        sm.set_training_values(X, y.reshape(-1, 1))
        if dy is not None:
            for i in range(X.shape[1]):
                sm.set_training_derivatives(X, dy[:, i].reshape(-1, 1), i)
        sm.train()

    def _fit(self, X: Tensor, Y: Tensor, dY: Tensor | None) -> None:
        self._data = {"X": X.double().cpu(), "Y": Y.double().cpu(), "dY": None if dY is None else dY.double().cpu()}
        self._refit()

    def _refit(self) -> None:
        X = self._data["X"].numpy()
        Y = self._data["Y"].numpy()
        dY = None if self._data["dY"] is None else self._data["dY"].numpy()
        self._sms = []
        for j in range(Y.shape[1]):
            sm = self._new(*X.shape)
            self._train_one(sm, X, Y[:, j], None if dY is None else dY[:, j, :])
            self._sms.append(sm)

    def _predict(self, X: Tensor) -> Prediction:
        x = X.detach().double().cpu().numpy()
        mean = np.stack([sm.predict_values(x)[:, 0] for sm in self._sms], axis=1)
        std = None
        if self.has_std:
            std = np.sqrt(np.clip(np.stack([sm.predict_variances(x)[:, 0] for sm in self._sms], axis=1), 0, None))
            std = torch.from_numpy(std)
        return Prediction(torch.from_numpy(mean), std)

    def _model_state(self) -> dict[str, Any]:
        return dict(self._data)

    def _load_model_state(self, state: Mapping[str, Any]) -> None:
        self._data = {"X": state["X"], "Y": state["Y"], "dY": state.get("dY")}
        self._refit()


class SMTKRGSurrogate(_SMTBase):
    """SMT ``KRG`` (ordinary Kriging, ARD squared-exponential by default)."""

    name = "smt-krg"
    config_class = SMTKrigingConfig
    has_std = True
    max_n = 1_000

    def _new(self, n: int, d: int):
        c = self.config
        return _models().KRG(corr=c.corr, poly=c.poly, n_start=c.n_start, seed=int(c.seed),
                             print_global=False)


class SMTKPLSSurrogate(_SMTBase):
    """SMT ``KPLS`` (Kriging with ``n_comp`` partial-least-squares hyperparameters)."""

    name = "smt-kpls"
    config_class = SMTKrigingConfig
    has_std = True
    max_n = 1_000

    def _new(self, n: int, d: int):
        c = self.config
        return _models().KPLS(corr=c.corr, poly=c.poly, n_start=c.n_start, n_comp=min(c.n_comp, d),
                              seed=int(c.seed), print_global=False)


@dataclass(frozen=True)
class SMTGENNConfig(SurrogateConfig):
    """SMT ``GENN`` settings (its names): ``hidden_layer_sizes``, ``alpha`` (learning rate),
    ``lambd`` (L2), ``gamma`` (gradient-enhancement weight: 0 ignores the gradients),
    ``num_iterations``, ``num_epochs``, ``mini_batch_size`` (-1: full batch)."""

    hidden_layer_sizes: tuple[int, ...] = (32, 32)
    alpha: float = 0.05
    lambd: float = 0.01
    gamma: float = 1.0
    num_iterations: int = 1000
    num_epochs: int = 1
    mini_batch_size: int = -1

    def __post_init__(self) -> None:
        super().__post_init__()
        check_config_fields(self, positive_ints=("num_iterations", "num_epochs"), positive_floats=("alpha",),
                            nonneg_floats=("lambd", "gamma"))


class SMTGENNSurrogate(_SMTBase):
    """SMT ``GENN``: a gradient-enhanced MLP (values and ``dY``), the peer of ``mlp-sobolev``."""

    name = "smt-genn"
    config_class = SMTGENNConfig
    uses_gradients = True
    max_n = 10_000

    def _new(self, n: int, d: int):
        c = self.config
        return _models().GENN(hidden_layer_sizes=list(c.hidden_layer_sizes), alpha=c.alpha, lambd=c.lambd,
                              gamma=c.gamma, num_iterations=c.num_iterations, num_epochs=c.num_epochs,
                              mini_batch_size=c.mini_batch_size, seed=int(c.seed), is_normalize=True,
                              print_global=False)
