"""wingbo: design hovering flapping wings with a torch UBET model, surrogates and Bayesian optimisation.

The names below are importable from ``wingbo`` directly; each is loaded on first use, so
``import wingbo`` stays cheap (the command line imports only what a command needs)::

    from wingbo import HoverProblem, make_optimizer, run, read_run
"""

from __future__ import annotations

import importlib
from typing import Any

#: the package version, in one place (pyproject.toml reads it; CHANGELOG.md names it)
__version__ = "0.1.0"

#: public name -> the module that defines it (imported lazily, PEP 562)
_EXPORTS: dict[str, str] = {
    # design space and constants
    "COLUMNS": "wingbo.space", "PAPER_OPTIMUM": "wingbo.space", "TABLE1_SPACE": "wingbo.space",
    "ParameterSpace": "wingbo.space", "DEFAULT_CONSTANTS": "wingbo.constants", "PhysicalConstants": "wingbo.constants",
    # the model
    "Resolution": "wingbo.physics", "UBETEvaluator": "wingbo.physics", "UBETResult": "wingbo.physics",
    "evaluate": "wingbo.physics",
    # problems
    "Problem": "wingbo.problems.base", "FunctionProblem": "wingbo.problems.base", "Outcome": "wingbo.problems.base",
    "KnownConstraint": "wingbo.problems.base", "HoverProblem": "wingbo.problems.hover",
    "HoverSpec": "wingbo.problems.hover_spec",
    # optimisers, runs, records
    "make_optimizer": "wingbo.optim.registry", "METHODS": "wingbo.optim.registry",
    "run": "wingbo.runner", "RunOptions": "wingbo.runner", "RunSummary": "wingbo.runner",
    "LocalEvaluator": "wingbo.evaluators", "Converged": "wingbo.termination", "Stall": "wingbo.termination",
    "Target": "wingbo.termination", "WallTime": "wingbo.termination", "parse_stop": "wingbo.termination",
    "read_run": "wingbo.records", "read_metadata": "wingbo.records", "summarize_run": "wingbo.records",
    # errors
    "WingboError": "wingbo.errors", "ConfigError": "wingbo.errors", "DesignError": "wingbo.errors",
    "RecordsError": "wingbo.errors", "DatasetError": "wingbo.errors",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'wingbo' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return __all__
