"""Constrained Bayesian optimisation on BoTorch/GPyTorch, split by role as BoTorch is.

``config`` (``BOConfig``), ``model`` (the GP: data transforms, fit, hyperparameters),
``acquisition`` (the BoTorch glue: constraint sign, acquisition functions, their
optimisation), ``trust_region`` (``TrustRegion``), ``polish`` (bo-grad's SLSQP chains) and
``optimizer`` (``BayesianOptimizer``, ``GradientBayesianOptimizer``: the pieces composed).
"""

from wingbo.optim.bo.config import BOConfig
from wingbo.optim.bo.optimizer import BayesianOptimizer, GradientBayesianOptimizer

__all__ = ["BOConfig", "BayesianOptimizer", "GradientBayesianOptimizer"]
