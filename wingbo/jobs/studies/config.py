"""Pieces of the studies' configs: the problem table, the masses, TOML loading, key checks."""

from __future__ import annotations

import math
import os
from dataclasses import fields
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from wingbo._util.toml import read_config_file
from wingbo.errors import ConfigError
from wingbo.jobs.grid.config import config_error
from wingbo.problems.hover_spec import HoverSpec

__all__ = ["default_masses", "mass_label", "check_masses", "problem_spec", "check_problem", "config_from_doc",
           "load_study_config", "positive_int", "fraction"]


def default_masses(n: int = 18, lo: float = 2.0, hi: float = 100.0, extra: Sequence[float] = (10.0, 60.0)
                   ) -> tuple[float, ...]:
    """``n`` log-spaced body masses [g] from ``lo`` to ``hi`` (rounded to 4 significant digits) and
    the masses ``extra`` (the suite's hover-10g and hover-60g, whose stored optima check the
    sweep), sorted: 20 masses by default."""
    grid = [float(f"{m:.4g}") for m in np.geomspace(lo, hi, n)]
    return tuple(sorted(set(grid) | {float(m) for m in extra}))


def mass_label(mass_g: float, suffix: str = "") -> str:
    """The label of a mass point: ``m010.000g`` (+ ``-suffix``), sortable and a valid run name."""
    return f"m{mass_g:07.3f}g" + (f"-{suffix}" if suffix else "")


def check_masses(masses: Any) -> tuple[float, ...]:
    vals = tuple(masses)
    if not vals:
        raise ValueError("masses_g must name at least one mass")
    for m in vals:
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not math.isfinite(m) or m <= 0:
            raise ValueError(f"masses_g must be positive numbers [g], got {m!r}")
    out = tuple(sorted({float(m) for m in vals}))
    labels = [mass_label(m) for m in out]
    if len(set(labels)) != len(labels):
        raise ValueError("masses_g: two masses agree to 0.001 g")
    return out


def check_problem(problem: Any, *, no_mass: bool = False) -> dict[str, Any]:
    """A ``[problem]`` table of ``HoverSpec`` fields, validated (``mass_g`` refused when the study
    sets the mass itself)."""
    if not isinstance(problem, Mapping):
        raise ValueError(f"problem must be a table of HoverSpec fields, got {problem!r}")
    doc = dict(problem)
    if no_mass and "mass_g" in doc:
        raise ValueError("problem: mass_g is set by the study (masses_g), not in [problem]")
    if "bounds" in doc:
        doc["bounds"] = [list(b) for b in doc["bounds"]]
    HoverSpec.from_dict({**doc, "mass_g": doc.get("mass_g", 30.0)}, source="problem")
    return doc


def problem_spec(problem: Mapping[str, Any], **overrides: Any) -> HoverSpec:
    """The ``HoverSpec`` of a ``[problem]`` table with ``overrides`` (e.g. ``mass_g``)."""
    return HoverSpec.from_dict({**problem, **overrides}, source="problem")


def positive_int(name: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise ValueError(f"{name} must be a positive integer, got {v!r}")
    return int(v)


def fraction(name: str, v: Any, lo: float = 0.0, hi: float = 1.0) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo < v < hi):
        raise ValueError(f"{name} must be a number in ({lo:g}, {hi:g}), got {v!r}")
    return float(v)


def config_from_doc(cls: type, doc: Mapping[str, Any], source: str) -> Any:
    """``cls(**doc)`` for a study config dataclass: unknown keys refused; lists as tuples;
    ``ConfigError`` naming ``source``."""
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{source}: must be a table")
    allowed = [f.name for f in fields(cls)]
    kw = {k: v for k, v in doc.items() if k != "study"}
    unknown = sorted(set(kw) - set(allowed))
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {unknown}; allowed: {allowed}")
    if doc.get("study", cls.study) != cls.study:
        raise ConfigError(f"{source}: a {doc['study']!r} config, not a {cls.study!r} one")
    kw = {k: tuple(v) if isinstance(v, list) and k != "problem" else v for k, v in kw.items()}
    try:
        return cls(**kw)
    except (ValueError, TypeError) as exc:  # ConfigError included
        raise config_error(exc, source) from None


def load_study_config(cls: type, path: str | os.PathLike) -> Any:
    """A study config from a TOML file (``read_config_file``: one line for a missing, unreadable,
    non-TOML or empty file)."""
    return config_from_doc(cls, read_config_file(path), str(Path(path)))
