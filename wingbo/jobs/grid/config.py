"""The parts of a grid-of-runs config that every job shares: the methods (``MethodSpec``, parsed
from TOML by ``methods_from_doc``), the seeds (``seeds_from_doc``), the checks of a
methods x seeds x budget grid (``check_run_grid``), the one-line config errors
(``config_error``) and the layout of the run directories (``run_dir_for``).

``wingbo.jobs.compare`` and ``wingbo.jobs.benchmark`` build their configs from these; the
design studies (``wingbo.jobs.studies``) use ``run_dir_for``.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from wingbo.errors import ConfigError

__all__ = ["MethodSpec", "TOML_NULL", "options_from_doc", "methods_from_doc", "config_error", "seeds_from_doc",
           "check_run_grid", "run_dir_for", "LABEL_PATTERN"]

#: a label that may name a run directory (methods, jobs, study points)
LABEL_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
_LABEL = LABEL_PATTERN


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


def run_dir_for(out_dir: str | os.PathLike, label: str, seed: int) -> Path:
    """``OUT/runs/<label>-seed<seed>``."""
    return Path(out_dir) / "runs" / f"{label}-seed{seed}"
