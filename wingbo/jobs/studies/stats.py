"""The statistics of the studies: the power-law fit and a binomial interval."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

__all__ = ["PowerLawFit", "fit_power_law", "wilson_interval"]


@dataclass(frozen=True)
class PowerLawFit:
    """``y = c x^k`` fitted by least squares on ``ln y = ln c + k ln x``.

    k: the exponent, with its ``level`` confidence interval ``[k_low, k_high]`` (Student t with
    n - 2 degrees of freedom, the classical interval of a regression slope); k_se its standard
    error; c the prefactor; r2 the coefficient of determination of the log-log fit; n the points.
    """

    k: float
    k_low: float
    k_high: float
    k_se: float
    c: float
    r2: float
    n: int
    level: float

    def predict(self, x: np.ndarray | float) -> np.ndarray:
        return self.c * np.asarray(x, dtype=float) ** self.k

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def fit_power_law(x: Sequence[float], y: Sequence[float], level: float = 0.95) -> PowerLawFit:
    """Fit ``y = c x^k`` (``x``, ``y`` > 0, at least 3 points; see ``PowerLawFit``)."""
    from scipy import stats

    lx, ly = np.log(np.asarray(x, dtype=float)), np.log(np.asarray(y, dtype=float))
    if lx.shape != ly.shape or lx.size < 3 or not (np.isfinite(lx).all() and np.isfinite(ly).all()):
        raise ValueError("a power-law fit needs at least 3 points with x > 0 and y > 0")
    n = lx.size
    xm, ym = lx.mean(), ly.mean()
    sxx = float(((lx - xm) ** 2).sum())
    if sxx == 0.0:
        raise ValueError("a power-law fit needs at least two distinct x")
    k = float(((lx - xm) * (ly - ym)).sum() / sxx)
    a = ym - k * xm
    resid = ly - (a + k * lx)
    sse, sst = float((resid ** 2).sum()), float(((ly - ym) ** 2).sum())
    se = math.sqrt(sse / (n - 2) / sxx)
    t = float(stats.t.ppf(0.5 + level / 2.0, n - 2))
    return PowerLawFit(k, k - t * se, k + t * se, se, float(math.exp(a)), 1.0 - sse / sst if sst > 0 else 1.0, n,
                       level)


def wilson_interval(successes: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson's score interval of a binomial proportion ``successes / n``."""
    from scipy import stats

    if n < 1:
        raise ValueError("n must be >= 1")
    z = float(stats.norm.ppf(0.5 + level / 2.0))
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)
