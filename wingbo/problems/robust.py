"""The hover problem under design tolerances: a chance constraint on lift by sampling.

A built wing differs from its drawing by a tolerance on each variable. ``ChanceConstrainedHover``
is the hover problem whose lift constraint must hold with probability ``1 - alpha`` under
those tolerances, estimated on one fixed set of ``n`` perturbations (common random numbers,
so the problem is deterministic and smooth almost everywhere):

    minimise    P*(x)                                   (the nominal design's objective)
    subject to  slack_k(x) >= 0,  slack_k = the (k+1)-th smallest of slack_lift(x + delta_i),
                                  k = floor(alpha n)    -> at most k of the n samples lift less than m g
                Re(x) <= Re_max                         (the nominal design, closed form)

The order statistic equals the empirical statement "P(lift < m g) <= alpha" exactly: it is
>= 0 if and only if at most ``k`` samples have a negative lift slack. Its gradient is that of
the sample at the order statistic (autograd through the batched evaluator), which SLSQP
handles like any active constraint.

    >>> from wingbo.problems.hover_spec import HoverSpec
    >>> base = HoverSpec(mass_g=10, space="scaling-law").build()
    >>> deltas = perturbations({"f_hz": 0.1}, base.space.columns, n=256, seed=0)   # 256 x 8, display units
    >>> problem = ChanceConstrainedHover(base, deltas, alpha=0.05)                  # doctest: +SKIP
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
import torch
from torch import Tensor

from wingbo.errors import ConfigError
from wingbo.problems.base import KnownConstraint, Outcome, Problem

__all__ = ["perturbations", "perturbed_designs", "ChanceConstrainedHover"]


def perturbations(tolerances: Mapping[str, float], columns: Sequence[str], n: int, seed: int,
                  distribution: str = "uniform") -> Tensor:
    """``n x d`` perturbations in display units: column ``c`` uniform on ``[-t, +t]``
    (``distribution = "uniform"``) or normal with ``sigma = t / 2`` (``"normal"``: ``t`` is a
    two-sigma tolerance), ``t = tolerances.get(c, 0)``; seeded (``torch.Generator``)."""
    unknown = sorted(set(tolerances) - set(columns))
    if unknown:
        raise ConfigError(f"tolerances: unknown variable(s) {unknown}; known: {', '.join(columns)}")
    bad = {k: v for k, v in tolerances.items()
           if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0}
    if bad:
        raise ConfigError(f"tolerances must be finite numbers >= 0, got {bad}")
    if distribution not in ("uniform", "normal"):
        raise ConfigError(f"distribution must be 'uniform' or 'normal', got {distribution!r}")
    if n < 1:
        raise ConfigError(f"the number of samples must be >= 1, got {n}")
    g = torch.Generator().manual_seed(int(seed))
    t = torch.tensor([float(tolerances.get(c, 0.0)) for c in columns], dtype=torch.float64)
    if distribution == "uniform":
        z = 2.0 * torch.rand(n, len(columns), generator=g, dtype=torch.float64) - 1.0
        return z * t
    return torch.randn(n, len(columns), generator=g, dtype=torch.float64) * (t / 2.0)


def perturbed_designs(x: Tensor, deltas: Tensor, lower: Tensor, upper: Tensor) -> Tensor:
    """Designs ``B x d`` plus perturbations ``n x d`` -> ``B x n x d``, clipped to the physical
    range ``[lower, upper]`` (e.g. angles at most 90 deg: a tolerance cannot build a design that
    does not exist). Differentiable in ``x``."""
    X = x.unsqueeze(-2) + deltas.to(x)
    return torch.maximum(torch.minimum(X, upper.to(x)), lower.to(x))


def physical_limits(space) -> tuple[Tensor, Tensor]:
    """``(lower, upper)`` ``d`` tensors of the physically meaningful range of each variable
    (lengths stay a little above 0 where 0 is not meaningful)."""
    lo = torch.tensor([p.phys_min if p.min_inclusive else max(p.phys_min, 1e-6) for p in space.parameters],
                      dtype=torch.float64)
    hi = torch.tensor([p.phys_max for p in space.parameters], dtype=torch.float64)
    return lo, hi


class ChanceConstrainedHover(Problem):
    """The hover problem with the lift constraint held under tolerances (module docstring).

    Args:
        base: the ``HoverProblem`` (its box, mass and model).
        deltas: ``n x 8`` perturbations in display units (``perturbations``), the common
            random numbers of every evaluation.
        alpha: the allowed probability of lifting less than m g, in [0, 1).

    Constraints: ``lift_quantile`` (the order statistic) and ``reynolds`` (nominal, closed form).
    Extras: ``p_lift_short`` (the empirical probability at the point), ``p_star_mean``.
    """

    constraint_names = ("lift_quantile", "reynolds")

    def __init__(self, base, deltas: Tensor, alpha: float) -> None:
        if not (0.0 <= float(alpha) < 1.0):
            raise ConfigError(f"alpha must lie in [0, 1), got {alpha!r}")
        deltas = torch.as_tensor(deltas, dtype=torch.float64)
        if deltas.ndim != 2 or deltas.shape[1] != base.space.dim:
            raise ValueError(f"deltas must have shape (n, {base.space.dim}), got {tuple(deltas.shape)}")
        self.base, self.deltas, self.alpha = base, deltas, float(alpha)
        self.name = f"{base.name}-chance"
        self.dim = base.dim
        self.variable_names = base.variable_names
        self.k = int(math.floor(self.alpha * deltas.shape[0]))  # samples allowed below m g
        self.lower, self.upper = physical_limits(base.space)

    @property
    def raw_bounds(self) -> Tensor:
        return self.base.raw_bounds

    @property
    def known_constraints(self) -> tuple[KnownConstraint, ...]:
        return (KnownConstraint(index=1, fn=self.base.reynolds_slack_unit),)

    def design_columns(self, u: Tensor) -> dict[str, np.ndarray]:
        return self.base.design_columns(u)

    def sample_outputs(self, u: Tensor) -> tuple[Tensor, Tensor]:
        """``(p_star, slack_lift)`` of the perturbed designs, each ``B x n`` (differentiable in ``u``)."""
        x = self.base.designs_from_unit(u)
        X = perturbed_designs(x, self.deltas, self.lower, self.upper)
        res = self.base.evaluate_designs(X.reshape(-1, X.shape[-1]))
        shape = X.shape[:-1]
        return res.p_star.reshape(shape).double(), res.slack_lift.reshape(shape).double()

    def _evaluate(self, u: Tensor, with_gradients: bool) -> Outcome:
        u = u.detach().clone().requires_grad_(with_gradients)
        with torch.set_grad_enabled(with_gradients):
            nominal = self.base.evaluate_designs(self.base.designs_from_unit(u))
            p_star = nominal.p_star.double()
            p_samples, s_samples = self.sample_outputs(u)
            q = torch.kthvalue(s_samples, self.k + 1, dim=-1).values
            slack_re = self.base.reynolds_slack_unit(u).double()
        obj_grad = slack_grad = None
        if with_gradients:
            outs = [p_star, q, slack_re]
            grads = [torch.autograd.grad(o.sum(), u, retain_graph=i < 2, allow_unused=True)[0] for i, o in enumerate(outs)]
            grads = [torch.zeros_like(u) if g is None else g.detach().double() for g in grads]
            obj_grad, slack_grad = grads[0], torch.stack(grads[1:], dim=1)
        d = lambda t: t.detach().double().cpu()  # noqa: E731
        objective, slacks = d(p_star), torch.stack([d(q), d(slack_re)], -1)
        bad = ~torch.isfinite(objective) | ~torch.isfinite(slacks).all(-1)
        extras = {"p_lift_short": d((s_samples < 0).double().mean(-1)), "p_star_mean": d(p_samples.mean(-1))}
        return Outcome(objective, slacks, bad, tuple("non-finite result" if b else "" for b in bad.tolist()),
                       extras=extras, objective_grad=obj_grad, slack_grad=slack_grad)

    def describe(self) -> dict:
        return {**self.base.describe(), "name": self.name, "alpha": self.alpha, "n_samples": int(self.deltas.shape[0])}
