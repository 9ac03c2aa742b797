"""Configuration of an optimiser comparison: methods, seeds, budget, problem (TOML).

See ``wingbo.jobs.compare.running`` for running one and ``docs/compare.md`` for the file format.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from wingbo.errors import ConfigError
from wingbo.jobs.grid.config import LABEL_PATTERN as _LABEL
from wingbo.jobs.grid.config import (TOML_NULL, MethodSpec, check_run_grid, config_error, methods_from_doc,
                                     options_from_doc, run_dir_for, seeds_from_doc)
from wingbo.problems.hover_spec import HoverSpec

__all__ = ["MethodSpec", "seeds_from_doc", "CompareConfig", "config_from_dict", "load_config",
           "check_methods", "check_run_grid", "config_error", "methods_from_doc", "options_from_doc", "run_dir_for", "TOML_NULL"]


# ============================================================================ config
@dataclass(frozen=True)
class CompareConfig:
    """A comparison: every method of ``methods`` with every seed of ``seeds``, ``budget``
    evaluations each (initial design included), ``batch_size`` points per ask.

    reference: the best known objective for regret: ``"auto"`` (``wingbo/data/reference_optimum.json``
    when the problem is the default one), a number [W/g], a path to such a JSON file, or
    ``"none"``. name: a label for the report.
    """

    methods: tuple[MethodSpec, ...] = (
        MethodSpec("bo"), MethodSpec("bo-grad"), MethodSpec("cand"), MethodSpec("sobol"), MethodSpec("random"))
    seeds: tuple[int, ...] = (0, 1, 2)
    budget: int = 50
    batch_size: int = 1
    problem: HoverSpec = field(default_factory=HoverSpec)
    reference: Any = "auto"
    name: str = "default"

    def __post_init__(self) -> None:
        check_run_grid(self, "comparison")
        if isinstance(self.problem, Mapping):
            object.__setattr__(self, "problem", HoverSpec.from_dict(self.problem))
        ref = self.reference
        if not (ref is None or isinstance(ref, str) or (isinstance(ref, (int, float)) and not isinstance(ref, bool)
                                                         and math.isfinite(ref))):
            raise ValueError(f"reference must be 'auto', 'none', a number or a path, got {ref!r}")
        if not isinstance(self.name, str) or not _LABEL.match(self.name):
            raise ValueError(f"name {self.name!r}: use letters, digits and _.+-")

    @property
    def runs(self) -> list[tuple[MethodSpec, int]]:
        """Every (method, seed) pair, in config order (methods outer, seeds inner)."""
        return [(m, s) for m in self.methods for s in self.seeds]

    def method(self, label: str) -> MethodSpec:
        for m in self.methods:
            if m.label == label:
                return m
        raise KeyError(f"no method labelled {label!r} in the comparison")

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "budget": self.budget, "batch_size": self.batch_size, "seeds": list(self.seeds),
                "reference": self.reference, "problem": self.problem.identity(),
                "methods": [m.to_dict() for m in self.methods]}


_TOP_KEYS = {"name", "budget", "batch_size", "seeds", "n_seeds", "reference", "problem", "methods"}


def config_from_dict(doc: Mapping[str, Any], source: str = "config") -> CompareConfig:
    """A ``CompareConfig`` from the TOML/JSON structure (see ``docs/compare.md``).

    ``methods`` is a list of tables ``{name|label, method?, options?}`` or of strings;
    ``seeds`` a list, or ``n_seeds = N`` for ``0 .. N-1``. Unknown keys are refused.
    """
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {unknown}; allowed: {sorted(_TOP_KEYS)}")
    kw: dict[str, Any] = {k: doc[k] for k in ("name", "budget", "batch_size", "reference") if k in doc}
    if "seeds" in doc or "n_seeds" in doc:
        kw["seeds"] = seeds_from_doc(doc, source)
    try:
        if "problem" in doc:
            p = doc["problem"]
            if not isinstance(p, Mapping):
                raise ConfigError(f"{source}: [problem] must be a table")
            kw["problem"] = HoverSpec.from_dict(p)
        if "methods" in doc:
            kw["methods"] = methods_from_doc(doc["methods"], source)
        return CompareConfig(**kw)
    except (ValueError, TypeError) as exc:  # ConfigError included: it is a ValueError
        raise config_error(exc, source) from None


def load_config(path: str | os.PathLike) -> CompareConfig:
    """Read a comparison config from a TOML file (``tomllib``)."""
    from wingbo._util.toml import read_config_file

    p = Path(path)
    return config_from_dict(read_config_file(p), source=str(p))


def check_methods(config: CompareConfig) -> None:
    """Build every method once (seed 0) so that an unknown method or option fails before any run."""
    from wingbo.optim.registry import MethodUnavailableError, OptionError, UnknownMethodError, make_optimizer

    problem = config.problem.build()
    for m in config.methods:
        try:
            make_optimizer(m.method, problem, seed=config.seeds[0], **m.options)
        except (UnknownMethodError, MethodUnavailableError, OptionError) as exc:
            # the registry's OptionError already starts with "method '<name>': "; say it once, by label
            raise ConfigError(f"method {m.label!r}: {str(exc).removeprefix(f'method {m.method!r}: ')}") from None
        except (TypeError, ValueError, RuntimeError) as exc:
            raise ConfigError(f"method {m.label!r} ({m.method}): {exc}") from None
