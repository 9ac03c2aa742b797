"""Exceptions shared across the package."""

from __future__ import annotations

__all__ = ["CommandError", "first_line"]


class CommandError(Exception):
    """A user-facing command-line error: printed as one line, exit status 2."""


def first_line(exc: BaseException, fallback: str | None = None) -> str:
    """The first line of ``str(exc)``, for one-line error messages; for an empty message,
    ``fallback`` (default: the exception's type name)."""
    lines = str(exc).strip().splitlines()
    if lines:
        return lines[0]
    return type(exc).__name__ if fallback is None else fallback
