"""Optimisers behind one ask/tell interface (BoTorch and GPyTorch are imported only here)."""

from wingbo.optim.base import ObservedData, Optimizer

__all__ = ["ObservedData", "Optimizer"]
