"""The high-budget reference optimiser: multi-start SLSQP on the evaluator's own gradients.

Two entry points:

* ``ReferenceOptimizer`` (``name = "reference"``): the same method in ask/tell form, so the
  runner records every sample. A scrambled Sobol design, then SLSQP chains (``jac=True``,
  box bounds, the slacks as ``ineq`` constraints) from the best distinct feasible points of
  the design (topped up with the least-penalised infeasible ones).
* ``find_reference_optimum(problem)``: a plain function, no ask/tell, that finds the
  model's constrained optimum (multi-start SLSQP calling ``problem.evaluate(u,
  with_gradients=True)`` directly), cross-checks it with scipy's ``differential_evolution``
  on the penalised objective (a gradient-free, independent method; ``vectorized=True`` uses
  the batched evaluator), and re-evaluates the winner at a finer resolution.

How SLSQP runs in ask/tell form (``SLSQPChain``). SLSQP is deterministic, so a chain is
*replayed* from its start point at every ask, on a memo of every point told so far (value
and gradient). The first point it asks for that has not been told raises a private
exception, which ends the replay; that point becomes the next ask. The chain's whole state
is therefore its start point and the told data, which makes resume trivially exact. A
chain ends when SLSQP returns (converged or gave up), when a point it needs failed, or
after ``max_evals`` distinct points. Replays cost only SLSQP's own linear algebra (no
evaluations), a few ms per ask.

Conventions. Slacks >= 0 are feasible (our convention and scipy's ``ineq``). SLSQP may end
a hair outside an active constraint (1e-12), which a strict ``slack >= 0`` test calls
infeasible, so the chains ask for ``slack >= margin`` (default 1e-9: a negligible cost in the
objective). The objective is divided by ``|f(x0)|`` so that ``ftol`` is relative.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import numpy as np
import torch
from torch import Tensor

from wingbo.problems.base import KnownConstraint, Outcome, Problem
from wingbo.sampling import sobol
from wingbo.optim.base import Optimizer

__all__ = ["ReferenceOptimizer", "ReferenceConfig", "SLSQPChain", "GradientMemo", "find_reference_optimum",
           "ReferenceResult", "multistart_slsqp"]


# ---------------------------------------------------------------------------------------- memo
def _key(x: np.ndarray) -> bytes:
    return np.ascontiguousarray(x, dtype=np.float64).tobytes()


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
            self._rows[_key(u_np[i])] = (float(obj[i]), og[i].copy(), sl[i].copy(), sg[i].copy(), bad)

    def get(self, x: np.ndarray):
        return self._rows.get(_key(x))

    def __contains__(self, x: np.ndarray) -> bool:
        return _key(x) in self._rows


class _NeedEvaluation(Exception):
    def __init__(self, x: np.ndarray) -> None:
        super().__init__("need evaluation")
        self.x = x


class _ChainStop(Exception):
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


@dataclass(frozen=True)
class SLSQPChain:
    """One SLSQP run from ``x0`` (``d`` in the unit cube), replayed on a ``GradientMemo``.

    Objective ``f(x) / |f(x0)|`` (or ``log f`` with ``log_objective`` when ``f > 0``),
    constraints ``slack_j(x) - margin >= 0``, bounds ``[0, 1]^d``; ``maxiter`` and ``ftol``
    as scipy's; ``max_evals`` distinct points at most; ``patience``: stop when the last
    this-many new points did not improve the chain's best feasible objective.
    """

    x0: tuple[float, ...]
    maxiter: int = 200
    ftol: float = 1e-10
    margin: float = 1e-9
    max_evals: int = 500
    log_objective: bool = False
    patience: int | None = None

    def replay(self, memo: GradientMemo, pending: Callable[[np.ndarray], bool] = lambda x: False) -> ChainStep:
        """Run SLSQP on the memo until it needs an untold point (returned) or stops.

        ``pending(x)``: whether ``x`` was asked but not told yet; such a point blocks the
        chain (``ChainStep(x=None, done=False, reason="pending")``).
        """
        from scipy.optimize import minimize

        x0 = np.clip(np.asarray(self.x0, dtype=np.float64), 0.0, 1.0)
        seen: dict[bytes, tuple[float, bool]] = {}
        scale: list[float] = []
        stall = [math.inf, 0]  # best feasible so far, points since it improved

        def lookup(x: np.ndarray):
            x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
            rec = memo.get(x)
            k = _key(x)
            if rec is None:
                if pending(x):
                    raise _ChainStop("pending")
                if len(seen) >= self.max_evals:
                    raise _ChainStop("max_evals")
                if self.patience is not None and stall[1] >= self.patience:
                    raise _ChainStop("stalled")
                raise _NeedEvaluation(x.copy())
            obj, og, sl, sg, bad = rec
            if k not in seen:
                ok = (not bad) and bool((sl >= 0).all())
                seen[k] = (obj, ok)
                if ok and obj < stall[0]:
                    stall[0], stall[1] = obj, 0
                else:
                    stall[1] += 1
            if bad or not np.isfinite(og).all() or not np.isfinite(sg).all():
                raise _ChainStop("failed point" if bad else "no gradient")
            if not scale:
                scale.append(max(abs(obj), 1e-300))
            return obj, og, sl, sg

        def fun(x):
            obj, og, _, _ = lookup(x)
            if self.log_objective and obj > 0:
                return math.log(obj), og / obj
            return obj / scale[0], og / scale[0]

        cons = {"type": "ineq", "fun": lambda x: lookup(x)[2] - self.margin, "jac": lambda x: lookup(x)[3]}

        def summary() -> tuple[int, float]:
            feas = [v for v, ok in seen.values() if ok]
            return len(seen), (min(feas) if feas else math.nan)

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = minimize(fun, x0, jac=True, method="SLSQP", bounds=[(0.0, 1.0)] * x0.shape[0],
                               constraints=[cons], options={"maxiter": self.maxiter, "ftol": self.ftol})
        except _NeedEvaluation as need:
            n, best = summary()
            return ChainStep(need.x, False, "", n, best)
        except _ChainStop as stop:
            n, best = summary()
            return ChainStep(None, stop.reason != "pending", stop.reason, n, best)
        n, best = summary()
        return ChainStep(None, True, f"slsqp status {res.status}: {res.message}", n, best)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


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


# ---------------------------------------------------------------------------------------- ask/tell
@dataclass(frozen=True)
class ReferenceConfig:
    """Settings of ``ReferenceOptimizer``.

    n_init: Sobol points first (start candidates); n_starts: SLSQP chains; maxiter, ftol,
    margin, max_evals_per_start: per chain (see ``SLSQPChain``); min_start_distance: starts
    at least this far apart (inf-norm, unit cube).
    """

    n_init: int = 256
    n_starts: int = 10
    maxiter: int = 200
    ftol: float = 1e-12
    margin: float = 1e-9
    max_evals_per_start: int = 500
    min_start_distance: float = 0.05
    log_objective: bool = False

    def __post_init__(self) -> None:
        if self.n_init < 1 or self.n_starts < 1 or self.maxiter < 1 or self.max_evals_per_start < 1:
            raise ValueError("n_init, n_starts, maxiter and max_evals_per_start must be >= 1")
        if not (self.ftol > 0 and self.margin >= 0 and self.min_start_distance >= 0):
            raise ValueError("need ftol > 0, margin >= 0, min_start_distance >= 0")


class ReferenceOptimizer(Optimizer):
    """Multi-start SLSQP with the evaluator's autograd gradients, in ask/tell form.

    ``ask`` first returns ``n_init`` scrambled Sobol points; then the next points of the
    SLSQP chains (one chain per start, run in order; ``ask(n)`` advances up to ``n``
    chains at once); when every chain has ended, further Sobol points. ``last_ask_info``:
    ``{"phase": "init" | "slsqp" | "sobol", "chain": i, ...}``.
    """

    name = "reference"
    wants_gradients = True

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0,
                 known_constraints: tuple[KnownConstraint, ...] = (), config: ReferenceConfig | None = None,
                 **options: Any) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints)
        self.cfg = config if config is not None else ReferenceConfig(**options)
        self.memo = GradientMemo(dim, n_constraints)
        self._starts: list[tuple[float, ...]] | None = None
        self._done: list[bool] = []
        self._pending: dict[bytes, None] = {}
        self._n_sobol = 0

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "ReferenceOptimizer":
        allowed = {f for f in ReferenceConfig.__dataclass_fields__}
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise TypeError(f"ReferenceOptimizer got unexpected option(s) {unknown}; its options are {sorted(allowed)}")
        return cls(problem.dim, problem.n_constraints, seed=seed,
                   known_constraints=tuple(problem.known_constraints), **options)

    def config(self) -> dict[str, Any]:
        return {**super().config(), **asdict(self.cfg)}

    def _chain(self, i: int) -> SLSQPChain:
        c = self.cfg
        return SLSQPChain(self._starts[i], c.maxiter, c.ftol, c.margin, c.max_evals_per_start, c.log_objective)

    def _ensure_starts(self) -> None:
        if self._starts is not None or len(self.data) < self.cfg.n_init:
            return
        d = self.data
        idx = select_starts(d.u, d.objective, d.slacks, d.failed, self.cfg.n_starts, self.cfg.min_start_distance,
                            d.penalized)
        self._starts = [tuple(d.u[i].tolist()) for i in idx]
        self._done = [False] * len(self._starts)

    def _ask(self, n: int) -> Tensor:
        out: list[np.ndarray] = []
        info: dict[str, Any] = {}
        n_init_left = self.cfg.n_init - min(self.n_asked, self.cfg.n_init)
        if n_init_left > 0:
            k = min(n, n_init_left)
            out += list(sobol(k, self.dim, seed=self.seed, skip=self.n_asked).numpy())
            info = {"phase": "init"}
        self._ensure_starts()
        if self._starts is not None and len(out) < n:
            chains = []
            for i in range(len(self._starts)):
                if len(out) >= n:
                    break
                if self._done[i]:
                    continue
                step = self._chain(i).replay(self.memo, lambda x: _key(x) in self._pending
                                             or any(_key(x) == _key(o) for o in out))
                if step.done:
                    self._done[i] = True
                    continue
                if step.x is not None:
                    out.append(step.x)
                    chains.append({"chain": i, "chain_points": step.n_points, "chain_best": step.best})
            if chains:
                info = {"phase": "slsqp", **chains[0]} if len(chains) == 1 else {"phase": "slsqp", "chains": chains}
        if len(out) < n:
            k = n - len(out)
            out += list(sobol(k, self.dim, seed=self.seed, skip=self.cfg.n_init + self._n_sobol).numpy())
            self._n_sobol += k
            info = info or {"phase": "sobol"}
        u = torch.as_tensor(np.stack(out), dtype=torch.float64)
        for row in u.numpy():
            self._pending[_key(row)] = None
        self.last_ask_info = info
        return u

    def _tell(self, u: Tensor, outcome: Outcome) -> None:
        self.memo.add(u, outcome)
        for row in u.numpy():
            self._pending.pop(_key(row), None)

    def _extra_state(self) -> dict[str, Any]:
        g = lambda t: None if t is None else t  # noqa: E731
        return {"starts": g(self._starts), "done": list(self._done), "pending": list(self._pending),
                "n_sobol": self._n_sobol, "grads": _grad_state(self.memo, self.data)}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        self._starts = None if state.get("starts") is None else [tuple(s) for s in state["starts"]]
        self._done = list(state.get("done", []))
        self._pending = {k: None for k in state.get("pending", [])}
        self._n_sobol = int(state.get("n_sobol", 0))
        _load_grad_state(self.memo, self.data, state.get("grads"))


def _grad_state(memo: GradientMemo, data) -> dict[str, Tensor]:
    """The memo's gradients in the order of ``data`` (n x d and n x m x d)."""
    n, d, m = len(data), data.dim, data.m
    og = torch.full((n, d), float("nan"), dtype=torch.float64)
    sg = torch.full((n, m, d), float("nan"), dtype=torch.float64)
    for i in range(n):
        rec = memo.get(data.u[i].numpy())
        if rec is not None:
            og[i] = torch.as_tensor(rec[1])
            sg[i] = torch.as_tensor(rec[3])
    return {"objective_grad": og, "slack_grad": sg}


