"""The ``Surrogate`` interface: fit / predict on unit-cube inputs, state, one-file save/load.

Every model of ``wingbo.surrogates`` (GPs, the CAND family, the neural surrogates, the SMT
peers) is a ``Surrogate``:

    >>> from wingbo.surrogates import make_surrogate                       # doctest: +SKIP
    >>> model = make_surrogate("mlp", hidden=(64, 64), seed=0).fit(X, Y)    # X: n x d, Y: n x k
    >>> pred = model.predict(Xq)                                            # pred.mean: q x k
    >>> model.save("model.pt"); same = load_surrogate("model.pt")

Conventions (BoTorch's: public validates, private computes):

* ``X``: ``n x d`` float tensor of inputs in the unit cube (the optimiser's and the
  datasets' ``u0 .. u7`` coordinates). Points outside the cube are predicted too
  (extrapolation); the CAND family also accepts any other coordinates, e.g. CAND's raw display
  units, and then predicts in those.
* ``Y``: ``n x k`` targets (``n`` is read as ``n x 1``); ``dY``: optional ``n x k x d``
  derivatives of the targets with respect to ``X`` (used by the gradient-enhanced models,
  ignored by the others).
* ``predict(X)`` -> ``Prediction(mean q x k, std q x k or None)``: float64 on the CPU
  unless the model was fitted on another device. Where the model allows
  (``differentiable``), the prediction is a differentiable function of ``X`` (autograd):
  call it on an ``X`` with ``requires_grad``.
* ``state_dict()`` / ``load_state_dict()``: plain dicts of tensors and JSON values
  (``torch.load(weights_only=True)`` reads them). ``save(path)`` writes one file holding the
  state and a *model card* (model name, settings, data fingerprint, fit time, metrics,
  package versions, date); ``load_surrogate(path)`` gives the fitted model back.

Each model has one frozen config dataclass (``config_class``), validated in
``__post_init__`` (``ConfigError``), holding every setting and its ``seed``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Mapping

import numpy as np
import torch
from torch import Tensor

from wingbo._util.devices import resolve_device
from wingbo._util.provenance import package_versions, utc_now_iso
from wingbo.errors import ConfigError, DatasetError

__all__ = ["Surrogate", "SurrogateConfig", "Prediction", "data_fingerprint", "FILE_FORMAT", "SURROGATE_PACKAGES",
           "check_config_fields"]

#: the format of a saved surrogate file (``save``/``load_surrogate``)
FILE_FORMAT = "wingbo-surrogate/1"
#: the packages whose versions a model card records
SURROGATE_PACKAGES = ("wingbo", "torch", "botorch", "gpytorch", "numpy", "scipy", "smt")


@dataclass(frozen=True)
class Prediction:
    """What ``Surrogate.predict`` returns.

    mean: ``q x k`` predicted targets; std: ``q x k`` predictive standard deviation (same units)
    where the model has one (GPs, the ensemble, Kriging), else None.
    """

    mean: Tensor
    std: Tensor | None = None

    def __post_init__(self) -> None:
        if self.mean.ndim != 2:
            raise ValueError(f"Prediction.mean must be q x k, got shape {tuple(self.mean.shape)}")
        if self.std is not None and self.std.shape != self.mean.shape:
            raise ValueError(f"Prediction.std must match mean {tuple(self.mean.shape)}, got {tuple(self.std.shape)}")


def check_config_fields(obj: Any, positive_ints: tuple[str, ...] = (), positive_floats: tuple[str, ...] = (),
                        nonneg_floats: tuple[str, ...] = ()) -> None:
    """``ConfigError`` naming the first field of ``obj`` (a config dataclass) that is not a
    positive integer / positive finite number / non-negative finite number as listed."""
    for name in positive_ints:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ConfigError(f"{type(obj).__name__}.{name} must be an integer >= 1, got {v!r}")
    for name in positive_floats + nonneg_floats:
        v = getattr(obj, name)
        ok = not isinstance(v, bool) and isinstance(v, (int, float)) and np.isfinite(v)
        ok = ok and (v > 0 if name in positive_floats else v >= 0)
        if not ok:
            what = "> 0" if name in positive_floats else ">= 0"
            raise ConfigError(f"{type(obj).__name__}.{name} must be a finite number {what}, got {v!r}")


@dataclass(frozen=True)
class SurrogateConfig:
    """Base of the per-model configs: ``seed`` (every stochastic piece draws from it) and
    ``device`` (``cpu``, ``cuda``, ``cuda:N``: where training and prediction run)."""

    seed: int = 0
    device: str = "cpu"

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ConfigError(f"{type(self).__name__}.seed must be an integer >= 0, got {self.seed!r}")
        if not isinstance(self.device, str):
            raise ConfigError(f"{type(self).__name__}.device must be a device name, got {self.device!r}")

    def to_dict(self) -> dict[str, Any]:
        """Every field as JSON values (tuples as lists)."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> "SurrogateConfig":
        """The config of ``to_dict``'s output (lists back to tuples); unknown keys -> ``ConfigError``."""
        names = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(doc) - set(names))
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown option(s) {unknown}; its options are {sorted(names)}")
        kw = {k: (tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v)
              for k, v in doc.items()}
        try:
            return cls(**kw)
        except TypeError as exc:
            raise ConfigError(f"{cls.__name__}: {exc}") from None


