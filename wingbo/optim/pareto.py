"""Pareto fronts and hypervolumes of minimised objectives, on BoTorch's own tools.

BoTorch maximises; every function here takes objectives to **minimise** (``n x k``, the
problem's units) and negates them once, here, before calling BoTorch.

    >>> import torch
    >>> Y = torch.tensor([[1.0, 3.0], [2.0, 2.0], [3.0, 1.0], [3.0, 3.0]], dtype=torch.float64)
    >>> pareto_mask(Y).tolist()
    [True, True, True, False]
    >>> hypervolume(Y, reference=(4.0, 4.0))
    6.0
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import Tensor

__all__ = ["pareto_mask", "pareto_front", "hypervolume", "log_hypervolume_regret"]


def pareto_mask(Y: Tensor, feasible: Tensor | None = None) -> Tensor:
    """``n`` bool: the rows of ``Y`` (``n x k``, minimised) that no other row dominates, among the
    ``feasible`` ones (default: every finite row); duplicates of a front point are kept once."""
    Y = torch.as_tensor(Y, dtype=torch.float64)
    ok = torch.isfinite(Y).all(-1)
    if feasible is not None:
        ok = ok & torch.as_tensor(feasible, dtype=torch.bool)
    mask = torch.zeros(Y.shape[0], dtype=torch.bool)
    if ok.any():
        from botorch.utils.multi_objective.pareto import is_non_dominated

        idx = torch.nonzero(ok).squeeze(-1)
        mask[idx] = is_non_dominated(-Y[idx], deduplicate=True)
    return mask


def pareto_front(Y: Tensor, feasible: Tensor | None = None) -> Tensor:
    """The front's rows of ``Y`` (``p x k``), sorted by the first objective."""
    Y = torch.as_tensor(Y, dtype=torch.float64)
    front = Y[pareto_mask(Y, feasible)]
    return front[torch.argsort(front[:, 0])]


def hypervolume(Y: Tensor, reference: Sequence[float], feasible: Tensor | None = None) -> float:
    """The hypervolume that the ``feasible`` rows of ``Y`` (``n x k``, minimised) dominate inside the
    box bounded by ``reference`` (``k`` values; rows not better than it in every objective add
    nothing); 0.0 for an empty front. Exact (BoTorch's ``DominatedPartitioning``)."""
    ref = torch.as_tensor(reference, dtype=torch.float64)
    front = pareto_front(Y, feasible)
    front = front[(front < ref).all(-1)]
    if front.shape[0] == 0:
        return 0.0
    from botorch.utils.multi_objective.box_decompositions.dominated import DominatedPartitioning

    return float(DominatedPartitioning(ref_point=-ref, Y=-front).compute_hypervolume())


def log_hypervolume_regret(hv: float, max_hv: float) -> float:
    """log10(max_hv - hv), the multi-objective benchmark's metric; ``-inf`` where the front
    reaches (or passes, by rounding) the known maximum."""
    gap = max_hv - hv
    return math.log10(gap) if gap > 0 else -math.inf
