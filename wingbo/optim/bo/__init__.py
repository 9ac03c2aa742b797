"""Constrained Bayesian optimisation on BoTorch: a small core (``config``, ``model``, ``acquisition``,
``trust_region``, ``proposal``), ``strategies``, the ``optimizer`` that composes them, ``presets``."""

from wingbo.optim.bo.config import BOConfig
from wingbo.optim.bo.optimizer import BayesianOptimizer
from wingbo.optim.bo.presets import GradientBayesianOptimizer

__all__ = ["BOConfig", "BayesianOptimizer", "GradientBayesianOptimizer"]
