"""Problems by name: ``make_problem("pressure-vessel")``, ``problem_names()``.

The names are the suite's (``wingbo.problems.suites.SUITE``): ``hover``, ``hover-10g``,
``hover-60g``, ``pressure-vessel``, ``welded-beam``, ``tension-compression-string``,
``speed-reducer``, ``ackley-10d``, ``levy-10d``, ``michalewicz-5d``, ``styblinski-tang-8d``; and the
multi-objective hover problem ``hover-mo`` (P* and the tip radius, ``wingbo.problems.suites.HOVER_MO``);
and the multi-objective suite's (``wingbo.problems.mo_suites.MO_SUITE``): ``constrained-branin-currin``,
``disc-brake``, ``welded-beam-mo``, ``osy``, ``vehicle-safety``.
``wingbo benchmark --problems hover,welded-beam`` takes the same names.

    >>> from wingbo.problems.registry import make_problem, reference_optimum
    >>> problem = make_problem("welded-beam")              # a BoTorchProblem, 4 variables, 6 constraints
    >>> reference_optimum("welded-beam").value             # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any, Sequence

from wingbo.errors import ConfigError
from wingbo.problems.base import Problem
from wingbo.problems.mo_suites import MO_SUITE
from wingbo.problems.suites import HOVER_MO, SUITE, ReferenceOptimum, SuiteProblem
from wingbo.problems.suites import reference_optimum as _reference_optimum

__all__ = ["problem_names", "make_problem", "suite_problem", "parse_problem_list", "reference_optimum",
           "ReferenceOptimum"]


def _entries() -> dict[str, SuiteProblem]:
    return {**SUITE, **HOVER_MO, **MO_SUITE}


def problem_names() -> tuple[str, ...]:
    """Every registered problem name, in the suite's order (the multi-objective ones last: hover-mo, then the
    multi-objective suite)."""
    return tuple(_entries())


def suite_problem(name: str) -> SuiteProblem:
    """The suite entry of ``name`` (``ConfigError`` naming the known problems otherwise)."""
    entries = _entries()
    if name not in entries:
        raise ConfigError(f"unknown problem {name!r}; choose from {', '.join(entries)}")
    return entries[name]


def reference_optimum(name: str) -> ReferenceOptimum | None:
    """The single-objective reference optimum of ``name`` (None for a multi-objective problem, whose
    reference is its ``max_hypervolume``, or where the file is missing)."""
    if name in HOVER_MO or name in MO_SUITE:
        return None
    return _reference_optimum(name)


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
        raise ConfigError("no problem named; choose from " + ", ".join(_entries()))
    for n in names:
        suite_problem(n)
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"problem(s) named twice: {', '.join(dup)}")
    return tuple(names)
