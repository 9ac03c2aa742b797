"""Configuration of a benchmark: problems x methods x seeds x budget (TOML).

    name = "default"
    problems = ["hover", "welded-beam", "tension-compression-string"]   # wingbo.problems.registry names
    methods = ["bo", "optuna-tpe", {name = "cma-small", method = "cma", options = {popsize = 6}}]
    seeds = [0, 1]                    # or n_seeds = 2
    budget = 50                       # evaluations per run, initial design included
    batch_size = 1
    checkpoints = [25, 50, 100, 200]  # the regret table's columns (those within the budget)
    tolerances = [0.01, 0.001]        # data profile and "evaluations to" thresholds (normalised regret)
    [hover]                           # optional HoverSpec fields for the hover problems (e.g. a coarse
    n_span = 4                        # model for a smoke run; the stored reference optima are for the
    n_time = 8                        # default resolution, which the report then says)

Methods are ``wingbo.jobs.compare.MethodSpec`` entries, as in a comparison. See
``docs/benchmark.md``.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from wingbo.errors import ConfigError
from wingbo.jobs.grid.config import MethodSpec, check_run_grid, config_error, methods_from_doc, seeds_from_doc

__all__ = ["BenchmarkConfig", "DEFAULT_PROBLEMS", "DEFAULT_METHODS", "benchmark_config_from_dict",
           "load_benchmark_config", "check_benchmark", "run_key", "split_key"]

_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
#: the default suite (``wingbo benchmark`` with no arguments): small enough for 15 minutes on 2 cores
DEFAULT_PROBLEMS = ("hover", "welded-beam", "tension-compression-string")
DEFAULT_METHODS = ("bo", "optuna-tpe", "cma", "cobyqa", "de", "egobox", "random")


def run_key(problem: str, label: str) -> str:
    """The label of a run in the job machinery: ``<problem>/<method label>`` (its run directory is
    ``OUT/runs/<problem>/<label>-seed<k>``)."""
    return f"{problem}/{label}"


def split_key(key: str) -> tuple[str, str]:
    problem, _, label = key.partition("/")
    return problem, label


@dataclass(frozen=True)
class BenchmarkConfig:
    """A benchmark: every method with every seed on every problem (see the module docstring)."""

    problems: tuple[str, ...] = DEFAULT_PROBLEMS
    methods: tuple[MethodSpec, ...] = tuple(MethodSpec(m) for m in DEFAULT_METHODS)
    seeds: tuple[int, ...] = (0, 1)
    budget: int = 50
    batch_size: int = 1
    checkpoints: tuple[int, ...] = (25, 50, 100, 200)
    tolerances: tuple[float, ...] = (1e-2, 1e-3)
    hover: Mapping[str, Any] = field(default_factory=dict)
    name: str = "default"

    def __post_init__(self) -> None:
        from wingbo.problems.registry import parse_problem_list

        object.__setattr__(self, "problems", parse_problem_list(list(self.problems)))
        check_run_grid(self, "benchmark")
        cps = tuple(self.checkpoints)
        if not cps or any(isinstance(c, bool) or not isinstance(c, int) or c < 1 for c in cps):
            raise ValueError(f"checkpoints must be positive integers, got {list(cps)}")
        object.__setattr__(self, "checkpoints", tuple(sorted(set(cps))))
        tols = tuple(self.tolerances)
        if not tols or any(isinstance(t, bool) or not isinstance(t, (int, float)) or not (0 < t < 1)
                           or not math.isfinite(t) for t in tols):
            raise ValueError(f"tolerances must be numbers in (0, 1), got {list(tols)}")
        object.__setattr__(self, "tolerances", tuple(sorted({float(t) for t in tols}, reverse=True)))
        if not isinstance(self.hover, Mapping):
            raise ValueError(f"[hover] must be a table of HoverSpec fields, got {self.hover!r}")
        object.__setattr__(self, "hover", dict(self.hover))
        if self.hover:
            from wingbo.problems.hover_spec import HoverSpec

            HoverSpec.from_dict(self.hover, source="hover")  # its own one-line errors
        if not isinstance(self.name, str) or not _LABEL.match(self.name):
            raise ValueError(f"name {self.name!r}: use letters, digits and _.+-")

    # ------------------------------------------------------------------ the runs
    @property
    def runs(self) -> list[tuple[str, MethodSpec, int]]:
        """Every (problem, method, seed), problems outer, then methods, seeds inner."""
        return [(p, m, s) for p in self.problems for m in self.methods for s in self.seeds]

    @property
    def keys(self) -> list[tuple[str, int]]:
        """Every run as ``(run_key(problem, label), seed)``, in ``runs`` order."""
        return [(run_key(p, m.label), s) for p, m, s in self.runs]

    def method(self, label: str) -> MethodSpec:
        for m in self.methods:
            if m.label == label:
                return m
        raise KeyError(f"no method labelled {label!r} in the benchmark")

    @property
    def table_checkpoints(self) -> tuple[int, ...]:
        """The checkpoints within the budget (the budget itself when none is)."""
        cps = tuple(c for c in self.checkpoints if c <= self.budget)
        return cps or (self.budget,)

    def problem_args(self, problem: str) -> dict[str, Any]:
        """The ``make_problem`` keywords of ``problem`` (the ``[hover]`` table for hover problems)."""
        from wingbo.problems.registry import suite_problem

        return dict(self.hover) if suite_problem(problem).hover_spec is not None else {}

    def build_problem(self, problem: str):
        from wingbo.problems.registry import make_problem

        return make_problem(problem, **self.problem_args(problem))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "problems": list(self.problems), "budget": self.budget,
                "batch_size": self.batch_size, "seeds": list(self.seeds), "checkpoints": list(self.checkpoints),
                "tolerances": list(self.tolerances), "hover": dict(self.hover),
                "methods": [m.to_dict() for m in self.methods]}


_TOP_KEYS = {"name", "problems", "methods", "seeds", "n_seeds", "budget", "batch_size", "checkpoints", "tolerances",
             "hover"}


def benchmark_config_from_dict(doc: Mapping[str, Any], source: str = "config") -> BenchmarkConfig:
    """A ``BenchmarkConfig`` from the TOML/JSON structure; unknown keys are refused. Errors are
    ``ConfigError`` with one line naming ``source``."""
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{source}: must be a table")
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {unknown}; allowed: {sorted(_TOP_KEYS)}")
    kw: dict[str, Any] = {k: doc[k] for k in ("name", "budget", "batch_size", "hover") if k in doc}
    for k in ("checkpoints", "tolerances", "problems"):
        if k in doc:
            v = doc[k]
            if isinstance(v, str) and k == "problems":
                v = [s for s in v.split(",")]
            if not isinstance(v, list):
                raise ConfigError(f"{source}: {k} must be a list, got {v!r}")
            kw[k] = tuple(v)
    if "seeds" in doc or "n_seeds" in doc:
        kw["seeds"] = seeds_from_doc(doc, source)
    try:
        if "methods" in doc:
            kw["methods"] = methods_from_doc(doc["methods"], source)
        return BenchmarkConfig(**kw)
    except (ValueError, TypeError) as exc:  # ConfigError included: it is a ValueError
        raise config_error(exc, source) from None


def load_benchmark_config(path: str | os.PathLike) -> BenchmarkConfig:
    """Read a benchmark config from a TOML file."""
    from wingbo._util.toml import read_config_file

    p = Path(path)
    return benchmark_config_from_dict(read_config_file(p), source=str(p))


def check_benchmark(config: BenchmarkConfig) -> None:
    """Build every problem and every method on it once (seed 0), so that a missing package, an
    unknown method or a bad option fails before any run starts (``ConfigError``, one line)."""
    from wingbo.errors import MethodUnavailableError, OptionError, UnknownMethodError
    from wingbo.optim.registry import make_optimizer

    for problem_name in config.problems:
        problem = config.build_problem(problem_name)
        for m in config.methods:
            try:
                make_optimizer(m.method, problem, seed=config.seeds[0], **m.options)
            except (UnknownMethodError, MethodUnavailableError, OptionError) as exc:
                raise ConfigError(f"method {m.label!r}: {str(exc).removeprefix(f'method {m.method!r}: ')}") \
                    from None
            except (TypeError, ValueError, RuntimeError) as exc:
                raise ConfigError(f"method {m.label!r} ({m.method}) on {problem_name}: {exc}") from None
