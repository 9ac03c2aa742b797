"""The high-budget reference optimiser: multi-start SLSQP on the evaluator's own gradients.

Two entry points, both on ``wingbo.optim.slsqp``:

* ``ReferenceOptimizer`` (``name = "reference"``): the method in ask/tell form, so the
  runner records every sample. A scrambled Sobol design, then SLSQP chains (``SLSQPChain``,
  replayed on the told points; ``jac=True``, box bounds, the slacks as ``ineq``
  constraints) from the best distinct feasible points of the design (topped up with the
  least-penalised infeasible ones).
* ``find_reference_optimum(problem)``: a plain function, no ask/tell, that finds the
  model's constrained optimum (``multistart_slsqp`` calling ``problem.evaluate(u,
  with_gradients=True)`` directly), cross-checks it with scipy's ``differential_evolution``
  on the penalised objective (a gradient-free, independent method; ``vectorized=True`` uses
  the batched evaluator), and re-evaluates the winner at a finer resolution.
"""

from __future__ import annotations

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
from wingbo.optim.slsqp import GradientMemo, SLSQPChain, direct_chain, multistart_slsqp, point_key, select_starts

__all__ = ["ReferenceOptimizer", "ReferenceConfig", "ReferenceResult", "find_reference_optimum"]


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
    options_source = ReferenceConfig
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
                step = self._chain(i).replay(self.memo, lambda x: point_key(x) in self._pending
                                             or any(point_key(x) == point_key(o) for o in out))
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
            self._pending[point_key(row)] = None
        self.last_ask_info = info
        return u

    def _tell(self, u: Tensor, outcome: Outcome) -> None:
        self.memo.add(u, outcome)
        for row in u.numpy():
            self._pending.pop(point_key(row), None)

    def _extra_state(self) -> dict[str, Any]:
        g = lambda t: None if t is None else t  # noqa: E731
        return {"starts": g(self._starts), "done": list(self._done), "pending": list(self._pending),
                "n_sobol": self._n_sobol, "grads": self.memo.gradient_state(self.data)}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        self._starts = None if state.get("starts") is None else [tuple(s) for s in state["starts"]]
        self._done = list(state.get("done", []))
        self._pending = {k: None for k in state.get("pending", [])}
        self._n_sobol = int(state.get("n_sobol", 0))
        self.memo.load_gradient_state(self.data, state.get("grads"))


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
            polished = direct_chain(fine_problem, x, fine_maxiter, ftol, margin, 4 * fine_maxiter)
            xf, ff, sf = polished.x, polished.objective, polished.slacks
            ne, msg = polished.evaluations, polished.message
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
