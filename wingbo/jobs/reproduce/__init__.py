"""Reproduce the paper's results: ``config`` (resolutions, the paper's values), ``search`` (the
best design), ``compute`` (sensitivity, maps, tables), ``report`` (Markdown), ``job`` (``reproduce``)."""

from wingbo.jobs.reproduce.compute import rotation_fraction
from wingbo.jobs.reproduce.config import (FIGURES, QUICK_RESOLUTION, REPORT_RESOLUTION, load_paper_values,
                                          load_reference_optimum)
from wingbo.jobs.reproduce.job import ReproductionResult, reproduce
from wingbo.jobs.reproduce.search import BestDesign, search_best_design

__all__ = ["rotation_fraction", "FIGURES", "QUICK_RESOLUTION", "REPORT_RESOLUTION", "load_paper_values",
           "load_reference_optimum", "ReproductionResult", "reproduce", "BestDesign", "search_best_design"]
