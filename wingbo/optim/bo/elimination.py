"""Known-constraint elimination: a known constraint ``c(u) >= 0`` monotone in ``u_j`` holds on ``[0, r(u_-j)]``
(decreasing; ``[r, 1]`` increasing), ``r`` its root by bisection. BO searches the cube ``v``: ``u_j = v_j r``
(or ``r + v_j (1 - r)``), so an optimum on the constraint (hover's Re = Re_max) lies on the face ``v_j = 1``;
records and data stay in the problem's cube."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import torch
from torch import Tensor

from wingbo.problems.base import KnownConstraint

__all__ = ["KnownElimination"]


@dataclass(frozen=True)
class KnownElimination:
    """Known constraint ``fn`` (``... x d`` -> ``...``; slack ``index``) solved for coordinate ``j``,
    in which it ``decreasing`` (else increases)."""

    fn: Callable[[Tensor], Tensor]
    j: int
    decreasing: bool
    index: int

    @classmethod
    def detect(cls, known: Sequence[KnownConstraint], dim: int, n: int = 256,
               steps: int = 9) -> "KnownElimination | None":
        """The first known constraint monotone (within 1e-12) in a coordinate on ``n`` Sobol points x
        ``steps`` values, eliminated where it changes most (ties within 1 %: the lower index); or None."""
        base = torch.quasirandom.SobolEngine(dim, scramble=True, seed=0).draw(n, dtype=torch.float64)
        grid = torch.linspace(0.0, 1.0, steps, dtype=torch.float64)
        for kc in known:
            best: tuple[float, int, bool] | None = None
            with torch.no_grad():
                for j in range(dim):
                    pts = base.unsqueeze(0).repeat(steps, 1, 1)
                    pts[..., j] = grid.reshape(-1, 1)
                    c = kc.fn(pts)  # steps x n
                    if not bool(torch.isfinite(c).all()):
                        continue
                    dc = c[1:] - c[:-1]
                    tol = 1e-12 * (1.0 + c.abs().max())
                    dec, effect = bool((dc <= tol).all()), float((c[0] - c[-1]).abs().mean())
                    if (dec or bool((dc >= -tol).all())) and effect > 0 and (best is None or effect > best[0] * 1.01):
                        best = (effect, j, dec)
            if best is not None:
                return cls(kc.fn, best[1], best[2], kc.index)
        return None

    def root(self, u: Tensor) -> Tensor:
        """``...``: the end of ``u_j``'s feasible interval for the other coordinates of ``u`` (``... x d``)."""
        def c_at(t: Tensor) -> Tensor:
            x = u.clone()
            x[..., self.j] = t
            return self.fn(x)

        shape = u.shape[:-1]
        one, zero = torch.ones(shape, dtype=u.dtype), torch.zeros(shape, dtype=u.dtype)
        ok_end, bad_end = (zero, one) if self.decreasing else (one, zero)  # the bracket's feasible, infeasible ends
        with torch.no_grad():
            c_bad, c_ok = c_at(bad_end), c_at(ok_end)
            lo, hi = ok_end.clone(), bad_end.clone()
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                feas = c_at(mid) >= 0
                lo = torch.where(feas, mid, lo)
                hi = torch.where(feas, hi, mid)
            return torch.where(c_bad >= 0, bad_end, torch.where(c_ok < 0, ok_end, lo))

    def to_problem(self, v: Tensor) -> Tensor:
        """Search-cube points ``... x d`` -> the problem's cube."""
        r = self.root(v)
        u = v.clone()
        t = v[..., self.j]
        u[..., self.j] = (t * r if self.decreasing else r + t * (1.0 - r)).clamp(0.0, 1.0)
        return u

    def to_search(self, u: Tensor) -> Tensor:
        """The problem's points ``... x d`` -> the search cube (``v_j`` outside [0, 1] when infeasible)."""
        r = self.root(u)
        v = u.clone()
        t = u[..., self.j]
        num, den, empty = (t, r, 1.0) if self.decreasing else (t - r, 1.0 - r, 0.0)
        v[..., self.j] = torch.where(den > 0, num / torch.where(den > 0, den, 1.0), empty)
        return v
