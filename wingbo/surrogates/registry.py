"""Surrogates by name: ``make_surrogate("mlp", ensemble=4)``, ``load_surrogate(path)``.

``SURROGATES`` maps each name to its ``Surrogate`` class (with its ``config_class``); the
SMT peers are listed always and raise ``DependencyError`` on use where SMT is not installed
(``unavailable_reason(name)`` says why beforehand).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

import torch

from wingbo.errors import ConfigError, DatasetError, DependencyError
from wingbo.surrogates.base import FILE_FORMAT, Surrogate, SurrogateConfig
from wingbo.surrogates.classic import KrigingSurrogate, MARSSurrogate, RBFSurrogate
from wingbo.surrogates.gp import ExactGPSurrogate, GradientGPSurrogate
from wingbo.surrogates.mixture import MixtureSurrogate
from wingbo.surrogates.neural import MLPSurrogate, SobolevMLPSurrogate
from wingbo.surrogates.smt import SMTGENNSurrogate, SMTKPLSSurrogate, SMTKRGSurrogate, smt_missing_reason

__all__ = ["SURROGATES", "make_surrogate", "surrogate_class", "load_surrogate", "read_surrogate_file",
           "unavailable_reason"]

#: every registered surrogate, by name (``--model`` of ``wingbo surrogates``)
SURROGATES: dict[str, type[Surrogate]] = {cls.name: cls for cls in (
    MLPSurrogate, SobolevMLPSurrogate, ExactGPSurrogate, GradientGPSurrogate, RBFSurrogate, KrigingSurrogate,
    MARSSurrogate, MixtureSurrogate, SMTKRGSurrogate, SMTKPLSSurrogate, SMTGENNSurrogate)}


def surrogate_class(name: str) -> type[Surrogate]:
    """The class registered as ``name`` (``ConfigError`` listing the names otherwise)."""
    try:
        return SURROGATES[name]
    except KeyError:
        raise ConfigError(f"unknown surrogate {name!r}; registered: {', '.join(SURROGATES)}") from None


def unavailable_reason(name: str) -> str | None:
    """Why model ``name`` cannot be made here (an optional package missing), or None."""
    return smt_missing_reason() if surrogate_class(name).__module__.endswith(".smt") else None


def make_surrogate(name: str, config: SurrogateConfig | Mapping[str, Any] | None = None, **options: Any) -> Surrogate:
    """An unfitted surrogate ``name`` with ``config`` (its config dataclass, or a mapping of its
    fields) or keyword options (``ConfigError`` for unknown ones; ``DependencyError`` where an
    optional package is missing)."""
    cls = surrogate_class(name)
    why = unavailable_reason(name)
    if why:
        raise DependencyError(f"surrogate {name!r}: {why}")
    if isinstance(config, Mapping):
        config = cls.config_class.from_dict(config)
    return cls(config, **options)


def read_surrogate_file(path: str | os.PathLike) -> dict[str, Any]:
    """The stored dict of a file written by ``Surrogate.save`` (``DatasetError`` if it is not one)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such surrogate file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is reported as one line
        raise DatasetError(f"{path}: not a wingbo surrogate file ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    if not isinstance(state, dict) or state.get("format") != FILE_FORMAT:
        raise DatasetError(f"{path}: not a wingbo surrogate file (format {FILE_FORMAT} expected)")
    return state


def load_surrogate(path: str | os.PathLike, device: str | None = None) -> Surrogate:
    """The fitted surrogate saved at ``path`` (``device``: where to put it, default the saved one's)."""
    state = read_surrogate_file(path)
    cls = surrogate_class(state["model"])
    if unavailable_reason(cls.name):
        raise DependencyError(f"{path}: surrogate {cls.name!r}: {unavailable_reason(cls.name)}")
    if device is not None:
        state = {**state, "config": {**state["config"], "device": device}}
    model = cls(cls.config_class.from_dict(state["config"]))
    return model.load_state_dict(state)
