"""bo's derivative-free cell search: a move into the next rounding cell of a quantised coordinate
(``BOConfig.local_search_cells``; used by ``wingbo.optim.bo.local_search``).

A coordinate is *quantised* when the objective rounds it and the constraints do not (BoTorch's
PressureVessel rounds its shell and head thicknesses to multiples of 0.0625 in its cost only):
the cost is a staircase in it, each step a *cell*, and a local search stops at the cheapest
point of the cell it is in. bo-grad finds such coordinates by their exactly-zero gradients and
searches the cells with SLSQP (``wingbo.optim.quantised``); bo has no gradients, so here:

1. *Detection* (``plateaus``): a chain's first points are its start moved along one coordinate
   at a time (COBYLA's initial simplex). A told point that differs from the start in one
   coordinate only, with exactly the start's objective but other slacks, shows that coordinate
   quantised; the slacks' changes give its *tighter* side (where every slack that moved falls:
   thinner plate, tighter constraint, lower cost).
2. *Edge* (``edge_probe``): from the start, steps to the tighter side, doubling from ``h0`` until
   the objective changes (exact comparison: rounding gives exact plateaus), then bisection to
   ``tol``: the first point of the next cell, as close to its edge as ``tol``. Only where the
   objective is lower there does the search go on.
3. *Cell*: COBYLA from that point in the other coordinates, the quantised one held, at initial
   radius ``local_search_cell_radius`` (the point is infeasible: the constraint room the thinner
   plate took must come from the others; on PressureVessel the radius has to fall by about 0.05
   of the cube and the length grow by about 0.5). It ends as bo's chains do, or when
   ``local_search_cell_patience`` points beyond its first model have neither found a better
   feasible point nor halved the edge point's total violation (a cell with no feasible point in
   reach). A move that improved the best is followed at once by the next cell on the same side;
   one that did not, by a chain at ``local_search_radius``.

Why by hand: no library optimiser takes a black box whose objective is exactly flat in some
coordinates that its constraints see; mixed-integer solvers need the cells declared, and the
problem does not declare them.

Measured first as a prototype (2026-12-18, from the best point of bo's 10 pressure-vessel runs
of 20 that ended outside the optimum's cell, screen 62, at their first local chain): the move
took every run in the shell thickness's cell 13 (2.9-4.5 % above the optimum) into cell 12 and
to 0.004-0.06 % in 26-39 evaluations (the prototype also probed the looser side); the two in
cell 14 (10 %) to cell 13 (4.3 %). In bo (screen 73c, 20 seeds x 100): median regret at 100
0.179 % against 2.96 % without it (egobox 0.362 %), 14 seeds within 1 % against 10, 7 within
0.1 % against 9 (docs/results_log.md, 2026-12-18, morning).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from wingbo.optim.slsqp import point_key

__all__ = ["plateaus", "edge_probe"]


def plateaus(rows: dict[bytes, tuple[float, np.ndarray]], x0: np.ndarray,
             min_step: float = 1e-6) -> list[tuple[int, int]]:
    """``(coordinate, tighter direction +1 / -1)`` for each coordinate in which a told point of
    ``rows`` (``ValueMemo.rows``) differs from ``x0`` (``d``, told) alone, by at least ``min_step``
    (unit cube: a smaller move is numerics, not a cell; hover's records hold a 2e-15 step at a
    bound with the same objective and a slack 2e-16 apart), with exactly ``x0``'s objective and
    different slacks whose changes all have one sign (the tighter side is the one in which they
    fall); sorted by coordinate, each once."""
    key0 = point_key(x0)
    if key0 not in rows:
        return []
    f0, s0 = rows[key0]
    if not math.isfinite(f0):
        return []
    found: dict[int, int] = {}
    for key, (f, s) in rows.items():
        if f != f0 or key == key0:
            continue
        y = np.frombuffer(key, dtype=np.float64)
        diff = np.flatnonzero(y != x0)
        if (len(diff) != 1 or int(diff[0]) in found or not np.isfinite(s).all()
                or abs(float(y[diff[0]] - x0[diff[0]])) < min_step):
            continue
        ds = s - s0
        i = int(diff[0])
        step = math.copysign(1.0, float(y[i] - x0[i]))
        if (ds >= 0).all() and (ds > 0).any():  # the slacks rise that way: the tighter side is the other
            found[i] = int(-step)
        elif (ds <= 0).all() and (ds < 0).any():
            found[i] = int(step)
    return sorted(found.items())


def edge_probe(lookup: Callable[[np.ndarray], float], x0: np.ndarray, i: int, direction: int,
               h0: float, tol: float, reach: float = 0.25) -> np.ndarray | None:
    """The first point of the next cell on ``direction``'s side of ``x0`` (``d``) in coordinate ``i``
    (within ``tol`` of the edge, unit cube), or None where the objective does not change within
    ``reach`` or the box, or is not lower there. ``lookup(x)``: the objective at ``x`` (NaN where it
    failed); it raises to ask for an untold point (``NeedEvaluation``), so this is replayed."""
    f0 = lookup(x0)
    bound = 1.0 if direction > 0 else 0.0
    room = abs(bound - x0[i])

    def at(t: float) -> np.ndarray:
        x = x0.copy()
        x[i] = bound if t >= room else x0[i] + direction * t
        return x

    lo, t = 0.0, h0
    while True:
        t = min(t, room)
        if t <= 0.0:
            return None
        f = lookup(at(t))
        if f != f0:
            break
        if t >= min(room, reach):
            return None
        lo, t = t, 2.0 * t
    if not f < f0:  # dearer (or failed) across the edge: no move this way
        return None
    hi = t
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if lookup(at(mid)) == f0:
            lo = mid
        else:
            hi = mid
    return at(hi)
