"""Constrained Bayesian optimisation on BoTorch/GPyTorch: a small core and strategies that compose.

``config`` (``BOConfig``: the core's options), ``model`` (the GPs), ``acquisition`` (the BoTorch
glue: constraint sign, acquisition functions, their optimisation; declared step variables via
``discrete``), ``trust_region``, ``proposal`` (one BO ask), ``strategies`` (one module per
mechanism beyond the core), ``optimizer`` (``BayesianOptimizer``: core + strategies, ask/tell/state)
and ``presets`` (``bo``, ``bo-grad``: the registry's names).
"""

from wingbo.optim.bo.config import BOConfig
from wingbo.optim.bo.optimizer import BayesianOptimizer
from wingbo.optim.bo.presets import GradientBayesianOptimizer

__all__ = ["BOConfig", "BayesianOptimizer", "GradientBayesianOptimizer"]
