"""Surrogate models of the paper's baseline optimiser (the 2012 Surrogate Model Toolbox):
cubic RBF, DACE-style Kriging, additive MARS and their Dempster-Shafer mixtures."""

from wingbo.surrogates.kriging import KrigingModel, fit_kriging, predict_kriging
from wingbo.surrogates.mars import AdditiveMARS
from wingbo.surrogates.mixture import MIXTURES, MixtureSurrogate, cv_folds, cv_predictions, ds_weights, error_measures
from wingbo.surrogates.rbf import CubicRBF, fit_cubic_rbf, predict_cubic_rbf

__all__ = ["AdditiveMARS", "CubicRBF", "KrigingModel", "MIXTURES", "MixtureSurrogate", "cv_folds",
           "cv_predictions", "ds_weights", "error_measures", "fit_cubic_rbf", "fit_kriging",
           "predict_cubic_rbf", "predict_kriging"]
