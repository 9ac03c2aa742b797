"""Initial experimental designs for the surrogate optimisers.

``slhd`` is the symmetric Latin hypercube design of the 2012 Surrogate Model Toolbox
(J. Mueller, ``SLHD.m``) that the source paper used (30 points, 8 variables). It is
written by hand because no library offers this exact construction (scipy's
``LatinHypercube`` has neither the fixed midpoint levels nor the mirror symmetry), and the
replica must reproduce it.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["slhd", "slhd_levels"]


def slhd_levels(m: int, d: int, generator: torch.Generator) -> Tensor:
    """One draw of the SLHD level matrix (no rank check).

    Column 1 holds the levels ``1..m`` in order. With ``k = m // 2``, the middle row
    (row ``k + 1``, 1-based) of an odd ``m`` takes level ``k + 1`` in every column. In each
    other column the first ``k`` rows get a random permutation ``P`` of ``1..k``; then for
    each ``i = 1..k`` a fair coin decides whether row ``m + 1 - i`` gets ``m + 1 - P(i)``
    or the pair is swapped (row ``m + 1 - i`` gets ``P(i)`` and row ``i`` gets
    ``m + 1 - P(i)``). Row ``i`` and row ``m + 1 - i`` are thus mirror images through the
    centre.

    Args:
        m: number of points (>= 1).
        d: number of variables (>= 1).
        generator: the only source of randomness (per column: one ``randperm(k)`` and
            ``k`` uniform draws, in that order).

    Returns:
        ``m x d`` long tensor of levels in ``1..m``.
    """
    k = m // 2
    P = torch.zeros(m, d, dtype=torch.long)
    P[:, 0] = torch.arange(1, m + 1)
    if m % 2 == 1:
        P[k, :] = k + 1
    for j in range(1, d):
        perm = torch.randperm(k, generator=generator) + 1 if k else torch.zeros(0, dtype=torch.long)
        flips = torch.rand(k, generator=generator, dtype=torch.float64) if k else torch.zeros(0)
        swap = ~(flips <= 0.5)  # toolbox: rand <= 0.5 keeps P(i) in row i
        P[:k, j] = torch.where(swap, m + 1 - perm, perm)
        # row m+1-i (1-based) is index m-i (0-based) for i = 1..k
        P[m - torch.arange(1, k + 1), j] = torch.where(swap, perm, m + 1 - perm)
    return P


def slhd(m: int, d: int, generator: torch.Generator, max_tries: int = 1000) -> Tensor:
    """Symmetric Latin hypercube design of ``m`` points in ``[0, 1]^d``.

    Levels are cell midpoints, ``(2i - 1) / (2m)`` for level ``i``, so no point lies on a
    bound; map to a box by ``lower + (upper - lower) * u``. No maximin optimisation: the
    design is redrawn until ``[S, 1]`` has full column rank ``d + 1`` (as the toolbox does
    before evaluating its initial design; the rank is invariant under the affine map to the
    box, so it is checked on the unit cube).

    Args:
        m: number of points; must be ``>= 2 d``: the points other than the centre come in
            mirrored pairs, so ``[S, 1]`` has rank at most ``1 + floor(m / 2)`` (the toolbox
            likewise raises the SLHD size to ``2 d``).
        d: number of variables.
        generator: the only source of randomness.
        max_tries: give up (``RuntimeError``) after this many redraws.

    Returns:
        ``m x d`` float64 tensor in the unit cube.
    """
    if m < 1 or d < 1:
        raise ValueError(f"slhd needs m >= 1 and d >= 1, got m={m}, d={d}")
    if m < 2 * d:
        raise ValueError(f"slhd: m={m} mirrored points span at most {m // 2} directions; full rank "
                         f"of [S, 1] in d={d} dimensions needs m >= 2d = {2 * d}")
    for _ in range(max_tries):
        levels = slhd_levels(m, d, generator)
        u = (2.0 * levels.double() - 1.0) / (2.0 * m)
        aug = torch.cat([u, torch.ones(m, 1, dtype=torch.float64)], dim=1)
        if int(torch.linalg.matrix_rank(aug)) >= d + 1:
            return u
    raise RuntimeError(f"slhd: no full-rank design of {m} points in {d} dimensions after {max_tries} draws")