def _load_grad_state(memo: GradientMemo, data, grads: dict[str, Tensor] | None) -> None:
    memo._rows.clear()
    if len(data) == 0:
        return
    og = grads["objective_grad"] if grads else None
    sg = grads["slack_grad"] if grads else None
    memo.add(data.u, Outcome(data.objective, data.slacks, data.failed, objective_grad=og, slack_grad=sg))


# ---------------------------------------------------------------------------------------- plain function
@dataclass
class ReferenceResult:
    """What ``find_reference_optimum`` found (all unit-cube vectors as lists)."""

    u: list[float]
    objective: float
    slacks: list[float]
    starts: list[dict[str, Any]]
    de: dict[str, Any] | None
    fine: dict[str, Any] | None
    settings: dict[str, Any]
    n_evaluations: int
    seconds: float
    extras: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _direct_chain(problem: Problem, x0: np.ndarray, maxiter: int, ftol: float, margin: float,
                  max_evals: int) -> tuple[np.ndarray, float, np.ndarray, int, str]:
    """SLSQP from ``x0`` calling ``problem.evaluate(.., with_gradients=True)`` directly.

    Returns (best feasible x, its objective, its slacks, evaluations, message); x is the
    final iterate if no visited point was feasible.
    """
    from scipy.optimize import minimize

    cache: dict[bytes, tuple] = {}
    best: list = [None]

    def ev(x):
        x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
        k = _key(x)
        if k not in cache:
            if len(cache) >= max_evals:
                raise _ChainStop("max_evals")
            o = problem.evaluate(torch.as_tensor(x).reshape(1, -1), with_gradients=True)
            rec = (float(o.objective[0]), o.objective_grad[0].numpy().copy(), o.slacks[0].numpy().copy(),
                   o.slack_grad[0].numpy().copy(), bool(o.failed[0]))
            cache[k] = rec
            if not rec[4] and (rec[2] >= 0).all() and (best[0] is None or rec[0] < best[0][1]):
                best[0] = (x.copy(), rec[0], rec[2].copy())
            if rec[4]:
                raise _ChainStop("failed point")
        return cache[k]

    scale = max(abs(ev(x0)[0]), 1e-300)
    cons = {"type": "ineq", "fun": lambda x: ev(x)[2] - margin, "jac": lambda x: ev(x)[3]}
    msg = ""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(lambda x: (ev(x)[0] / scale, ev(x)[1] / scale), x0, jac=True, method="SLSQP",
                           bounds=[(0.0, 1.0)] * len(x0), constraints=[cons],
                           options={"maxiter": maxiter, "ftol": ftol})
        msg = f"status {res.status}: {res.message}"
        xf = np.clip(res.x, 0.0, 1.0)
    except _ChainStop as stop:
        msg, xf = stop.reason, x0
    if best[0] is None:
        rec = ev(xf) if _key(np.clip(xf, 0, 1)) in cache else cache[_key(np.clip(x0, 0, 1))]
        return np.clip(xf, 0, 1), rec[0], rec[2], len(cache), msg
    return best[0][0], best[0][1], best[0][2], len(cache), msg


