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
    ├── StorageFullError (RuntimeError)  a write stopped by a full disk, a quota or the file-size limit
    ├── ResourceError (ValueError)       a request whose memory would exceed the stated limit
    ├── EvaluationError (RuntimeError)   an evaluation that failed where a row cannot record it
    └── DependencyError (ImportError)    an optional package (an extra) is not installed
        └── MethodUnavailableError       a registered method whose module cannot be imported

Programming errors (a tensor of the wrong shape passed from Python) stay plain
``ValueError``/``TypeError``: they are bugs in the caller, not input to report.
"""

from __future__ import annotations

__all__ = [
    "WingboError", "ConfigError", "DeviceError", "UnknownMethodError", "OptionError", "DesignError",
    "RecordsError", "RecordValidationError", "RunConfigError", "DatasetError", "StorageFullError",
    "ResourceError", "EvaluationError", "storage_full",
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


class StorageFullError(WingboError, RuntimeError):
    """A write stopped by a full disk (ENOSPC), a disk quota (EDQUOT) or the file-size limit
    (EFBIG, ``ulimit -f``). The message names the file; every wingbo write is atomic, so what was
    on disk before is intact and the same command resumes once there is room. ``path``: the file."""

    def __init__(self, message: str, path: str | None = None) -> None:
        super().__init__(message)
        self.path = path


class ResourceError(WingboError, ValueError):
    """A request (a resolution, a batch) whose memory would exceed the stated limit; refused
    before anything is allocated."""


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


#: errno values of "no room to write": ENOSPC, EFBIG, EDQUOT (Linux and BSD numbers)
_FULL_ERRNOS = {28, 27, 122, 69}
_FULL_TEXT = ("no space left on device", "file too large", "disk quota exceeded", "errno 28", "errno 27",
              "errno 122")


def storage_full(exc: BaseException, path: object = None) -> StorageFullError | None:
    """A ``StorageFullError`` naming the file for an ``OSError`` that says the disk is full, a
    quota or the file-size limit is reached (pyarrow's errors carry the errno only in their
    text); None for any other exception."""
    if isinstance(exc, StorageFullError):
        return exc
    if not isinstance(exc, OSError):
        return None
    import errno as _errno

    codes = {getattr(_errno, n) for n in ("ENOSPC", "EFBIG", "EDQUOT") if hasattr(_errno, n)}
    text = str(exc).lower()
    if exc.errno not in codes and not any(t in text for t in _FULL_TEXT):
        return None
    where = exc.filename or path
    what = {getattr(_errno, "EFBIG", -1): "the file-size limit is reached",
            getattr(_errno, "EDQUOT", -1): "the disk quota is exceeded"}.get(exc.errno)
    if what is None:
        what = ("the file-size limit is reached" if "too large" in text or "errno 27" in text else
                "the disk quota is exceeded" if "quota" in text or "errno 122" in text else "no space left on the disk")
    return StorageFullError(f"{where}: cannot write ({what}); nothing already on disk was changed; make room "
                            "(or raise the limit) and rerun the same command to resume", None if where is None
                            else str(where))
