"""The surrogate-based design's reference value (``wingbo.jobs.surrogate_benchmark.design``)."""

from __future__ import annotations

import json
from pathlib import Path

import wingbo
from wingbo.jobs.surrogate_benchmark.design import reference_p_star


def test_the_reference_is_the_stored_constrained_optimum():
    stored = json.loads((Path(wingbo.__file__).parent / "data" / "reference_optimum.json").read_text())
    assert reference_p_star() == float(stored["p_star_ref"]) and 0 < reference_p_star() < 1
