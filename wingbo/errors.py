"""Exceptions shared across the package."""

from __future__ import annotations

__all__ = ["CommandError"]


class CommandError(Exception):
    """A user-facing command-line error: printed as one line, exit status 2."""