def multistart_slsqp(problem: Problem, n_sobol: int = 4096, n_starts: int = 20, seed: int = 0,
                     maxiter: int = 300, ftol: float = 1e-12, margin: float = 1e-9, max_evals: int = 2000,
                     min_start_distance: float = 0.05, progress: Callable[[str], None] | None = None
                     ) -> tuple[np.ndarray, float, np.ndarray, list[dict[str, Any]], int]:
    """Multi-start SLSQP: a batched Sobol scan picks ``n_starts`` distinct starts (best
    feasible first, then least penalised), SLSQP runs from each.

    Returns (x_best ``d``, objective, slacks ``m``, per-start summaries, evaluations).
    """
    u = sobol(n_sobol, problem.dim, seed=seed)
    out = problem.evaluate(u)
    idx = select_starts(u, out.objective, out.slacks, out.failed, n_starts, min_start_distance, out.penalized)
    runs: list[dict[str, Any]] = []
    best = None
    n_evals = n_sobol
    for j, i in enumerate(idx):
        t0 = time.perf_counter()
        x, f, s, ne, msg = _direct_chain(problem, u[i].numpy(), maxiter, ftol, margin, max_evals)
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


def find_reference_optimum(problem: Problem, n_sobol: int = 4096, n_starts: int = 20, seed: int = 0,
                           maxiter: int = 300, ftol: float = 1e-12, margin: float = 1e-9,
                           max_evals: int = 2000, de: bool = True, de_popsize: int = 40,
                           de_maxiter: int = 2000, de_tol: float = 1e-10, de_seed: int = 0,
                           fine_problem: Problem | None = None, fine_polish: bool = True,
                           fine_maxiter: int = 60, progress: Callable[[str], None] | None = None
                           ) -> ReferenceResult:
    """The constrained optimum of ``problem``, found twice and checked at a finer resolution.

    1. Multi-start SLSQP (``multistart_slsqp``) with the evaluator's autograd gradients.
    2. Independent check: scipy ``differential_evolution`` on the problem's penalised
       objective (``Outcome.penalized``; a quadratic exterior penalty when the problem
       defines none), ``vectorized=True`` (one batched evaluation per generation), no
       gradient polish. Reported as its best point and value and its distance to 1.
    3. ``fine_problem`` (e.g. ``HoverProblem(resolution=Resolution.converged())``): the
       winner re-evaluated there, and (``fine_polish``) SLSQP re-run there from the winner
       so that the optimum at the finer resolution is reported too.

    Returns a ``ReferenceResult`` (vectors in the unit cube).
    """
    t0 = time.perf_counter()
    say = progress or (lambda s: None)
    x, f, s, runs, n_evals = multistart_slsqp(problem, n_sobol, n_starts, seed, maxiter, ftol, margin, max_evals,
                                              progress=progress)
    say(f"multi-start SLSQP: P={f:.10g} after {n_evals} evaluations")
    de_out = None
    if de:
        de_out = _de_check(problem, x, f, de_popsize, de_maxiter, de_tol, de_seed)
        say(f"differential evolution: P={de_out['objective']:.10g} feasible={de_out['feasible']} "
            f"rel. diff {de_out['relative_difference']:+.3e}")
    fine = None
    if fine_problem is not None:
        o = fine_problem.evaluate(torch.as_tensor(x).reshape(1, -1))
        fine = {"objective_at_winner": float(o.objective[0]), "slacks_at_winner": o.slacks[0].tolist(),
                "feasible_at_winner": bool(o.feasible[0]),
                "relative_difference_at_winner": float(o.objective[0]) / f - 1.0}
        say(f"fine resolution at the winner: P={fine['objective_at_winner']:.10g} slacks={fine['slacks_at_winner']}")
        if fine_polish:
            xf, ff, sf, ne, msg = _direct_chain(fine_problem, x, fine_maxiter, ftol, margin, 4 * fine_maxiter)
            fine.update({"polished_u": xf.tolist(), "polished_objective": ff, "polished_slacks": sf.tolist(),
                         "polished_evaluations": ne, "polished_message": msg,
                         "polished_relative_difference": ff / f - 1.0,
                         "polished_max_abs_du": float(np.abs(xf - x).max())})
            say(f"fine resolution, re-polished: P={ff:.10g} ({msg}, {ne} evaluations)")
    settings = {"n_sobol": n_sobol, "n_starts": n_starts, "seed": seed, "maxiter": maxiter, "ftol": ftol,
                "margin": margin, "max_evals": max_evals, "de": de, "de_popsize": de_popsize,
                "de_maxiter": de_maxiter, "de_tol": de_tol, "de_seed": de_seed, "fine_polish": fine_polish,
                "fine_maxiter": fine_maxiter}
    return ReferenceResult(x.tolist(), f, s.tolist(), runs, de_out, fine, settings, n_evals,
                           time.perf_counter() - t0)


