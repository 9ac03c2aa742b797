"""wingbo's domain errors: what library code raises when the *input* is wrong.

Every one is a ``WingboError``; the command line (``wingbo.cli``) turns any of them into one
``wingbo CMD: error: ...`` line and exit status 2, and nothing else in the library knows
about exit statuses. Each class also derives from the builtin it refines (``ValueError``,
``RuntimeError``, ``ImportError``), so ``except ValueError`` around a call keeps working.

    WingboError
    ├── ConfigError (ValueError)         settings: options, config files, problem specs
    │   ├── DeviceError                  an unusable torch device
    │   ├── UnknownMethodError           an optimiser name that is not registered
    │   └── OptionError                  options a method does not accept, or bad values
    ├── DesignError (ValueError)         a design that is not physically meaningful
    ├── RecordsError (RuntimeError)      a run directory that cannot be read or written
    │   ├── RecordValidationError        a row that does not match the declared schema
    │   └── RunConfigError               the directory holds a different run, or is in use
    ├── DatasetError (RuntimeError)      a dataset folder that cannot be read, written or resumed
    ├── EvaluationError (RuntimeError)   an evaluation that failed where a row cannot record it
    └── DependencyError (ImportError)    an optional package (an extra) is not installed
        └── MethodUnavailableError       a registered method whose module cannot be imported

Programming errors (a tensor of the wrong shape passed from Python) stay plain
``ValueError``/``TypeError``: they are bugs in the caller, not input to report.
"""

from __future__ import annotations

__all__ = [
    "WingboError", "ConfigError", "DeviceError", "UnknownMethodError", "OptionError", "DesignError",
    "RecordsError", "RecordValidationError", "RunConfigError", "DatasetError", "EvaluationError",
    "DependencyError", "MethodUnavailableError", "first_line",
]


class WingboError(Exception):
    """Base class of wingbo's domain errors (the CLI prints one line and exits with status 2)."""


class ConfigError(WingboError, ValueError):
    """Invalid settings: an option, a config file, a problem spec, a command-line value."""


class DeviceError(ConfigError):
    """A torch device that is not usable here (no CUDA, no such device index)."""


class UnknownMethodError(ConfigError):
    """An optimiser name that is not registered."""


class OptionError(ConfigError):
    """Options a method does not accept, or option values of the wrong type or range."""


class DesignError(WingboError, ValueError):
    """A design that is not physically meaningful (names the variable, row and value)."""


class RecordsError(WingboError, RuntimeError):
    """A run directory that cannot be read or written as a run."""


class RecordValidationError(RecordsError, ValueError):
    """A row that does not match the declared schema (names row, column and value)."""


class RunConfigError(RecordsError, ValueError):
    """The run directory holds a different run (method, seed, budget, problem, ...), is not a
    run, or is in use by another process."""


class DatasetError(WingboError, RuntimeError):
    """A dataset folder that cannot be read, written or resumed."""


class EvaluationError(WingboError, RuntimeError):
    """An evaluation that failed where no row can record the failure (e.g. a lost worker)."""


class DependencyError(WingboError, ImportError):
    """An optional package is not installed; the message says which extra to install."""


class MethodUnavailableError(DependencyError):
    """A registered method whose module or class cannot be imported."""


def first_line(exc: BaseException, fallback: str | None = None) -> str:
    """The first line of ``str(exc)``, for one-line error messages; for an empty message,
    ``fallback`` (default: the exception's type name)."""
    lines = str(exc).strip().splitlines()
    if lines:
        return lines[0]
    return type(exc).__name__ if fallback is None else fallback
