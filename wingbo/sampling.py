"""Seeded space-filling samples of the unit cube (scipy.stats.qmc does the work).

Every function takes a ``seed`` and returns the same ``n x d`` float64 tensor for the same
arguments.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.stats import qmc
from torch import Tensor

__all__ = ["sobol", "latin_hypercube", "uniform", "sample_unit"]


def sobol(n: int, dim: int, seed: int = 0, skip: int = 0) -> Tensor:
    """Points ``skip .. skip + n - 1`` of a scrambled Sobol sequence (Owen scrambling, seed)."""
    if n < 0 or skip < 0:
        raise ValueError("n and skip must be >= 0")
    engine = qmc.Sobol(dim, scramble=True, seed=seed)
    if skip:
        engine.fast_forward(skip)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():  # balance warning for n not a power of 2: intended
            warnings.simplefilter("ignore", UserWarning)
            pts = engine.random(n)
    return torch.as_tensor(pts, dtype=torch.float64)


def latin_hypercube(n: int, dim: int, seed: int = 0) -> Tensor:
    """A Latin hypercube of ``n`` points (scipy's LatinHypercube, random within cells)."""
    return torch.as_tensor(qmc.LatinHypercube(dim, seed=seed).random(n), dtype=torch.float64)


def uniform(n: int, dim: int, seed: int = 0) -> Tensor:
    """Independent uniform points (numpy's PCG64 seeded)."""
    return torch.as_tensor(np.random.default_rng(seed).random((n, dim)), dtype=torch.float64)


def sample_unit(kind: str, n: int, dim: int, seed: int = 0) -> Tensor:
    """Dispatch by name: 'sobol', 'lhs' or 'uniform'."""
    table = {"sobol": sobol, "lhs": latin_hypercube, "uniform": uniform}
    if kind not in table:
        raise ValueError(f"unknown sampler {kind!r}; use one of {sorted(table)}")
    return table[kind](n, dim, seed=seed)
