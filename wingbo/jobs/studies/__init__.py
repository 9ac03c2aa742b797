"""Design studies (``wingbo study NAME``): ``mass-sweep`` (the optimum against body mass, a
power law), ``twist`` (what twist saves), ``sensitivity`` (Sobol, gradient and one-at-a-time
sensitivities) and ``robustness`` (the optimum under tolerances, a chance-constrained optimum).

Each is a resumable grid of points on ``wingbo.jobs.grid`` (``base``) ending in a markdown
report and figures. See ``docs/studies.md``.

    >>> from wingbo.jobs.studies import MassSweepConfig, run_study
    >>> result = run_study(MassSweepConfig(masses_g=(5, 20), budget=30), "data/runs/sweep")  # doctest: +SKIP
"""

from wingbo.jobs.studies.base import StudyResult, run_study, study_report
from wingbo.jobs.studies.registry import STUDIES, study_names
from wingbo.jobs.studies.robustness import RobustnessConfig
from wingbo.jobs.studies.sensitivity import SensitivityConfig
from wingbo.jobs.studies.stats import fit_power_law, wilson_interval
from wingbo.jobs.studies.sweep import MassSweepConfig, TwistConfig

__all__ = ["StudyResult", "run_study", "study_report", "STUDIES", "study_names", "RobustnessConfig",
           "SensitivityConfig", "fit_power_law", "wilson_interval", "MassSweepConfig", "TwistConfig"]
