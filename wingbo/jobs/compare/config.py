"""Configuration of an optimiser comparison: methods, seeds, budget, problem (TOML).

See ``wingbo.jobs.compare.running`` for running one and ``docs/compare.md`` for the file format.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from wingbo.errors import ConfigError
from wingbo.problems.hover_spec import HoverSpec

__all__ = ["MethodSpec", "seeds_from_doc", "CompareConfig", "config_from_dict", "load_config",
           "check_methods", "check_run_grid", "config_error", "methods_from_doc", "options_from_doc", "run_dir_for", "TOML_NULL"]

_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


# ============================================================================ config
@dataclass(frozen=True)
class MethodSpec:
    """One compared method.

    label: the name in tables, figures and run directories (``<label>-seed<k>``; letters,
    digits, ``_.+-``); method: the registered optimiser (``wingbo.optim.registry.METHODS``;
    default: the label); options: keywords of its ``from_problem`` (JSON values).
    """

    label: str
    method: str = ""
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.label, str) or not _LABEL.match(self.label):
            raise ValueError(f"method label {self.label!r}: use letters, digits and _.+- (it names run directories)")
        if not self.method:
            object.__setattr__(self, "method", self.label)
        if not isinstance(self.options, Mapping):
            raise ValueError(f"method {self.label!r}: options must be a table, got {type(self.options).__name__}")
        try:
            opts = json.loads(json.dumps(dict(self.options)))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"method {self.label!r}: options must be JSON values ({exc})") from None
        object.__setattr__(self, "options", opts)

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "method": self.method, "options": dict(self.options)}


#: TOML has no null: a method option given as this string in a config means None (an option's "off",
#: e.g. ``objective_tail = "null"``); no option takes the word itself as a value
TOML_NULL = "null"


def options_from_doc(options: Mapping[str, Any]) -> dict[str, Any]:
    """A method's ``options`` table of a config, with ``TOML_NULL`` values as None."""
    return {k: (None if isinstance(v, str) and v == TOML_NULL else v) for k, v in options.items()}


def methods_from_doc(items: Any, source: str) -> tuple[MethodSpec, ...]:
    """The ``methods`` entry of a TOML/JSON config (names, or tables with ``name`` (or ``label``),
    ``method``, ``options``; an option ``"null"`` is None, ``TOML_NULL``) as ``MethodSpec``s;
    ``ConfigError`` naming ``source`` and the entry."""
    if not isinstance(items, list):
        raise ConfigError(f"{source}: methods must be a list of names or tables")
    methods = []
    for i, m in enumerate(items):
        if isinstance(m, str):
            methods.append(MethodSpec(m))
            continue
        if not isinstance(m, Mapping):
            raise ConfigError(f"{source}: methods[{i}] must be a table or a name, got {m!r}")
        bad = sorted(set(m) - {"name", "label", "method", "options"})
        if bad:
            raise ConfigError(f"{source}: methods[{i}]: unknown key(s) {bad}; allowed: name (or label), "
                              "method, options")
        label = m.get("label", m.get("name"))
        if label is None:
            raise ConfigError(f"{source}: methods[{i}] needs a name")
        options = m.get("options", {})
        if not isinstance(options, Mapping):
            raise ConfigError(f"{source}: methods[{i}]: options must be a table, got {options!r}")
        methods.append(MethodSpec(label, m.get("method", ""), options_from_doc(options)))
    return tuple(methods)


def config_error(exc: Exception, source: str) -> ConfigError:
    """``exc`` (a ValueError or TypeError from building a config) as a ``ConfigError`` that names
    ``source`` once: the ``ConfigError``s of this module's parsers name it already."""
    msg = str(exc)
    return ConfigError(msg if isinstance(exc, ConfigError) and msg.startswith(f"{source}: ") else f"{source}: {msg}")


def seeds_from_doc(doc: Mapping[str, Any], source: str) -> tuple[Any, ...]:
    """A config's seeds: its ``seeds`` list, or ``0 .. N-1`` for ``n_seeds = N`` (not both; the
    values themselves are checked by the config class)."""
    if "seeds" in doc and "n_seeds" in doc:
        raise ConfigError(f"{source}: give seeds or n_seeds, not both")
    if "n_seeds" in doc:
        n = doc["n_seeds"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError(f"{source}: n_seeds must be a positive integer, got {n!r}")
        return tuple(range(n))
    if not isinstance(doc["seeds"], list):
        raise ConfigError(f"{source}: seeds must be a list of integers, got {doc['seeds']!r}")
    return tuple(doc["seeds"])


def check_run_grid(config: Any, what: str) -> None:
    """Validate and normalise the fields a comparison and a benchmark share (``methods`` into
    ``MethodSpec`` tuples with unique labels, ``seeds`` distinct integers >= 0, ``budget`` and
    ``batch_size`` positive integers) on a frozen dataclass ``config``; ``ValueError``."""
    methods = tuple(m if isinstance(m, MethodSpec) else MethodSpec(**m) for m in config.methods)
    if not methods:
        raise ValueError(f"a {what} needs at least one method")
    labels = [m.label for m in methods]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ValueError(f"method labels must be unique; repeated: {dup} (give each variant its own label)")
    object.__setattr__(config, "methods", methods)
    seeds = tuple(config.seeds)
    if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
        raise ValueError(f"seeds must be a non-empty list of integers >= 0, got {list(seeds)}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct, got {list(seeds)}")
    object.__setattr__(config, "seeds", seeds)
    for name in ("budget", "batch_size"):
        v = getattr(config, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")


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


def run_dir_for(out_dir: str | os.PathLike, label: str, seed: int) -> Path:
    """``OUT/runs/<label>-seed<seed>``."""
    return Path(out_dir) / "runs" / f"{label}-seed{seed}"

