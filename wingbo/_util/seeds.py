"""Seeds: every stochastic piece takes one, and a seed is a non-negative integer, never rounded."""

from __future__ import annotations

import numbers

from wingbo.errors import ConfigError

__all__ = ["as_seed"]


def as_seed(value: object, name: str = "seed") -> int:
    """``value`` as an ``int`` seed; ``ConfigError`` for a bool, a fraction (1.5 is not seed 1), a
    negative number or anything that is not a number. A float with an integral value (2.0) is
    accepted."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{name} must be a non-negative integer, got {value!r}")
    if isinstance(value, numbers.Integral):
        out = int(value)
    else:
        f = float(value)
        if not f.is_integer():
            raise ConfigError(f"{name} must be a non-negative integer, got {value!r} (a seed is never rounded)")
        out = int(f)
    if out < 0:
        raise ConfigError(f"{name} must be a non-negative integer, got {value!r}")
    return out
