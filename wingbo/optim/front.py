"""The exact Pareto front of two objectives by an epsilon-constraint sweep on the gradients.

``epsilon_constraint_front(problem, minimise=0, constrain=1)`` traces the front of a
multi-objective problem whose objectives have gradients (the hover model's autograd ones):

1. A scrambled Sobol scan (one batched evaluation, no gradients) gives start candidates.
2. The two anchors: ``min f_c`` (the smallest level with a feasible point) and ``min f_m``
   (whose least ``f_c``, within 1e-7 relative of ``min f_m``, is the largest level that
   matters), each by multi-start SLSQP
   (``wingbo.optim.slsqp.direct_chain``) on ``EpsilonConstraintProblem``.
3. ``n_levels`` levels spread evenly over ``[min f_c, f_c at min f_m]``; at each level
   ``min f_m subject to f_c <= level`` (and the problem's own constraints) by SLSQP from
   several starts: the solution at the neighbouring level (continuation, sweeping down and
   then up) and the best distinct scan points feasible at that level (every
   ``multistart_every``-th level). The best feasible end point of all chains is the level's
   front point.

The result (``EpsilonFront``) holds the front points, the designs, a hypervolume reference
point (``reference_point``: BoTorch's ``infer_reference_point``, the front's nadir moved out
by 10 % of its range in each objective) and hypervolumes w.r.t. it (``front_hypervolumes``):
of the front points (``hypervolume_points``, what a set of exactly these designs reaches), and
of the continuous front between them, the trapezoid estimate (``hypervolume_trapezoid``), the
best estimate (``hypervolume``: its Richardson extrapolation over the evenly spaced levels where
it converges at second order, else the trapezoid estimate itself) and an upper bound (``hypervolume_upper``, each level's objective held down to the next level's).
``best_subset_hypervolume`` says how much of it ``k`` designs can reach at most.
``check_levels`` re-solves levels from other starts to measure how exact the front is.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
import torch

from wingbo.optim.slsqp import direct_chain, select_starts
from wingbo.problems.base import Problem
from wingbo.problems.epsilon import EpsilonConstraintProblem
from wingbo.sampling import sobol

__all__ = ["EpsilonFront", "FrontPoint", "epsilon_constraint_front", "solve_level", "reference_point_of",
           "front_hypervolumes", "best_subset_hypervolume", "check_levels"]


@dataclass
class FrontPoint:
    """One level's solution: ``level`` (the bound on the constrained objective), ``u`` (``d``,
    unit cube), ``objectives`` (``k``, every objective at ``u``), ``slacks`` (the problem's
    own, ``m``), ``start`` (which start won: ``"continuation-down"``, ``"scan"``, ...),
    ``evaluations`` (gradient evaluations spent on the level)."""

    level: float | None
    u: list[float]
    objectives: list[float]
    slacks: list[float]
    start: str
    evaluations: int


@dataclass
class EpsilonFront:
    """What ``epsilon_constraint_front`` found (see the module docstring); ``points`` sorted by
    level (ascending)."""

    minimise: int
    constrain: int
    objective_names: list[str]
    points: list[FrontPoint]
    reference_point: list[float]
    hypervolume: float
    hypervolume_points: float
    hypervolume_upper: float
    hypervolume_trapezoid: float
    anchors: dict[str, Any]
    settings: dict[str, Any]
    n_evaluations: int
    seconds: float
    checks: list[dict[str, Any]] = field(default_factory=list)

    def front(self) -> np.ndarray:
        """``p x 2``: (minimised objective, constrained objective) of every point."""
        return np.array([[p.objectives[self.minimise], p.objectives[self.constrain]] for p in self.points])

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _chain_summary(problem: Problem, view: EpsilonConstraintProblem, x: np.ndarray) -> tuple[list[float], list[float]]:
    o = problem.evaluate(torch.as_tensor(x, dtype=torch.float64).reshape(1, -1))
    return o.objective_values[0].tolist(), o.slacks[0].tolist()


def solve_level(problem: Problem, minimise: int, constrain: int | None, level: float | None,
                starts: Sequence[tuple[str, np.ndarray]], maxiter: int = 300, ftol: float = 1e-12,
                margin: float = 1e-9, max_evals: int = 600) -> tuple[FrontPoint | None, int, list[dict[str, Any]]]:
    """``min f_minimise s.t. f_constrain <= level`` (no bound when ``constrain`` is None) by SLSQP
    from each of ``starts`` (``(label, u d)``). Returns the best feasible end point (None when no
    chain reached one), the evaluations spent, and one summary per chain."""
    view = EpsilonConstraintProblem(problem, minimise=minimise,
                                    upper={} if constrain is None else {constrain: level})
    best, n_evals, runs = None, 0, []
    for label, x0 in starts:
        res = direct_chain(view, np.asarray(x0, dtype=np.float64), maxiter, ftol, margin, max_evals)
        n_evals += res.evaluations
        runs.append({"start": label, "objective": res.objective, "feasible": res.feasible,
                     "evaluations": res.evaluations, "message": res.message})
        if res.feasible and (best is None or res.objective < best[1]):
            best = (res.x, res.objective, label)
    if best is None:
        return None, n_evals, runs
    values, slacks = _chain_summary(problem, view, best[0])
    point = FrontPoint(None if level is None else float(level), best[0].tolist(), values, slacks, best[2], 0)
    return point, n_evals, runs


def _scan_starts(scan_u: torch.Tensor, scan_values: torch.Tensor, scan_slacks: torch.Tensor, scan_failed: torch.Tensor,
                 minimise: int, constrain: int | None, level: float | None, k: int,
                 min_dist: float) -> list[tuple[str, np.ndarray]]:
    """The ``k`` best distinct scan points for the level (feasible ones first, by objective)."""
    if k <= 0:
        return []
    slacks = scan_slacks
    if constrain is not None:
        slacks = torch.cat([slacks, ((level - scan_values[:, constrain]) / max(abs(level), 1e-300)).unsqueeze(-1)], -1)
    idx = select_starts(scan_u, scan_values[:, minimise], slacks, scan_failed, k, min_dist)
    return [(f"scan {i}", scan_u[i].numpy()) for i in idx]


def reference_point_of(front: np.ndarray, scale: float = 0.1) -> list[float]:
    """The hypervolume reference point of a minimised front ``p x k``: BoTorch's
    ``infer_reference_point`` (nadir + ``scale`` x range in each objective), here for minimisation."""
    from botorch.utils.multi_objective.hypervolume import infer_reference_point

    Y = -torch.as_tensor(front, dtype=torch.float64)
    return (-infer_reference_point(Y, scale=scale)).tolist()


def front_hypervolumes(front: np.ndarray, reference: Sequence[float]) -> dict[str, float]:
    """The hypervolumes of a two-objective minimised front ``p x 2`` (``p`` points of a continuous
    front, sorted or not) w.r.t. ``reference``:

    * ``points``: the exact area the points dominate (a lower bound on the continuous front's);
    * ``upper``: an upper bound (between two neighbouring points, the front taken at the better
      one's first objective);
    * ``trapezoid``: the trapezoid estimate of the area the continuous front dominates, and
      ``trapezoid_half`` the same from every other point (NaN unless ``p`` is odd and >= 5);
    * ``hypervolume``: the best estimate: Richardson's ``trapezoid + (trapezoid - trapezoid_half)
      / 3`` (Simpson's rule) where the points are evenly spaced in the second objective and the
      trapezoid rule is seen to converge at second order (``p = 4 j + 1 >= 9``: the differences
      from every fourth point to every other point and from every other point to all of them
      have a ratio within [3, 5]; a front with a kink, where the active constraints change, does
      not), else ``trapezoid``.
    """
    from wingbo.optim.pareto import hypervolume

    F = np.asarray(front, dtype=np.float64)
    F = F[np.argsort(F[:, 1])]  # ascending in the constrained objective: the first descends
    r0, r1 = float(reference[0]), float(reference[1])
    points = hypervolume(torch.as_tensor(F), reference)

    def trapezoid_of(a: np.ndarray, b: np.ndarray) -> float:
        tail = (r1 - b[-1]) * (r0 - a[-1])  # beyond the last point the front is flat
        return float(np.sum(np.diff(b) * (r0 - 0.5 * (a[:-1] + a[1:]))) + tail)

    a, b = F[:, 0], F[:, 1]
    widths = np.diff(b)
    upper = float(np.sum(widths * (r0 - a[1:])) + (r1 - b[-1]) * (r0 - a[-1]))
    trapezoid = trapezoid_of(a, b)
    half, estimate = math.nan, trapezoid
    if len(F) >= 5 and len(F) % 2 == 1:
        half = trapezoid_of(a[::2], b[::2])
        even = np.allclose(widths, widths.mean(), rtol=1e-4, atol=0)
        if even and len(F) >= 9 and len(F) % 4 == 1:
            quarter = trapezoid_of(a[::4], b[::4])
            ratio = (half - quarter) / (trapezoid - half) if trapezoid != half else math.inf
            if 3.0 <= ratio <= 5.0:
                estimate = trapezoid + (trapezoid - half) / 3.0
    return {"hypervolume": estimate, "points": points, "upper": upper, "trapezoid": trapezoid,
            "trapezoid_half": half}


def best_subset_hypervolume(front: np.ndarray, reference: Sequence[float], ks: Sequence[int],
                            n_grid: int = 1200) -> dict[int, float]:
    """The most hypervolume (w.r.t. ``reference``) that ``k`` points of a continuous two-objective
    front can dominate, for each ``k`` in ``ks``: the front ``p x 2`` (minimised, sorted or not) is
    interpolated monotonically (``scipy.interpolate.PchipInterpolator`` of the first objective
    over the second) on ``n_grid`` evenly spaced values of the second objective, and the best
    ``k`` of them are chosen by dynamic programming (exact on the grid, O(k n_grid^2)). What a
    finite set of designs can reach at most: the continuous front's hypervolume is its limit."""
    from scipy.interpolate import PchipInterpolator

    F = np.asarray(front, dtype=np.float64)
    F = F[np.argsort(F[:, 1])]
    r0, r1 = float(reference[0]), float(reference[1])
    b = np.linspace(F[0, 1], F[-1, 1], n_grid)
    a = PchipInterpolator(F[:, 1], F[:, 0])(b)
    gain = np.maximum(r0 - a, 0.0)
    # value[j]: the best area of a staircase whose first (smallest-b) point is j, with the points
    # still to choose; the last point's step runs to the reference
    value = gain * (r1 - b)
    out: dict[int, float] = {}
    later = np.triu(np.ones((n_grid, n_grid), dtype=bool), 1)  # later[j, i]: i after j
    step = gain[:, None] * (b[None, :] - b[:, None])  # step[j, i]: j's area up to i's b
    for k in range(1, max(ks) + 1):
        if k > 1:
            value = np.where(later, step + value[None, :], -np.inf).max(1)
        if k in ks:
            out[k] = float(value.max())
    return out


def epsilon_constraint_front(problem: Problem, minimise: int = 0, constrain: int = 1, n_levels: int = 41,
                             n_sobol: int = 1024, n_starts: int = 2, multistart_every: int = 1, seed: int = 0,
                             maxiter: int = 300, ftol: float = 1e-12, margin: float = 1e-9, max_evals: int = 600,
                             min_start_distance: float = 0.05, reference_scale: float = 0.1,
                             extra_starts: Sequence[Sequence[float]] = (),
                             progress: Callable[[str], None] | None = None) -> EpsilonFront:
    """The Pareto front of objectives ``minimise`` and ``constrain`` of ``problem`` (see the module
    docstring). ``n_starts`` scan starts at every ``multistart_every``-th level (and always at the
    anchors, with twice as many); ``maxiter``, ``ftol``, ``margin``, ``max_evals``: each SLSQP
    chain's. ``extra_starts``: unit-cube points added to the starts of the ``min f_m`` anchor (a
    known one-objective optimum). Raises RuntimeError when no feasible point is found."""
    if problem.n_objectives < 2:
        raise ValueError(f"{problem.name}: the front needs a multi-objective problem")
    if n_levels < 2:
        raise ValueError(f"n_levels must be >= 2, got {n_levels}")
    t0 = time.perf_counter()
    say = progress or (lambda s: None)
    names = list(problem.objective_names)
    scan_u = sobol(n_sobol, problem.dim, seed=seed)
    scan = problem.evaluate(scan_u)
    scan_values, n_total = scan.objective_values, n_sobol
    chain = dict(maxiter=maxiter, ftol=ftol, margin=margin, max_evals=max_evals)

    def starts_at(obj: int, con: int | None, level: float | None, k: int):
        return _scan_starts(scan_u, scan_values, scan.slacks, scan.failed, obj, con, level, k, min_start_distance)

    anchors: dict[str, Any] = {}
    lo, ne, runs = solve_level(problem, constrain, None, None, starts_at(constrain, None, None, 2 * n_starts), **chain)
    n_total += ne
    extra = [(f"given {j}", np.asarray(x, dtype=np.float64)) for j, x in enumerate(extra_starts)]
    hi, ne, runs_hi = solve_level(problem, minimise, None, None,
                                  extra + starts_at(minimise, None, None, 2 * n_starts), **chain)
    n_total += ne
    if lo is None or hi is None:
        raise RuntimeError(f"{problem.name}: no start reached a feasible point")
    # the lexicographic minimiser: the least f_c among the points (a hair from) min f_m
    best_m = hi.objectives[minimise]
    lex, ne, _ = solve_level(problem, constrain, minimise, best_m + 1e-7 * max(abs(best_m), 1e-300),
                             [("anchor", np.asarray(hi.u))], **chain)
    n_total += ne
    if lex is not None and lex.objectives[constrain] < hi.objectives[constrain]:
        hi = FrontPoint(None, lex.u, lex.objectives, lex.slacks, "lexicographic", 0)
    level_min, level_max = lo.objectives[constrain], hi.objectives[constrain]
    anchors = {"min_" + names[constrain]: {**asdict(lo), "chains": runs},
               "min_" + names[minimise]: {**asdict(hi), "chains": runs_hi}}
    say(f"anchors: min {names[constrain]} = {level_min:.10g}; min {names[minimise]} = "
        f"{hi.objectives[minimise]:.10g} at {names[constrain]} = {level_max:.10g} ({n_total} evaluations)")
    # the lowest level a hair above the minimum, so that its feasible set has an interior
    levels = np.linspace(level_min, level_max, n_levels)
    levels[0] = level_min + 1e-7 * max(abs(level_min), 1e-300)
    best: list[FrontPoint | None] = [None] * n_levels
    spent = [0] * n_levels

    def consider(i: int, point: FrontPoint | None, ne: int) -> None:
        spent[i] += ne
        if point is not None and (best[i] is None or point.objectives[minimise] < best[i].objectives[minimise]):
            best[i] = point

    # sweep down from the minimiser of f_m (continuation + scan starts), then up (continuation)
    prev = np.asarray(hi.u)
    for i in range(n_levels - 1, -1, -1):
        starts = [("continuation-down", prev)]
        if (n_levels - 1 - i) % multistart_every == 0:
            starts += starts_at(minimise, constrain, float(levels[i]), n_starts)
        if i == 0:
            starts.append(("anchor", np.asarray(lo.u)))
        point, ne, _ = solve_level(problem, minimise, constrain, float(levels[i]), starts, **chain)
        consider(i, point, ne)
        n_total += ne
        if best[i] is not None:
            prev = np.asarray(best[i].u)
        say(f"level {i}: {names[constrain]} <= {levels[i]:.8g}: {names[minimise]} = "
            f"{best[i].objectives[minimise] if best[i] else float('nan'):.10g} ({ne} evaluations)")
    for i in range(1, n_levels):
        if best[i - 1] is None:
            continue
        point, ne, _ = solve_level(problem, minimise, constrain, float(levels[i]),
                                   [("continuation-up", np.asarray(best[i - 1].u))], **chain)
        before = best[i].objectives[minimise] if best[i] else math.inf
        consider(i, point, ne)
        n_total += ne
        if best[i] is not None and best[i].objectives[minimise] < before:
            say(f"level {i}: the upward sweep improves {names[minimise]} to {best[i].objectives[minimise]:.10g} "
                f"(from {before:.10g})")
    points = [p for p in best if p is not None]
    for i, p in enumerate(best):
        if p is not None:
            p.evaluations = spent[i]
    front = np.array([[p.objectives[minimise], p.objectives[constrain]] for p in points])
    ref = reference_point_of(front, reference_scale)
    hv = front_hypervolumes(front, ref)
    settings = {"n_levels": n_levels, "n_sobol": n_sobol, "n_starts": n_starts, "multistart_every": multistart_every,
                "seed": seed, "maxiter": maxiter, "ftol": ftol, "margin": margin, "max_evals": max_evals,
                "min_start_distance": min_start_distance, "reference_scale": reference_scale}
    return EpsilonFront(minimise, constrain, names, points, ref, hv["hypervolume"], hv["points"], hv["upper"],
                        hv["trapezoid"], anchors, settings, n_total, time.perf_counter() - t0)


def check_levels(problem: Problem, front: EpsilonFront, indices: Sequence[int], seed: int = 1, n_sobol: int = 1024,
                 n_starts: int = 4, **chain: Any) -> list[dict[str, Any]]:
    """Re-solve the front's levels ``indices`` from other starts only (a scan of another
    ``seed``, no continuation): per level its value on the front, the re-solved value and their
    relative difference (positive: the front's point is better)."""
    scan_u = sobol(n_sobol, problem.dim, seed=seed)
    scan = problem.evaluate(scan_u)
    out = []
    for i in indices:
        p = front.points[i]
        starts = _scan_starts(scan_u, scan.objective_values, scan.slacks, scan.failed, front.minimise,
                              front.constrain, p.level, n_starts, 0.05)
        again, ne, runs = solve_level(problem, front.minimise, front.constrain, p.level, starts, **chain)
        value = p.objectives[front.minimise]
        other = again.objectives[front.minimise] if again is not None else math.nan
        out.append({"index": int(i), "level": p.level, "front": value, "resolved": other,
                    "relative_difference": other / value - 1.0, "evaluations": ne,
                    "chains": [r["objective"] for r in runs]})
    return out
