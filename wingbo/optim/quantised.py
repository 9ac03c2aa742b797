"""A local search for problems whose objective is piecewise constant in some coordinates.

Such coordinates are *quantised*: the objective rounds them (a plate comes in gauges), so its
gradient in them is exactly 0 almost everywhere, while the constraints may see them unrounded.
BoTorch's PressureVessel is the case in the suite: its objective rounds the shell and head
thicknesses to multiples of 0.0625 in, its constraints (thickness >= a multiple of the radius)
do not. A gradient method cannot see such a coordinate's cost, so bo-grad's polish searches
them by their cells instead (``CellChain``, in ask/tell form by replay, like ``SLSQPChain``):

1. *Edge*: each quantised coordinate whose slack partials at the start all have one sign (moving
   it that way relaxes every constraint it enters) is moved that way to the edge of its cell,
   where the objective is still the same: doubling steps from ``h0`` until the objective
   changes (compared for exact equality: rounding gives exact plateaus), then bisection down to
   ``tol``. Free constraint room, at no cost.
2. *SLSQP* in the other coordinates, the quantised ones held (``SLSQPChain.fixed``), each
   constraint in unit-cube distance (``SLSQPChain.scale_slacks``: PressureVessel's volume slack
   is about 1e6, and unscaled SLSQP ended a hair outside it on one seed).
3. *Neighbours*: from the best point so far, the two cells next to it in each moved coordinate:
   the tighter one, entered just across the edge and tried only where the objective is lower
   there, and the looser one, entered at its far edge (dearer at once, it frees the
   constraints); SLSQP runs from each. A better end becomes the new best and the step repeats
   (``moves`` times at most).

Why by hand: no library optimiser takes a black box with exactly-zero gradients in some
coordinates and unrounded constraints in them; mixed-integer solvers need the cells declared,
and the problem does not declare them. The edge search finds them from the objective alone.

Measured (from bo's incumbents on PressureVessel after 20-50 evaluations, seeds 0-4): steps 1-2 reach 0.0002-0.001 % regret from the 0.36 % cell optimum BO stalls at, in 26-28
evaluations (SLSQP on all coordinates from the same points: 0.003-0.36 %, the discontinuity
breaks its line search); seeds 3 and 4 stall one cell higher in the shell thickness (2.9 %),
which step 3 is for. In bo-grad (100 evaluations, 5 seeds): 0.0066 % median regret on
PressureVessel (0.36 % without the search), every seed below 0.008 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

# the replay's two exits, shared with SLSQPChain: a point to evaluate, a stop (here: "pending")
from wingbo.optim.slsqp import ChainStep, ChainStop, GradientMemo, NeedEvaluation, SLSQPChain, point_key

__all__ = ["relax_directions", "CellChain"]


def relax_directions(slack_grad: np.ndarray, coords: tuple[int, ...]) -> tuple[int, ...]:
    """Per coordinate of ``coords``: +1 or -1 where every slack partial (``slack_grad``, ``m x d``)
    has that sign or is 0 (and one is not 0), so that moving that way relaxes every constraint
    the coordinate enters; 0 where the signs are mixed or all partials are 0."""
    out = []
    for i in coords:
        col = slack_grad[:, i]
        if (col >= 0).all() and (col > 0).any():
            out.append(1)
        elif (col <= 0).all() and (col < 0).any():
            out.append(-1)
        else:
            out.append(0)
    return tuple(out)


@dataclass(frozen=True)
class CellChain:
    """The cell search from ``x0`` (``d``, a told point) in the ``quantised`` coordinates.

    slsqp: the settings of the SLSQP steps (``x0`` and ``fixed`` are replaced per step);
    h0, tol: the edge search's first step and final bracket (unit cube); moves: neighbour
    steps at most.
    """

    x0: tuple[float, ...]
    quantised: tuple[int, ...]
    slsqp: SLSQPChain
    h0: float = 1e-3
    tol: float = 1e-5
    moves: int = 2

    def replay(self, memo: GradientMemo, pending: Callable[[np.ndarray], bool] = lambda x: False) -> ChainStep:
        """Run the search on the memo until it needs an untold point (returned) or ends; as
        ``SLSQPChain.replay`` (``ChainStep.reason`` names the step that ended it)."""
        seen: dict[bytes, tuple[float, bool]] = {}
        slsqp_points = [0]  # points of the finished SLSQP steps
        slsqp_bests: list[tuple[float, np.ndarray]] = []  # and their best feasible points

        def value(x: np.ndarray) -> tuple[float, bool, np.ndarray]:
            """Objective, whether feasible, slack gradient (``m x d``) of a told point."""
            rec = memo.get(x)
            if rec is None:
                if pending(x):
                    raise ChainStop("pending")
                raise NeedEvaluation(x.copy())
            obj, _og, sl, sg, bad = rec
            ok = (not bad) and bool((sl >= 0).all())
            seen.setdefault(point_key(x), (obj, ok))
            return (math.nan if bad else obj), ok, sg

        def step(x: np.ndarray | None, done: bool, reason: str) -> ChainStep:
            feas = [(v, np.frombuffer(k, dtype=np.float64).copy()) for k, (v, ok) in seen.items() if ok]
            best = min(feas + slsqp_bests, key=lambda t: t[0], default=None)
            return ChainStep(x, done, reason, len(seen) + slsqp_points[0], best[0] if best else math.nan,
                             None if best is None else best[1])

        def walk(x: np.ndarray, i: int, direction: int) -> tuple[np.ndarray, np.ndarray | None]:
            """From ``x`` along coordinate ``i``: the last point with ``x``'s objective and the
            first with another one (None when the bound came first), ``tol`` apart."""
            f_ref = value(x)[0]
            room = (1.0 - x[i]) if direction > 0 else x[i]

            def at(t: float) -> np.ndarray:
                y = x.copy()
                y[i] = min(1.0, max(0.0, x[i] + direction * t))
                return y

            lo, hi, t = 0.0, None, self.h0
            while lo < room:
                t = min(t, room)
                if value(at(t))[0] == f_ref:
                    lo = t
                    t *= 2.0
                else:
                    hi = t
                    break
            if hi is None:
                return at(lo), None
            while hi - lo > self.tol:
                mid = 0.5 * (lo + hi)
                if value(at(mid))[0] == f_ref:
                    lo = mid
                else:
                    hi = mid
            return at(lo), at(hi)

        def slsqp(x: np.ndarray) -> tuple[np.ndarray | None, float]:
            """SLSQP in the unquantised coordinates from ``x``: its best feasible point and value."""
            chain = replace(self.slsqp, x0=tuple(x.tolist()), fixed=self.quantised, scale_slacks=True)
            s = chain.replay(memo, pending)
            if s.x is not None:
                raise NeedEvaluation(s.x)
            if not s.done:  # blocked by a pending point
                raise ChainStop("pending")
            slsqp_points[0] += s.n_points
            if s.best_x is not None:
                slsqp_bests.append((s.best, s.best_x))
            return s.best_x, s.best

        def better_neighbour(best_x: np.ndarray, best_f: float, i: int, d: int) -> bool:
            """Try the two cells next to ``best_x``'s in coordinate ``i`` (relaxing direction
            ``d``): the tighter one from just across its edge, only where the objective is lower
            there, and the looser one from its far edge (dearer at once, it frees the
            constraints). True when SLSQP from one of them ends below ``best_f`` (that end is
            then the last of ``slsqp_bests``)."""
            _same, across = walk(best_x, i, -d)
            if across is not None and value(across)[0] < best_f:
                bx, bf = slsqp(across)
                if bx is not None and bf < best_f:
                    return True
            _same, across = walk(best_x, i, d)
            if across is not None:
                bx, bf = slsqp(walk(across, i, d)[0])
                if bx is not None and bf < best_f:
                    return True
            return False

        stage = "edge"
        try:
            x = np.asarray(self.x0, dtype=np.float64)
            f0, _ok, sg0 = value(x)
            if not math.isfinite(f0):
                return step(None, True, "the start failed")
            moved = [(i, d) for i, d in zip(self.quantised, relax_directions(sg0, self.quantised)) if d != 0]
            for i, d in moved:
                x = walk(x, i, d)[0]
            stage = "slsqp"
            best_x, best_f = slsqp(x)
            if best_x is None:
                return step(None, True, "slsqp: no feasible point")
            stage = "neighbours"
            for _ in range(self.moves):
                if not any(better_neighbour(best_x, best_f, i, d) for i, d in moved):
                    return step(None, True, "neighbours: no better cell")
                best_f, best_x = slsqp_bests[-1]
            return step(None, True, f"neighbours: {self.moves} moves made")
        except NeedEvaluation as need:
            return step(need.x, False, stage)
        except ChainStop:
            return step(None, False, "pending")
