"""The hover problem as a BoTorch test function, for BoTorch and Ax benchmark loops.

    >>> import torch
    >>> from wingbo.problems.botorch_test_function import HoverTestFunction
    >>> f = HoverTestFunction()                       # Table 1 box, 30 g (any HoverSpec: spec=...)
    >>> X = f.bounds[0] + (f.bounds[1] - f.bounds[0]) * torch.rand(4, 8, dtype=torch.float64)
    >>> f.evaluate_true(X).shape, f.evaluate_slack_true(X).shape      # P* [W/g]; slacks, >= 0 feasible
    (torch.Size([4]), torch.Size([4, 2]))
    >>> f.optimal_value                               # doctest: +SKIP
    0.023258070031115928

``HoverTestFunction`` is a ``botorch.test_functions.ConstrainedSyntheticTestFunction``: ``bounds``
is the problem's box in display units (mm, Hz, deg, -; ``2 x 8``), ``evaluate_true(X)`` is the
objective P* = P_m / m [W/g] of ``batch x 8`` designs, ``evaluate_slack_true(X)`` the two
slacks ``[2F/(mg) - 1, 1 - Re/Re_max]`` (BoTorch's convention and ours: >= 0 is feasible),
``optimal_value`` the project's reference optimum of that problem where the suite stores one
(``wingbo/data``; otherwise BoTorch's ``NotImplementedError``), and ``_optimizers`` its design. Both are differentiable (autograd through
the UBET model). Minimisation, as BoTorch's test functions are defined (``negate=True`` for a
maximising loop). The values are ``HoverProblem``'s, design for design (tested).
"""

from __future__ import annotations

from typing import Any

import torch
from botorch.test_functions.synthetic import ConstrainedSyntheticTestFunction
from torch import Tensor

from wingbo.problems.hover import HoverProblem
from wingbo.problems.hover_spec import HoverSpec

__all__ = ["HoverTestFunction"]


class HoverTestFunction(ConstrainedSyntheticTestFunction):
    """The hover problem (``HoverSpec``; default the paper's) as a BoTorch constrained test function.

    Args:
        spec: the problem (default ``HoverSpec()``: Table 1 box, 30 g, Re_max 13000).
        noise_std: as BoTorch's test functions.
        constraint_noise_std: as BoTorch's test functions.
        negate: as BoTorch's test functions.
        optimal_value: f* to report (default: the stored reference optimum of ``spec`` when the
            suite has one; else none, and ``optimal_value`` raises as BoTorch's does).
    """

    dim = 8
    num_constraints = 2
    continuous_inds = list(range(8))
    _check_grad_at_opt = False

    def __init__(self, spec: HoverSpec | None = None, noise_std: float | None = None,
                 constraint_noise_std: float | list[float] | None = None, negate: bool = False,
                 optimal_value: float | None = None, dtype: torch.dtype = torch.double) -> None:
        self.spec = spec if spec is not None else HoverSpec()
        self.problem = HoverProblem(self.spec)
        box = self.problem.space.bounds()
        ref = _reference_for(self.spec) if optimal_value is None else None
        self._optimal_value = optimal_value if optimal_value is not None else (None if ref is None else ref.value)
        if ref is not None:
            design = torch.as_tensor([ref.x[c] for c in self.problem.space.columns], dtype=torch.float64)
            self._optimizers = [tuple(torch.minimum(torch.maximum(design, box[0]), box[1]).tolist())]
        super().__init__(noise_std=noise_std, constraint_noise_std=constraint_noise_std, negate=negate,
                         bounds=[(float(lo), float(hi)) for lo, hi in box.T.tolist()], dtype=dtype)

    def _evaluate_true(self, X: Tensor) -> Tensor:
        return self.problem.evaluate_designs(X).p_star.to(X)

    def _evaluate_slack_true(self, X: Tensor) -> Tensor:
        res = self.problem.evaluate_designs(X)
        return torch.stack([res.slack_lift, res.slack_re], dim=-1).to(X)


def _reference_for(spec: HoverSpec) -> Any:
    """The suite's reference optimum for ``spec`` (None where the suite has no problem like it)."""
    from wingbo.problems.suites import SUITE, reference_optimum

    for name, entry in SUITE.items():
        if entry.hover_spec is None:
            continue
        want = HoverSpec(**entry.hover_spec)
        if want.identity() == spec.identity():
            return reference_optimum(name)
    return None
