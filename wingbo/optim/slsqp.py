"""SLSQP on the evaluator's own gradients, shared by every gradient-based search.

Two ways to run SLSQP (``scipy.optimize.minimize(method="SLSQP", jac=True)``, box bounds
``[0, 1]^d``, the slacks as ``ineq`` constraints):

* In ask/tell form (``SLSQPChain``), for optimisers whose samples the runner records
  (``ReferenceOptimizer``, the polish of ``GradientBayesianOptimizer``). SLSQP is
  deterministic, so a chain is *replayed* from its start point at every ask, on a
  ``GradientMemo`` of every point told so far (value and gradient). The first point it asks
  for that has not been told raises a private exception, which ends the replay; that point
  becomes the next ask. The chain's whole state is therefore its start point and the told
  data, which makes resume trivially exact. A chain ends when SLSQP returns (converged or
  gave up), when a point it needs failed, or after ``max_evals`` distinct points. Replays
  cost only SLSQP's own linear algebra (no evaluations), a few ms per ask.
* Directly (``direct_chain``, ``multistart_slsqp``), calling ``problem.evaluate(u,
  with_gradients=True)`` itself: the reference optimum and the reproduction's best-design
  search.

Conventions. Slacks >= 0 are feasible (our convention and scipy's ``ineq``). SLSQP may end
a hair outside an active constraint (1e-12), which a strict ``slack >= 0`` test calls
infeasible, so the chains ask for ``slack >= margin`` (default 1e-9: a negligible cost in the
objective). The objective is divided by ``|f(x0)|`` so that ``ftol`` is relative. Points are
looked up by their exact float64 bytes (``point_key``).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict, dataclass
from typing import Any, Callable

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.base import ObservedData
from wingbo.problems.base import Outcome, Problem
from wingbo.sampling import sobol

__all__ = ["point_key", "GradientMemo", "NeedEvaluation", "ChainStop", "ChainStep", "SLSQPChain", "select_starts",
           "ChainResult", "direct_chain", "multistart_slsqp", "KKTCheck", "kkt_check"]


# ---------------------------------------------------------------------------------------- memo
def point_key(x: np.ndarray) -> bytes:
    """The exact float64 bytes of a point ``d`` (how memos and pending sets look points up)."""
    return np.ascontiguousarray(x, dtype=np.float64).tobytes()


class ValueMemo:
    """Told values by exact point (``point_key``): ``rows[key] = (objective, slacks m)``, NaN
    where the point failed. What the derivative-free chains replay on (the ``cobyqa`` /
    ``cobyla`` / ``de`` peers, bo's ``local_search``)."""

    def __init__(self, m: int) -> None:
        self.m = m
        self.rows: dict[bytes, tuple[float, np.ndarray]] = {}

    def add(self, u: Tensor, outcome: Outcome) -> None:
        """Memoise told points ``n x d``."""
        obj, sl, failed = outcome.objective.numpy(), outcome.slacks.numpy().reshape(-1, self.m), outcome.failed.numpy()
        for i, x in enumerate(u.numpy()):
            bad = bool(failed[i]) or not math.isfinite(float(obj[i]))
            self.rows[point_key(x)] = (math.nan if bad else float(obj[i]),
                                       np.full(self.m, np.nan) if bad else sl[i].astype(np.float64).copy())

    def rebuild(self, data: ObservedData) -> None:
        """The memo of exactly the points of ``data`` (after a resume)."""
        self.rows.clear()
        if len(data):
            self.add(data.u, Outcome(data.objective, data.slacks, data.failed))


class GradientMemo:
    """Told points with values and gradients, looked up by the exact float64 bytes.

    Rows: ``u`` (d), ``objective`` (float), ``objective_grad`` (d), ``slacks`` (m),
    ``slack_grad`` (m x d), ``failed`` (bool). Rows told without gradients are stored with
    NaN gradients (a chain that reaches one stops, as on a failure).
    """

    def __init__(self, dim: int, m: int) -> None:
        self.dim, self.m = dim, m
        self._rows: dict[bytes, tuple[float, np.ndarray, np.ndarray, np.ndarray, bool]] = {}

    def __len__(self) -> int:
        return len(self._rows)

    def add(self, u: Tensor, outcome: Outcome) -> None:
        """Memoise the ``n x d`` points ``u`` with their outcomes (gradients NaN when absent)."""
        u_np = torch.as_tensor(u, dtype=torch.float64).reshape(-1, self.dim).numpy()
        n = u_np.shape[0]
        og = (outcome.objective_grad.double().numpy() if outcome.objective_grad is not None
              else np.full((n, self.dim), np.nan))
        sg = (outcome.slack_grad.double().numpy().reshape(n, self.m, self.dim) if outcome.slack_grad is not None
              else np.full((n, self.m, self.dim), np.nan))
        obj = outcome.objective.double().numpy()
        sl = outcome.slacks.double().numpy().reshape(n, self.m)
        failed = outcome.failed.numpy()
        for i in range(n):
            bad = bool(failed[i]) or not np.isfinite(obj[i]) or not np.isfinite(sl[i]).all()
            self._rows[point_key(u_np[i])] = (float(obj[i]), og[i].copy(), sl[i].copy(), sg[i].copy(), bad)

    def get(self, x: np.ndarray):
        """``(objective, objective_grad d, slacks m, slack_grad m x d, bad)`` of ``x``, or None."""
        return self._rows.get(point_key(x))

    def __contains__(self, x: np.ndarray) -> bool:
        return point_key(x) in self._rows

    def objective_zero_coordinates(self, min_points: int = 3, points: np.ndarray | None = None) -> list[int]:
        """The coordinates in which the objective's gradient is exactly 0 at every memoised
        point with a finite gradient (at least ``min_points`` of them; else none): where the
        objective is piecewise constant (e.g. rounded), so gradient steps cannot see it.
        ``points`` (``n x d``): only these memoised points (default: all)."""
        rows = (self._rows.values() if points is None
                else [r for r in (self.get(x) for x in np.asarray(points)) if r is not None])
        grads = [og for _obj, og, _sl, _sg, bad in rows if not bad and np.isfinite(og).all()]
        if len(grads) < min_points:
            return []
        return np.flatnonzero((np.stack(grads) == 0).all(axis=0)).tolist()

    def gradient_state(self, data: ObservedData) -> dict[str, Tensor]:
        """The memo's gradients in the order of ``data``'s rows, for a checkpoint:
        ``objective_grad`` ``n x d`` and ``slack_grad`` ``n x m x d`` (NaN where unknown).
        Values are not stored twice: ``data`` holds them."""
        n, d, m = len(data), data.dim, data.m
        og = torch.full((n, d), float("nan"), dtype=torch.float64)
        sg = torch.full((n, m, d), float("nan"), dtype=torch.float64)
        for i in range(n):
            rec = self.get(data.u[i].numpy())
            if rec is not None:
                og[i] = torch.as_tensor(rec[1])
                sg[i] = torch.as_tensor(rec[3])
        return {"objective_grad": og, "slack_grad": sg}

    def load_gradient_state(self, data: ObservedData, grads: dict[str, Tensor] | None) -> None:
        """Rebuild the memo from ``data`` and ``gradient_state``'s output (None: no gradients)."""
        self._rows.clear()
        if len(data) == 0:
            return
        og = grads["objective_grad"] if grads else None
        sg = grads["slack_grad"] if grads else None
        self.add(data.u, Outcome(data.objective, data.slacks, data.failed, objective_grad=og, slack_grad=sg))


# ---------------------------------------------------------------------------------------- ask/tell chain
class NeedEvaluation(Exception):
    """A replayed chain needs the untold point ``x`` (``d``): the replay ends, ``x`` is the ask."""

    def __init__(self, x: np.ndarray) -> None:
        super().__init__("need evaluation")
        self.x = x


class ChainStop(Exception):
    """A replayed chain stops for ``reason`` (``"pending"``: it waits on an asked, untold point)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass
class ChainStep:
    """Result of one replay: ``x`` to evaluate next (``d``), or ``done`` with a reason."""

    x: np.ndarray | None
    done: bool
    reason: str = ""
    n_points: int = 0          # distinct points the chain has visited so far
    best: float = math.nan     # best feasible objective among them
    best_x: np.ndarray | None = None  # where (``d``; None while none is feasible)


@dataclass(frozen=True)
class SLSQPChain:
    """One SLSQP run from ``x0`` (``d`` in the unit cube), replayed on a ``GradientMemo``.

    Objective ``f(x) / |f(x0)|`` (or ``log f`` with ``log_objective`` when ``f > 0``),
    constraints ``slack_j(x) - margin >= 0``, bounds ``[0, 1]^d``; ``maxiter`` and ``ftol``
    as scipy's; ``max_evals`` distinct points at most; ``patience``: stop when the last
    this-many new points did not improve the chain's best feasible objective; ``min_step``:
    stop when SLSQP asks for a new point within this distance (max-norm, unit cube) of one
    the chain has visited (None: never). Such steps come from a line search that has stalled,
    e.g. on an infeasible linearisation: measured on PressureVessel, 30 evaluations at steps
    of 1e-13 to 1e-16, none of them better. ``fixed``: coordinates held at ``x0``'s values
    (SLSQP runs in the others: bo-grad holds the declared step variables).
    ``scale_slacks``: divide each slack by the norm of its gradient at ``x0`` (free
    coordinates), so that SLSQP sees every constraint in unit-cube distance and ``margin`` is
    a distance; slacks of very different sizes otherwise leave SLSQP's steps a hair outside
    the largest one (PressureVessel's volume slack is about 1e6).
    """

    x0: tuple[float, ...]
    maxiter: int = 200
    ftol: float = 1e-10
    margin: float = 1e-9
    max_evals: int = 500
    log_objective: bool = False
    patience: int | None = None
    min_step: float | None = None
    fixed: tuple[int, ...] = ()
    scale_slacks: bool = False

    def replay(self, memo: GradientMemo, pending: Callable[[np.ndarray], bool] = lambda x: False) -> ChainStep:
        """Run SLSQP on the memo until it needs an untold point (returned) or stops.

        ``pending(x)``: whether ``x`` was asked but not told yet; such a point blocks the
        chain (``ChainStep(x=None, done=False, reason="pending")``).
        """
        from scipy.optimize import minimize

        x0 = np.clip(np.asarray(self.x0, dtype=np.float64), 0.0, 1.0)
        free = np.setdiff1d(np.arange(x0.shape[0]), np.asarray(self.fixed, dtype=int))

        def full(z: np.ndarray) -> np.ndarray:  # SLSQP's free coordinates -> the point (d)
            x = x0.copy()
            x[free] = z
            return x

        seen: dict[bytes, tuple[float, bool]] = {}
        seen_points: list[np.ndarray] = []
        scale: list[float] = []
        stall = [math.inf, 0]  # best feasible so far, points since it improved
        best_x: list[np.ndarray | None] = [None]
        slack_unit: list[np.ndarray] = []  # per slack, set at x0 (``scale_slacks``; else ones)

        def lookup(x: np.ndarray):
            x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
            rec = memo.get(x)
            k = point_key(x)
            if rec is None:
                if pending(x):
                    raise ChainStop("pending")
                if len(seen) >= self.max_evals:
                    raise ChainStop("max_evals")
                if self.patience is not None and stall[1] >= self.patience:
                    raise ChainStop("stalled")
                if (self.min_step is not None and seen_points
                        and float(np.abs(np.stack(seen_points) - x).max(axis=1).min()) < self.min_step):
                    raise ChainStop(f"step below {self.min_step:g}")
                raise NeedEvaluation(x.copy())
            obj, og, sl, sg, bad = rec
            if k not in seen:
                seen_points.append(x)
                ok = (not bad) and bool((sl >= 0).all())
                seen[k] = (obj, ok)
                if ok and obj < stall[0]:
                    stall[0], stall[1] = obj, 0
                    best_x[0] = x
                else:
                    stall[1] += 1
            if bad or not np.isfinite(og).all() or not np.isfinite(sg).all():
                raise ChainStop("failed point" if bad else "no gradient")
            if not scale:
                scale.append(max(abs(obj), 1e-300))
                norms = np.linalg.norm(sg[:, free], axis=1) if self.scale_slacks else np.ones(sl.shape[0])
                slack_unit.append(np.where(np.isfinite(norms) & (norms > 0), norms, 1.0))
            return obj, og, sl, sg

        def fun(z):
            obj, og, _, _ = lookup(full(z))
            if self.log_objective and obj > 0:
                return math.log(obj), og[free] / obj
            return obj / scale[0], og[free] / scale[0]

        cons = {"type": "ineq", "fun": lambda z: lookup(full(z))[2] / slack_unit[0] - self.margin,
                "jac": lambda z: lookup(full(z))[3][:, free] / slack_unit[0][:, None]}

        def step(x: np.ndarray | None, done: bool, reason: str) -> ChainStep:
            feas = [v for v, ok in seen.values() if ok]
            return ChainStep(x, done, reason, len(seen), min(feas) if feas else math.nan, best_x[0])

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = minimize(fun, x0[free], jac=True, method="SLSQP", bounds=[(0.0, 1.0)] * free.shape[0],
                               constraints=[cons], options={"maxiter": self.maxiter, "ftol": self.ftol})
        except NeedEvaluation as need:
            return step(need.x, False, "")
        except ChainStop as stop:
            return step(None, stop.reason != "pending", stop.reason)
        return step(None, True, f"slsqp status {res.status}: {res.message}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---------------------------------------------------------------------------------------- starts
def _distinct(u: Tensor, order: Tensor, k: int, min_dist: float, chosen: list[int] | None = None) -> list[int]:
    """``chosen`` extended to up to ``k`` indices from ``order``, all ``min_dist`` apart (inf-norm)."""
    chosen = list(chosen or [])
    if len(chosen) >= k:
        return chosen
    for i in order.tolist():
        if all(float((u[i] - u[j]).abs().max()) >= min_dist for j in chosen):
            chosen.append(i)
        if len(chosen) >= k:
            break
    return chosen


def select_starts(u: Tensor, objective: Tensor, slacks: Tensor, failed: Tensor, k: int,
                  min_dist: float = 0.05, penalized: Tensor | None = None) -> list[int]:
    """Indices of ``k`` start points: the best distinct feasible points by objective, then
    (if too few are feasible) the least infeasible ones (penalised objective when given,
    else total violation).

    u: ``n x d``; objective: ``n``; slacks: ``n x m``; failed: ``n``.
    """
    ok = ~failed & torch.isfinite(objective) & torch.isfinite(slacks).all(-1)
    feas = ok & (slacks >= 0).all(-1) if slacks.shape[-1] else ok
    inf = torch.tensor(float("inf"), dtype=torch.float64)
    f_order = torch.argsort(torch.where(feas, objective, inf))[: int(feas.sum())]
    starts = _distinct(u, f_order, k, min_dist)
    if len(starts) < k:
        if penalized is not None and torch.isfinite(penalized).any():
            score = torch.where(ok & ~feas, penalized, inf)
        else:
            score = torch.where(ok & ~feas, (-slacks).clamp(min=0).sum(-1), inf)
        i_order = torch.argsort(score)[: int((ok & ~feas).sum())]
        starts = _distinct(u, i_order, k, min_dist, starts)
    return starts


# ---------------------------------------------------------------------------------------- direct chain
@dataclass(frozen=True)
class ChainResult:
    """What ``direct_chain`` found.

    x: the best feasible point visited (``d``), or, when none was feasible, the final
    iterate (the start if the chain stopped early); objective, slacks (``m``): at ``x``;
    feasible: whether ``x`` is a visited feasible point; evaluations: points evaluated
    (failed ones included); message: how SLSQP ended.
    """

    x: np.ndarray
    objective: float
    slacks: np.ndarray
    feasible: bool
    evaluations: int
    message: str


def direct_chain(problem: Problem, x0: np.ndarray, maxiter: int = 200, ftol: float = 1e-12,
                 margin: float = 1e-9, max_evals: int = 400) -> ChainResult:
    """SLSQP from ``x0`` (``d``, unit cube) calling ``problem.evaluate(.., with_gradients=True)``
    directly: minimise the objective subject to ``slack >= margin``. The chain stops at a
    failed point or after ``max_evals`` evaluations."""
    from scipy.optimize import minimize

    if max_evals < 1:
        raise ValueError(f"max_evals must be >= 1, got {max_evals}")
    cache: dict[bytes, tuple] = {}
    best: list = [None]

    def ev(x):
        x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
        k = point_key(x)
        if k not in cache:
            if len(cache) >= max_evals:
                raise ChainStop("max_evals")
            o = problem.evaluate(torch.as_tensor(x).reshape(1, -1), with_gradients=True)
            rec = (float(o.objective[0]), o.objective_grad[0].numpy().copy(), o.slacks[0].numpy().copy(),
                   o.slack_grad[0].numpy().copy(), bool(o.failed[0]))
            cache[k] = rec
            if not rec[4] and (rec[2] >= 0).all() and rec[0] < (math.inf if best[0] is None else best[0][1]):
                best[0] = (x.copy(), rec[0], rec[2].copy())
            if rec[4]:
                raise ChainStop("failed point")
        return cache[k]

    msg = ""
    xf = x0
    try:
        scale = max(abs(ev(x0)[0]), 1e-300)
        cons = {"type": "ineq", "fun": lambda x: ev(x)[2] - margin, "jac": lambda x: ev(x)[3]}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(lambda x: (ev(x)[0] / scale, ev(x)[1] / scale), x0, jac=True, method="SLSQP",
                           bounds=[(0.0, 1.0)] * len(x0), constraints=[cons],
                           options={"maxiter": maxiter, "ftol": ftol})
        msg = f"status {res.status}: {res.message}"
        xf = np.clip(res.x, 0.0, 1.0)
    except ChainStop as stop:
        msg = stop.reason
    if best[0] is None:
        rec = cache.get(point_key(np.clip(xf, 0, 1)))
        if rec is None:
            rec = cache[point_key(np.clip(x0, 0, 1))]
        return ChainResult(np.clip(xf, 0, 1), rec[0], rec[2], False, len(cache), msg)
    return ChainResult(best[0][0], best[0][1], best[0][2], True, len(cache), msg)


def multistart_slsqp(problem: Problem, n_sobol: int = 4096, n_starts: int = 20, seed: int = 0,
                     maxiter: int = 300, ftol: float = 1e-12, margin: float = 1e-9, max_evals: int = 2000,
                     min_start_distance: float = 0.05, progress: Callable[[str], None] | None = None
                     ) -> tuple[np.ndarray, float, np.ndarray, list[dict[str, Any]], int]:
    """Multi-start SLSQP: a batched Sobol scan picks ``n_starts`` distinct starts (best
    feasible first, then least penalised), ``direct_chain`` runs from each.

    Returns (x_best ``d``, objective, slacks ``m``, per-start summaries, evaluations).
    Raises RuntimeError when no start reaches a feasible point.
    """
    u = sobol(n_sobol, problem.dim, seed=seed)
    out = problem.evaluate(u)
    idx = select_starts(u, out.objective, out.slacks, out.failed, n_starts, min_start_distance, out.penalized)
    runs: list[dict[str, Any]] = []
    best = None
    n_evals = n_sobol
    for j, i in enumerate(idx):
        t0 = time.perf_counter()
        res = direct_chain(problem, u[i].numpy(), maxiter, ftol, margin, max_evals)
        x, f, s, ne, msg = res.x, res.objective, res.slacks, res.evaluations, res.message
        n_evals += ne
        feas = bool((s >= 0).all())
        runs.append({"start": u[i].tolist(), "start_objective": float(out.objective[i]),
                     "start_feasible": bool(out.feasible[i]), "x": x.tolist(), "objective": f,
                     "slacks": s.tolist(), "feasible": feas, "evaluations": ne, "message": msg,
                     "seconds": time.perf_counter() - t0})
        if progress:
            progress(f"start {j + 1}/{len(idx)}: P={f:.8g} feasible={feas} evals={ne} ({msg})")
        if feas and (best is None or f < best[1]):
            best = (x, f, s)
    if best is None:
        raise RuntimeError("multistart_slsqp: no start reached a feasible point")
    return best[0], best[1], best[2], runs, n_evals


@dataclass(frozen=True)
class KKTCheck:
    """The first-order optimality check of a point (``kkt_check``).

    residual: ||grad f - sum_i lambda_i grad g_i|| / ||grad f|| with lambda >= 0 from
    non-negative least squares over the active constraints and bounds (0 where grad f = 0);
    active_constraints: indices of the slacks at or below the activity tolerance;
    active_bounds: ``(j, "lower" | "upper")`` of the coordinates on a bound; multipliers:
    the lambda of each active constraint, then of each active bound.
    """

    residual: float
    active_constraints: tuple[int, ...]
    active_bounds: tuple[tuple[int, str], ...]
    multipliers: tuple[float, ...]

    def satisfied(self, tol: float) -> bool:
        return math.isfinite(self.residual) and self.residual <= tol

    def describe(self) -> str:
        parts = [f"constraint {i}" for i in self.active_constraints]
        parts += [f"u{j} {side} bound" for j, side in self.active_bounds]
        return f"stationarity residual {self.residual:.1e}; active: {', '.join(parts) or 'none'}"


def kkt_check(x: np.ndarray, objective_grad: np.ndarray, slacks: np.ndarray, slack_grads: np.ndarray,
              active_tol: float = 1e-6, bound_tol: float = 1e-9) -> KKTCheck:
    """KKT stationarity at a feasible unit-cube point ``x`` (``d``) of min f s.t. g(x) >= 0,
    0 <= x <= 1: objective_grad ``d``, slacks ``m``, slack_grads ``m x d`` (all w.r.t. the unit cube).

    Hand-written (a few lines on ``scipy.optimize.nnls``): no library checks the KKT conditions
    of a point given its gradients."""
    from scipy.optimize import nnls

    x, g = np.asarray(x, dtype=np.float64), np.asarray(objective_grad, dtype=np.float64)
    cons = tuple(int(i) for i in np.nonzero(np.asarray(slacks) <= active_tol)[0])
    bounds = tuple([(int(j), "lower") for j in np.nonzero(x <= bound_tol)[0]]
                   + [(int(j), "upper") for j in np.nonzero(x >= 1.0 - bound_tol)[0]])
    columns = [np.asarray(slack_grads[i], dtype=np.float64) for i in cons]
    for j, side in bounds:  # x_j >= 0 has gradient e_j, 1 - x_j >= 0 has gradient -e_j
        e = np.zeros_like(x)
        e[j] = 1.0 if side == "lower" else -1.0
        columns.append(e)
    norm = float(np.linalg.norm(g))
    if not np.isfinite(g).all() or not all(np.isfinite(c).all() for c in columns):
        return KKTCheck(math.inf, cons, bounds, ())
    if norm == 0.0:
        return KKTCheck(0.0, cons, bounds, (0.0,) * len(columns))
    if not columns:
        return KKTCheck(1.0, cons, bounds, ())
    lam, rnorm = nnls(np.stack(columns, axis=1), g)
    return KKTCheck(float(rnorm) / norm, cons, bounds, tuple(float(v) for v in lam))