def _de_check(problem: Problem, x_ref: np.ndarray, f_ref: float, popsize: int, maxiter: int, tol: float,
              seed: int) -> dict[str, Any]:
    from scipy.optimize import differential_evolution

    n_calls = [0]

    def penalised(xT: np.ndarray) -> np.ndarray:
        X = torch.as_tensor(np.ascontiguousarray(np.atleast_2d(xT.T)), dtype=torch.float64).clamp(0, 1)
        o = problem.evaluate(X)
        n_calls[0] += X.shape[0]
        pen = o.penalized
        if pen is None or not torch.isfinite(pen).any():
            pen = o.objective + 1e3 * o.slacks.clamp(max=0).pow(2).sum(-1)
        pen = torch.where(torch.isfinite(pen), pen, torch.full_like(pen, 1e10))
        return pen.numpy()

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = differential_evolution(penalised, [(0.0, 1.0)] * problem.dim, popsize=popsize, maxiter=maxiter,
                                     tol=tol, atol=0.0, seed=seed, polish=False, vectorized=True,
                                     updating="deferred", init="sobol", mutation=(0.5, 1.0), recombination=0.9)
    o = problem.evaluate(torch.as_tensor(res.x).reshape(1, -1))
    f = float(o.objective[0])
    return {"u": res.x.tolist(), "penalized": float(res.fun), "objective": f, "slacks": o.slacks[0].tolist(),
            "feasible": bool(o.feasible[0]), "relative_difference": f / f_ref - 1.0,
            "max_abs_du": float(np.abs(res.x - x_ref).max()), "generations": int(res.nit),
            "evaluations": n_calls[0], "message": str(res.message), "seconds": time.perf_counter() - t0,
            "popsize": popsize, "maxiter": maxiter, "tol": tol, "seed": seed}
