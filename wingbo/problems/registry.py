"""Problems by name: ``make_problem("pressure-vessel")``, ``problem_names()``.

The names are the suite's (``wingbo.problems.suites.SUITE``): ``hover``, ``hover-10g``,
``hover-60g``, ``pressure-vessel``, ``welded-beam``, ``tension-compression-string``,
``speed-reducer``, ``ackley-10d``, ``levy-10d``, ``michalewicz-5d``, ``styblinski-tang-8d``.
``wingbo benchmark --problems hover,welded-beam`` takes the same names.

    >>> from wingbo.problems.registry import make_problem, reference_optimum
    >>> problem = make_problem("welded-beam")              # a BoTorchProblem, 4 variables, 6 constraints
    >>> reference_optimum("welded-beam").value             # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any, Sequence

from wingbo.errors import ConfigError
from wingbo.problems.base import Problem
from wingbo.problems.suites import SUITE, ReferenceOptimum, SuiteProblem, reference_optimum

__all__ = ["problem_names", "make_problem", "suite_problem", "parse_problem_list", "reference_optimum",
           "ReferenceOptimum"]


def problem_names() -> tuple[str, ...]:
    """Every registered problem name, in the suite's order."""
    return tuple(SUITE)


def suite_problem(name: str) -> SuiteProblem:
    """The suite entry of ``name`` (``ConfigError`` naming the known problems otherwise)."""
    if name not in SUITE:
        raise ConfigError(f"unknown problem {name!r}; choose from {', '.join(SUITE)}")
    return SUITE[name]


def make_problem(name: str, **hover_fields: Any) -> Problem:
    """The problem registered as ``name``.

    hover_fields: for the hover problems only, ``HoverSpec`` fields that replace the entry's
    (e.g. ``n_span=4, n_time=8`` for a coarse, fast model); a regret against the stored
    reference optimum then no longer applies exactly.
    """
    entry = suite_problem(name)
    if not hover_fields:
        return entry.build()
    if entry.hover_spec is None:
        raise ConfigError(f"problem {name!r} takes no settings (got {sorted(hover_fields)}); only the hover "
                          "problems take HoverSpec fields")
    from wingbo.problems.hover_spec import HoverSpec

    return HoverSpec.from_dict({**entry.hover_spec, **hover_fields}, source=f"problem {name}").build()


def parse_problem_list(text: str | Sequence[str]) -> tuple[str, ...]:
    """``"hover,welded-beam"`` (or a list) -> the validated names, in the given order, no repeats."""
    names = [s.strip() for s in (text.split(",") if isinstance(text, str) else text)]
    names = [s for s in names if s]
    if not names:
        raise ConfigError("no problem named; choose from " + ", ".join(SUITE))
    for n in names:
        suite_problem(n)
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"problem(s) named twice: {', '.join(dup)}")
    return tuple(names)
