"""The per-chunk samplers of a dataset: unit-cube points of any row range, computed alone.

Row ``i`` of a dataset is point ``i`` of one fixed sequence of the unit cube, whatever the
chunking, the backend or the order in which chunks finish:

* ``sobol``: point ``i`` of the scrambled Sobol sequence with the seed
  (``wingbo.sampling.sobol(n, 8, seed, skip=start)``: fast-forwarding gives the points of
  one long draw, bit for bit);
* ``uniform``: PCG64 seeded as ``numpy.random.default_rng(seed)``, advanced by ``8 start``
  draws (so the rows equal ``wingbo.sampling.uniform(n, 8, seed)``, bit for bit);
* ``lhs``: a Latin hypercube of all ``n`` points (not per chunk), computed per row: in each
  dimension a keyed pseudo-random permutation of ``0..n-1`` (a Feistel network with cycle
  walking) plus a keyed jitter in the cell, so any chunk is computed in memory
  proportional to the chunk alone. (It is not scipy's ``LatinHypercube`` stream.)
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from wingbo.space import TABLE1_SPACE

if TYPE_CHECKING:
    from wingbo.jobs.dataset.config import DatasetConfig

__all__ = ["sample_chunk", "SAMPLER_NOTES"]

DIM = len(TABLE1_SPACE.names)

#: one sentence per sampler, for the dataset card
SAMPLER_NOTES = {
    "sobol": "scrambled (Owen) Sobol sequence, scipy.stats.qmc.Sobol(8, scramble=True, seed); row i is "
             "point i of one long draw; each power-of-2 chunk starting at a multiple of its size is a net",
    "uniform": "independent uniform, numpy PCG64 seeded like numpy.random.default_rng(seed); row i is "
               "draws 8i..8i+7 of one stream",
    "lhs": "Latin hypercube of all n rows: per dimension a keyed Feistel permutation of 0..n-1 (cycle "
           "walking) plus a keyed jitter in the cell; computed per row, so chunks need no shared state",
}


def sample_chunk(config: "DatasetConfig", k: int) -> np.ndarray:
    """Unit-cube points of chunk ``k``: ``rows x 8`` float64 (rows ``config.chunk_range(k)``)."""
    start, stop = config.chunk_range(k)
    if config.sampler == "sobol":
        return _sobol_chunk(start, stop, DIM, config.seed)
    if config.sampler == "uniform":
        return _uniform_chunk(start, stop, DIM, config.seed)
    return _lhs_chunk(start, stop, DIM, config.seed, config.n)


def _sobol_chunk(start: int, stop: int, dim: int, seed: int) -> np.ndarray:
    from wingbo.sampling import sobol

    return sobol(stop - start, dim, seed=seed, skip=start).numpy()


def _uniform_chunk(start: int, stop: int, dim: int, seed: int) -> np.ndarray:
    # default_rng(seed) is Generator(PCG64(seed)); random() uses one 64-bit draw per double
    bitgen = np.random.PCG64(seed)
    bitgen.advance(start * dim)
    return np.random.Generator(bitgen).random((stop - start, dim))


def _mix64(z: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser on a uint64 array (wrapping arithmetic)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def _feistel(x: np.ndarray, keys: np.ndarray, half_bits: int) -> np.ndarray:
    """A keyed bijection of ``[0, 4^half_bits)`` (balanced Feistel network)."""
    mask = np.uint64((1 << half_bits) - 1)
    shift = np.uint64(half_bits)
    left, right = x >> shift, x & mask
    for key in keys:
        left, right = right, left ^ (_mix64(right ^ key) & mask)
    return (left << shift) | right


def _permutation(i: np.ndarray, n: int, keys: np.ndarray) -> np.ndarray:
    """A keyed pseudo-random permutation of ``0..n-1`` evaluated at the indices ``i``
    (Feistel on the next power of 4, cycle walking back into ``[0, n)``)."""
    half_bits = max(1, math.ceil(math.log2(max(n, 2)) / 2))
    y = _feistel(i, keys, half_bits)
    out_of_range = y >= np.uint64(n)
    while out_of_range.any():
        y[out_of_range] = _feistel(y[out_of_range], keys, half_bits)
        out_of_range = y >= np.uint64(n)
    return y


def _lhs_chunk(start: int, stop: int, dim: int, seed: int, n: int) -> np.ndarray:
    rounds = 6
    state = np.random.SeedSequence([seed, 0x4C4853]).generate_state(dim * (rounds + 1), dtype=np.uint64)
    keys = state.reshape(dim, rounds + 1)
    i = np.arange(start, stop, dtype=np.uint64)
    out = np.empty((stop - start, dim))
    golden = np.uint64(0x9E3779B97F4A7C15)
    for j in range(dim):
        cell = _permutation(i, n, keys[j, :rounds])
        jitter = (_mix64(keys[j, rounds] + (i + np.uint64(1)) * golden) >> np.uint64(11)).astype(np.float64)
        out[:, j] = (cell.astype(np.float64) + jitter * 2.0**-53) / n
    return out
