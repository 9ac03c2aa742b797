"""mobo-grad's next epsilon level: where on the front a new chain goes, chosen by the hypervolume
that a point there is predicted to add.

The front is told points ``Y`` (``p x k``, minimised, non-dominated) of which some are exact
(``exact``: ends of finished chains). From each exact point ``e``, for each held objective ``j``
(every objective but the one the chains minimise, ``i``) and each direction ``s`` (-1: a smaller
level of ``f_j``, +1: a larger one), one candidate level:

- **into a gap**: where a front point ``q`` lies beyond ``e`` along ``j`` in direction ``s`` (the
  nearest such), the level halfway from ``e_j`` to ``q_j``, and ``f_i`` predicted by linear
  interpolation between ``e`` and ``q`` (on a convex front, an overestimate);
- **past the end**: where none does, a step as long as the distance to ``e``'s nearest front
  point on the other side (a quarter of the way to the reference point if ``e`` is alone), with
  ``f_i`` extrapolated along the slope to that point (a larger level goes at most halfway to the
  reference point).

A candidate whose chain from ``e`` ended with no better point (``failures``) halves its step once
per failure; after ``max_failures`` it is not proposed again. Candidates closer to ``e`` than
``min_gap`` of the front's range in ``j`` are dropped, and front points nearer than two such gaps
count as duplicates of ``e``, not as its neighbours. The candidates are ranked by the
hypervolume the front gains from the predicted point (at ``reference``); those that add nothing
are dropped. Written for two objectives, where it walks the front curve; with more, it steps
along one held objective at a time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import torch
from torch import Tensor

from wingbo.optim.pareto import hypervolume

__all__ = ["LevelStep", "candidate_levels"]


@dataclass(frozen=True)
class LevelStep:
    """A candidate level: from the front's row ``origin``, ``held`` objective's level set to
    ``level`` (direction ``sign``), with the predicted objectives ``predicted`` (``k``) and the
    hypervolume ``gain`` they add; ``partner``: see below (None for a lone point)."""

    origin: int
    held: int
    sign: int
    level: float
    predicted: tuple[float, ...]
    gain: float
    partner: int | None = None
    """The front row the prediction interpolates to (into a gap) or extrapolates from (past the end)."""


def candidate_levels(Y: Tensor, exact: Tensor, objective: int, reference: Sequence[float],
                     failures: Callable[[int, int, int], int] = lambda r, j, s: 0, max_failures: int = 3,
                     min_gap: float = 1e-3) -> list[LevelStep]:
    """The candidate levels (module docstring), best first.

    Y: ``p x k`` the front (minimised); exact: ``p`` bool; objective: ``i``, the chains' objective;
    reference: ``k`` values; failures(r, j, s): failed chains from row ``r`` in that direction."""
    p, k = Y.shape
    Y = Y.double()
    ref = torch.as_tensor(reference, dtype=torch.float64)
    base = hypervolume(Y, ref) if p else 0.0
    span = (Y.max(0).values - Y.min(0).values) if p else torch.zeros(k, dtype=torch.float64)
    out: list[LevelStep] = []
    for r in torch.nonzero(exact).squeeze(-1).tolist():
        e = Y[r]
        for j in (j for j in range(k) if j != objective):
            unit = float(span[j]) if float(span[j]) > 0 else float(abs(ref[j] - e[j]))
            for s in (-1, 1):
                n_failed = failures(r, j, s)
                if n_failed >= max_failures:
                    continue
                # neighbours nearer than two gaps are duplicates of e (a gap to them is below min_gap)
                ahead = (Y[:, j] - e[j]) * s > 2 * min_gap * unit
                behind = (Y[:, j] - e[j]) * s < -2 * min_gap * unit
                shrink = 0.5 ** n_failed
                partner = None
                if ahead.any():
                    rows = torch.nonzero(ahead).squeeze(-1)
                    partner = int(rows[torch.argmin((Y[rows, j] - e[j]).abs())])
                    q = Y[partner]
                    t = 0.5 * shrink
                    level = float(e[j] + t * (q[j] - e[j]))
                    f_i = float(e[objective] + t * (q[objective] - e[objective]))
                else:
                    if behind.any():
                        rows = torch.nonzero(behind).squeeze(-1)
                        partner = int(rows[torch.argmin((Y[rows, j] - e[j]).abs())])
                        b = Y[partner]
                        step = float((e[j] - b[j]).abs())
                        slope = float((e[objective] - b[objective]) / (e[j] - b[j]))
                    else:
                        step, slope = 0.25 * float(abs(ref[j] - e[j])), 0.0
                    level = float(e[j]) + s * step * shrink
                    if s > 0:
                        level = min(level, 0.5 * float(e[j] + ref[j]))
                    f_i = float(e[objective]) + slope * (level - float(e[j]))
                if not abs(level - float(e[j])) > min_gap * unit:
                    continue
                y = e.clone()
                y[j], y[objective] = level, f_i
                gain = hypervolume(torch.cat([Y, y[None]]), ref) - base
                if gain > 0:
                    out.append(LevelStep(r, j, s, level, tuple(float(v) for v in y), float(gain), partner))
    return sorted(out, key=lambda c: (-c.gain, c.origin, c.held, c.sign))
