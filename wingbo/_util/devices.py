"""Torch devices by name, with one clear error where a device is not usable here."""

from __future__ import annotations

import torch

from wingbo.errors import DeviceError

__all__ = ["resolve_device", "dtype_of"]


def resolve_device(name: str | torch.device) -> torch.device:
    """``torch.device(name)`` for ``cpu``, ``cuda`` or ``cuda:N``; ``DeviceError`` where CUDA
    (or that device index) is not available, or for any other device type."""
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise DeviceError(f"device {name} is not a torch device (use cpu, cuda or cuda:N)") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise DeviceError(f"device {name}: CUDA is not available on this machine "
                              "(torch.cuda.is_available() is False; install a CUDA build of torch, or use cpu)")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise DeviceError(f"device {name}: only {torch.cuda.device_count()} CUDA device(s) present")
    elif device.type != "cpu":
        raise DeviceError(f"device {name}: only cpu and cuda are supported")
    return device


def dtype_of(name: str) -> torch.dtype:
    """``"float64"`` / ``"float32"`` -> the torch dtype."""
    return {"float64": torch.float64, "float32": torch.float32}[name]
