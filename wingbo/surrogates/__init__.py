"""Surrogate models behind one interface (``Surrogate``: fit / predict / state / save-load),
a registry by name, hover-problem surrogates, dataset loading, and the surrogate problem.

* ``base``: ``Surrogate``, ``SurrogateConfig``, ``Prediction``.
* ``gp``: exact GP (BoTorch ``SingleTaskGP``), GP with derivative observations (GPyTorch).
* ``classic``, ``rbf``, ``kriging``, ``mars``, ``mixture``: the CAND baseline's models (the 2012
  Surrogate Model Toolbox: cubic RBF, DACE Kriging, additive MARS, Dempster-Shafer mixtures).
* ``neural``: MLP deep ensemble, gradient-enhanced (Sobolev) MLP.
* ``smt``: the SMT peers (KRG, KPLS, GENN; optional extra ``wingbo[smt]``).
* ``registry``: ``make_surrogate(name, ...)``, ``load_surrogate(path)``, ``SURROGATES``.
* ``hover``: ``HoverSurrogate`` (lift and power learned, P* and slacks derived), ``HoverTargets``.
* ``data``: dataset folders -> tensors, seeded splits, streaming over parts.
* ``problem``: ``SurrogateProblem`` (any optimiser on a trained surrogate, through the runner).
"""

from wingbo.surrogates.base import Prediction, Surrogate, SurrogateConfig
from wingbo.surrogates.hover import HoverSurrogate, HoverTargets
from wingbo.surrogates.kriging import KrigingModel, fit_kriging, predict_kriging
from wingbo.surrogates.mars import AdditiveMARS
from wingbo.surrogates.mixture import (MIXTURES, MixtureConfig, MixtureSurrogate, cv_folds, cv_predictions,
                                       ds_weights, error_measures)
from wingbo.surrogates.rbf import CubicRBF, fit_cubic_rbf, predict_cubic_rbf
from wingbo.surrogates.registry import SURROGATES, load_surrogate, make_surrogate, unavailable_reason

__all__ = ["AdditiveMARS", "CubicRBF", "HoverSurrogate", "HoverTargets", "KrigingModel", "MIXTURES", "MixtureConfig",
           "MixtureSurrogate", "Prediction", "SURROGATES", "Surrogate", "SurrogateConfig", "cv_folds",
           "cv_predictions", "ds_weights", "error_measures", "fit_cubic_rbf", "fit_kriging", "load_surrogate",
           "make_surrogate", "predict_cubic_rbf", "predict_kriging", "unavailable_reason"]