def data_fingerprint(X: Tensor, Y: Tensor, dY: Tensor | None = None) -> dict[str, Any]:
    """A short SHA-256 of the training data (float64 bytes of ``X``, ``Y``, ``dY``) and its shapes:
    two models with the same fingerprint were fitted on the same numbers."""
    h = hashlib.sha256()
    for t in (X, Y) + ((dY,) if dY is not None else ()):
        h.update(np.ascontiguousarray(t.detach().to("cpu", torch.float64).numpy()).tobytes())
    return {"sha256": h.hexdigest()[:16], "n": int(X.shape[0]), "d": int(X.shape[1]), "k": int(Y.shape[1]),
            "gradients": dY is not None}


_VERSIONS: dict[str, str | None] = {}


def _versions() -> dict[str, str | None]:
    """``package_versions(SURROGATE_PACKAGES)``, looked up once per process (CAND refits often)."""
    if not _VERSIONS:
        _VERSIONS.update(package_versions(SURROGATE_PACKAGES))
    return dict(_VERSIONS)


class Surrogate(ABC):
    """A fit/predict model on unit-cube inputs (see the module docstring).

    Class attributes: ``name`` (the registry name), ``config_class``, ``has_std`` (predicts a
    standard deviation), ``uses_gradients`` (fits ``dY``), ``differentiable`` (predictions
    differentiable by autograd), ``max_n`` (the largest training set it is practical for on
    a 2-core machine: the benchmark's limit; None = no limit), ``cuda`` (trains and predicts
    on a CUDA device when ``config.device`` names one; the others run on the CPU only).
    """

    name: ClassVar[str] = "surrogate"
    config_class: ClassVar[type[SurrogateConfig]] = SurrogateConfig
    has_std: ClassVar[bool] = False
    uses_gradients: ClassVar[bool] = False
    differentiable: ClassVar[bool] = True
    max_n: ClassVar[int | None] = None
    cuda: ClassVar[bool] = False

    def __init__(self, config: SurrogateConfig | None = None, **options: Any) -> None:
        if config is not None and options:
            raise ConfigError(f"{self.name}: give a config or options, not both")
        if config is None:
            try:
                config = self.config_class(**options)
            except TypeError as exc:
                allowed = sorted(f.name for f in dataclasses.fields(self.config_class))
                raise ConfigError(f"{self.name}: {exc}; its options are {allowed}") from None
        if not isinstance(config, self.config_class):
            raise ConfigError(f"{self.name}: config must be a {self.config_class.__name__}, "
                              f"got {type(config).__name__}")
        self.config = config
        self.dim: int | None = None
        self.n_outputs: int | None = None
        self.card: dict[str, Any] = {}
        self.progress = False
        #: rows of the last fit's ``X`` held out for validation (``LongTensor``), None where none
        self.validation_indices: Tensor | None = None

    # ------------------------------------------------------------------ public: validates
    @property
    def fitted(self) -> bool:
        return self.dim is not None

    @property
    def device(self) -> torch.device:
        """Where the model trains and predicts (``DeviceError`` where CUDA is not available)."""
        return resolve_device(self.config.device)

    def fit(self, X: Tensor, Y: Tensor, dY: Tensor | None = None, progress: bool = False) -> "Surrogate":
        """Fit on ``X`` (``n x d``), ``Y`` (``n x k`` or ``n``), optionally ``dY`` (``n x k x d``,
        derivatives of ``Y`` w.r.t. ``X``). Returns ``self``; fills ``self.card``. ``progress``:
        a progress bar on stderr where the model has one (the MLPs, the GP). After the fit,
        ``validation_indices`` holds the rows of ``X`` the model held out (None: it fitted them all)."""
        self.progress = bool(progress)
        self.validation_indices = None
        X, Y, dY = self._checked_data(X, Y, dY)
        device = self.device
        if device.type != "cpu" and not self.cuda:
            raise ConfigError(f"{self.name} runs on the CPU only (device {self.config.device!r} asked for); "
                              "the neural and GP surrogates run on CUDA")
        if self.uses_gradients and dY is None:
            raise DatasetError(f"{self.name}: this model is fitted on gradients; pass dY (n x k x d), e.g. from a "
                               "dataset made with `wingbo dataset --gradients`")
        t0 = time.perf_counter()
        self._fit(X, Y, dY if self.uses_gradients else None)
        seconds = time.perf_counter() - t0
        self.dim, self.n_outputs = int(X.shape[1]), int(Y.shape[1])
        self.card = {"model": self.name, "config": self.config.to_dict(),
                     "data": data_fingerprint(X, Y, dY if self.uses_gradients else None),
                     "fit_seconds": seconds, "device": str(device), "fitted": utc_now_iso(),
                     "package_versions": _versions(), "metrics": {},
                     "fit_info": self._fit_info()}
        return self

    def predict(self, X: Tensor) -> Prediction:
        """Predict at ``X`` (``q x d``) -> ``Prediction`` (``q x k``)."""
        if not self.fitted:
            raise ConfigError(f"{self.name}: predict before fit (or load_state_dict)")
        X = torch.as_tensor(X)
        if X.ndim != 2 or X.shape[1] != self.dim:
            raise ValueError(f"{self.name}: X must be q x {self.dim}, got shape {tuple(X.shape)}")
        if not X.is_floating_point():
            X = X.double()
        if not torch.isfinite(X.detach()).all():
            raise ValueError(f"{self.name}: X must be finite")
        if X.shape[0] == 0:
            z = torch.empty(0, self.n_outputs, dtype=torch.float64)
            return Prediction(z, z.clone() if self.has_std else None)
        return self._predict(X)

    def state_dict(self) -> dict[str, Any]:
        """The fitted model as a dict of tensors and JSON values (``load_state_dict`` reads it)."""
        if not self.fitted:
            raise ConfigError(f"{self.name}: state_dict of an unfitted model")
        return {"format": FILE_FORMAT, "model": self.name, "config": self.config.to_dict(), "dim": self.dim,
                "n_outputs": self.n_outputs, "card": self.card, "state": self._model_state()}

    def load_state_dict(self, state: Mapping[str, Any]) -> "Surrogate":
        """Restore a fitted model from ``state_dict()``'s output (its config replaces this one's)."""
        if state.get("model") != self.name:
            raise ConfigError(f"{self.name}: the state is of model {state.get('model')!r}")
        self.config = self.config_class.from_dict(state["config"])
        self.dim, self.n_outputs = int(state["dim"]), int(state["n_outputs"])
        self.card = dict(state.get("card") or {})
        self._load_model_state(state["state"])
        return self

    def save(self, path: str | os.PathLike, metrics: Mapping[str, Any] | None = None,
             extra: Mapping[str, Any] | None = None) -> Path:
        """Write the fitted model and its card to one file (``torch.save``; atomically).
        ``metrics`` are added to the card; ``extra`` (JSON values) is stored beside the state,
        e.g. the hover targets and problem of a ``HoverSurrogate``."""
        from wingbo._util.atomic_files import atomic_write

        state = self.state_dict()
        if metrics:
            state["card"] = {**state["card"], "metrics": {**state["card"].get("metrics", {}), **dict(metrics)}}
        state["extra"] = dict(extra or {})
        state["saved"] = utc_now_iso()
        path = Path(path)
        if not path.parent.exists():
            raise ConfigError(f"{path}: the folder {path.parent} does not exist")
        atomic_write(path, lambda tmp: torch.save(state, tmp))
        return path

    # ------------------------------------------------------------------ private: computes
    def _checked_data(self, X: Tensor, Y: Tensor, dY: Tensor | None) -> tuple[Tensor, Tensor, Tensor | None]:
        X, Y = torch.as_tensor(X), torch.as_tensor(Y)
        if Y.ndim == 1:
            Y = Y.unsqueeze(-1)
        if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0]:
            raise ValueError(f"{self.name}: need X n x d and Y n x k, got {tuple(X.shape)} and {tuple(Y.shape)}")
        if X.shape[0] < 2:
            raise DatasetError(f"{self.name}: need at least 2 training points, got {X.shape[0]}")
        if dY is not None:
            dY = torch.as_tensor(dY)
            if dY.ndim == 2 and Y.shape[1] == 1:
                dY = dY.unsqueeze(1)
            if dY.shape != (X.shape[0], Y.shape[1], X.shape[1]):
                raise ValueError(f"{self.name}: dY must be n x k x d = {(X.shape[0], Y.shape[1], X.shape[1])}, "
                                 f"got {tuple(dY.shape)}")
        for name, t in (("X", X), ("Y", Y), ("dY", dY)):
            if t is not None and not torch.isfinite(t).all():
                raise DatasetError(f"{self.name}: the training {name} holds non-finite values "
                                   "(drop failed rows first)")
        return X, Y, dY

    def _fit_info(self) -> dict[str, Any]:
        """What the fit found that belongs in the card (epochs, hyperparameters, ...)."""
        return {}

    @abstractmethod
    def _fit(self, X: Tensor, Y: Tensor, dY: Tensor | None) -> None:
        """Fit on validated ``X`` ``n x d``, ``Y`` ``n x k``, ``dY`` ``n x k x d`` or None."""

    @abstractmethod
    def _predict(self, X: Tensor) -> Prediction:
        """Predict at validated ``X`` ``q x d`` (q >= 1)."""

    @abstractmethod
    def _model_state(self) -> dict[str, Any]:
        """The fitted parameters (tensors, JSON values)."""

    @abstractmethod
    def _load_model_state(self, state: Mapping[str, Any]) -> None:
        """Restore ``_model_state()``'s output."""

    def __repr__(self) -> str:
        fitted = f"fitted on n={self.card.get('data', {}).get('n')}" if self.fitted else "not fitted"
        return f"<{type(self).__name__} {self.name!r}, {fitted}>"
