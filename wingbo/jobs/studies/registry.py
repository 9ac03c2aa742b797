"""The design studies by name (``wingbo study NAME``)."""

from __future__ import annotations

from wingbo.jobs.studies.base import Study
from wingbo.jobs.studies.robustness import RobustnessStudy
from wingbo.jobs.studies.sensitivity import SensitivityStudy
from wingbo.jobs.studies.sweep import MassSweepStudy, TwistStudy

__all__ = ["STUDIES", "study_names"]

STUDIES: dict[str, Study] = {s.name: s for s in (MassSweepStudy(), TwistStudy(), SensitivityStudy(),
                                                  RobustnessStudy())}


def study_names() -> tuple[str, ...]:
    return tuple(STUDIES)
