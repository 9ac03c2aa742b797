"""Timestamps and package versions for run metadata, dataset cards and reports."""

from __future__ import annotations

import datetime as _dt
import sys
from typing import Sequence

__all__ = ["RUN_PACKAGES", "package_version", "package_versions", "utc_now_iso"]

#: the packages whose versions a run's metadata records
RUN_PACKAGES = ("wingbo", "torch", "botorch", "gpytorch", "numpy", "pandas", "pyarrow", "scipy", "tqdm")


def package_version(name: str) -> str | None:
    """The installed version of ``name`` (None where not installed)."""
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def package_versions(names: Sequence[str] = RUN_PACKAGES) -> dict[str, str | None]:
    """Versions of ``names`` (None where not installed) and of Python."""
    out: dict[str, str | None] = {name: package_version(name) for name in names}
    out["python"] = sys.version.split()[0]
    return out


def utc_now_iso() -> str:
    """The current UTC time, ISO 8601 to the second (the timestamps of metadata and cards)."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
