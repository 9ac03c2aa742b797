"""``cobyqa``, ``cobyla`` (with restarts) and ``de``: scipy's constrained methods in ask/tell form.

scipy's optimisers call the function themselves; they have no ask/tell API (only
``differential_evolution``'s private solver class can be stepped a generation at a time, and
a generation still calls the function). The adapters use the design of
``wingbo.optim.slsqp.SLSQPChain``, which bo-grad's polish and the reference optimiser already
use: scipy's methods are deterministic, so a *chain* (one ``scipy.optimize.minimize`` run from
one start, or one ``differential_evolution`` run with one seed) is re-run from its beginning
at every ask on a memo of every point told so far; the function and constraint callbacks
answer from the memo, and the first point that is not in it raises a private exception that
ends the re-run: that point (for DE, every untold point of the population it was evaluating)
is the next ask. Why this and not a thread that blocks inside the callback: no threads to
start, stop or leak (a run interrupted by Ctrl-C or killed leaves nothing behind), no
library state outside the told data, so the state dict is the base class's data plus a few
counters and resume is exact by construction. What it costs: every ask re-runs the chain's
own arithmetic (no evaluations), milliseconds for DE and COBYLA, tens of milliseconds for
COBYQA at 100 points (measured in the tests' timings and the benchmark's ask seconds).

* ``cobyqa`` / ``cobyla``: ``n_init`` Sobol points, then chain 0 from the best of them
  (feasible first, else the least violation), then restarts from further Sobol points
  whenever a chain ends (converged, or ``maxfev`` points). Constraints:
  ``NonlinearConstraint(slacks, 0, inf)`` (scipy's sign is ours: no conversion), box
  ``[0, 1]^d``. ``ask(n)`` with ``n > 1`` advances up to ``n`` chains at once (the next ones
  start early). A failed point is told as NaN (both methods handle NaN: COBYQA's filter,
  PRIMA's extreme barrier).
* ``de``: ``differential_evolution(vectorized=True, updating="deferred")`` with the
  constraints as ``NonlinearConstraint(slacks, 0, inf)`` (Lampinen's feasibility rules),
  ``rng = seed + restart``, ``init="sobol"``, no polish; ``ask(n)`` hands out the population's
  untold members in order; when DE stops (its tolerance), a restart with the next seed
  follows. A failed point's objective is +inf and its slacks -inf.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from typing import Any, Callable

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.base import Optimizer
from wingbo.optim.slsqp import ValueMemo, point_key, select_starts
from wingbo.problems.base import Outcome, Problem
from wingbo.sampling import sobol

__all__ = ["LocalConfig", "COBYQAOptimizer", "COBYLAOptimizer", "DEConfig", "DEOptimizer"]


class _Need(Exception):
    """Raised inside a replayed chain: ``points`` (``k x d``) are not told yet."""

    def __init__(self, points: np.ndarray) -> None:
        super().__init__("need evaluation")
        self.points = points


class _Memo(ValueMemo):
    """``ValueMemo`` whose lookups raise ``_Need`` for an untold point."""

    def get(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
        rec = self.rows.get(point_key(x))
        if rec is None:
            raise _Need(x.reshape(1, -1).copy())
        return rec


class _ChainPeer(Optimizer):
    """Shared machinery: chains replayed on the memo, started in order, ``ask(n)`` advancing up to
    ``n`` of them. Subclasses define ``_run(chain, memo)`` (re-run chain ``chain``; returns
    normally when it ends, raises ``_Need`` for untold points) and ``_n_init``."""

    n_init_default = 0

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0, known_constraints=()) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints)
        self.memo = _Memo(n_constraints)
        self._n_chains = 0
        self._done: list[bool] = []
        self._n_fill = 0

    @property
    def _n_init(self) -> int:
        return 0

    def _run(self, chain: int) -> None:
        raise NotImplementedError

    def _next_points(self, chain: int) -> np.ndarray | None:
        """The untold points chain ``chain`` needs next (``k x d``), or None once it has ended."""
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self._run(chain)
        except _Need as need:
            return need.points
        return None

    def _ask(self, n: int) -> Tensor:
        out: list[np.ndarray] = []
        info: dict[str, Any] = {}
        left = self._n_init - min(self.n_asked, self._n_init)
        if left > 0:
            k = min(n, left)
            out += list(sobol(k, self.dim, seed=self.seed, skip=self.n_asked).numpy())
            info = {"phase": "init"}
        chains: list[int] = []
        c = 0
        while len(out) < n and self.n_asked + len(out) >= self._n_init:
            if c == self._n_chains:  # start the next chain
                self._n_chains += 1
                self._done.append(False)
            if not self._done[c]:
                pts = self._next_points(c)
                if pts is None:
                    self._done[c] = True
                else:
                    keys = {point_key(x) for x in out}
                    fresh = [x for x in pts if point_key(x) not in keys]
                    out += fresh[: n - len(out)]
                    chains.append(c)
            c += 1
            if c > self._n_chains + n + 1000:  # every chain ends at once: should not happen
                raise RuntimeError(f"{self.name}: no chain proposes a point")
        if chains:
            info = {"phase": self.name, "chain": chains[0]} if len(chains) == 1 else {"phase": self.name,
                                                                                        "chains": chains}
        self.last_ask_info = info
        return torch.as_tensor(np.stack(out[:n]), dtype=torch.float64)

    def _tell(self, u: Tensor, outcome: Outcome) -> None:
        self.memo.add(u, outcome)

    def _extra_state(self) -> dict[str, Any]:
        return {"n_chains": self._n_chains, "done": list(self._done)}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        self._n_chains = int(state["n_chains"])
        self._done = [bool(d) for d in state["done"]]
        self.memo.rebuild(self.data)


# ---------------------------------------------------------------------------------------- COBYQA / COBYLA
@dataclass(frozen=True)
class LocalConfig:
    """Settings of ``cobyqa`` / ``cobyla``.

    n_init: Sobol points before the first chain (None: d + 1); maxfev: points per chain;
    initial_radius / final_radius: the trust-region radii in the unit cube (COBYQA's
    ``initial_tr_radius`` / ``final_tr_radius``, COBYLA's ``rhobeg`` / ``tol``).
    """

    n_init: int | None = None
    maxfev: int = 200
    initial_radius: float = 0.25
    final_radius: float = 1e-6

    def __post_init__(self) -> None:
        if self.n_init is not None and self.n_init < 1:
            raise ValueError(f"n_init must be >= 1, got {self.n_init}")
        if self.maxfev < 2:
            raise ValueError(f"maxfev must be >= 2, got {self.maxfev}")
        if not (0 < self.final_radius < self.initial_radius):
            raise ValueError("need 0 < final_radius < initial_radius")


class _LocalMethod(_ChainPeer):
    options_source = LocalConfig
    method = ""

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0, known_constraints=(),
                 config: LocalConfig | None = None, **options: Any) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints)
        self.cfg = config if config is not None else LocalConfig(**options)

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any):
        return cls(problem.dim, problem.n_constraints, seed=seed, **options)

    def config(self) -> dict[str, Any]:
        import scipy

        return {**super().config(), **asdict(self.cfg), "scipy": scipy.__version__}

    @property
    def _n_init(self) -> int:
        return self.cfg.n_init if self.cfg.n_init is not None else self.dim + 1

    def _start(self, chain: int) -> np.ndarray:
        """Chain 0 starts at the best initial point; chain k > 0 at Sobol point n_init + k - 1."""
        if chain == 0:
            d, k = self.data, self._n_init
            idx = select_starts(d.u[:k], d.objective[:k], d.slacks[:k], d.failed[:k], 1)
            if idx:
                return d.u[idx[0]].numpy().copy()
        return sobol(1, self.dim, seed=self.seed, skip=self._n_init + max(chain - 1, 0)).numpy()[0]

    def _run(self, chain: int) -> None:
        from scipy.optimize import Bounds, NonlinearConstraint, minimize

        memo, c = self.memo, self.cfg
        x0 = self._start(chain)
        cons = [NonlinearConstraint(lambda x: memo.get(x)[1], 0.0, np.inf)] if self.n_constraints else []
        if self.method == "COBYQA":
            options = {"maxfev": c.maxfev, "initial_tr_radius": c.initial_radius,
                       "final_tr_radius": c.final_radius, "disp": False}
        else:
            options = {"maxiter": c.maxfev, "rhobeg": c.initial_radius, "tol": c.final_radius, "disp": False}
        minimize(lambda x: memo.get(x)[0], x0, method=self.method, bounds=Bounds(0.0, 1.0), constraints=cons,
                 options=options)


class COBYQAOptimizer(_LocalMethod):
    """scipy's COBYQA (``minimize(method="COBYQA")``) with restarts; see the module docstring."""

    name = "cobyqa"
    method = "COBYQA"


class COBYLAOptimizer(_LocalMethod):
    """scipy's COBYLA (``minimize(method="COBYLA")``, PRIMA's) with restarts; see the module docstring."""

    name = "cobyla"
    method = "COBYLA"


# ---------------------------------------------------------------------------------------- differential evolution
@dataclass(frozen=True)
class DEConfig:
    """Settings of ``de``: ``popsize`` (scipy's multiplier: popsize x d members; default 5, a
    population that a 100-200 evaluation budget sees a few generations of; scipy's default is
    15), ``mutation``, ``recombination``, ``tol`` (scipy's), ``strategy``."""

    popsize: int = 5
    mutation: tuple[float, float] = (0.5, 1.0)
    recombination: float = 0.7
    tol: float = 0.01
    strategy: str = "best1bin"

    def __post_init__(self) -> None:
        if self.popsize < 1:
            raise ValueError(f"popsize must be >= 1, got {self.popsize}")
        object.__setattr__(self, "mutation", tuple(float(m) for m in self.mutation))


class DEOptimizer(_ChainPeer):
    """scipy's ``differential_evolution`` with constraints, in ask/tell form; see the module docstring."""

    name = "de"
    options_source = DEConfig

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0, known_constraints=(),
                 config: DEConfig | None = None, **options: Any) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints)
        self.cfg = config if config is not None else DEConfig(**options)

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "DEOptimizer":
        return cls(problem.dim, problem.n_constraints, seed=seed, **options)

    def config(self) -> dict[str, Any]:
        import scipy

        cfg = asdict(self.cfg)
        cfg["mutation"] = list(cfg["mutation"])
        return {**super().config(), **cfg, "scipy": scipy.__version__}

    def _values(self, X: np.ndarray, which: Callable[[tuple[float, np.ndarray]], Any]) -> list:
        """``which`` of every point of DE's ``d x S`` (or ``d``) array; ``_Need`` for the untold ones."""
        pts = np.atleast_2d(np.asarray(X, dtype=np.float64).T)
        pts = np.clip(pts, 0.0, 1.0)
        missing = [p for p in pts if point_key(p) not in self.memo.rows]
        if missing:
            uniq = {point_key(p): p for p in missing}
            raise _Need(np.stack(list(uniq.values())))
        return [which(self.memo.rows[point_key(p)]) for p in pts]

    def _run(self, chain: int) -> None:
        from scipy.optimize import NonlinearConstraint, differential_evolution

        def fun(X):
            return np.array(self._values(X, lambda r: math.inf if math.isnan(r[0]) else r[0]))

        def cons(X):
            vals = np.array(self._values(X, lambda r: np.where(np.isnan(r[1]), -np.inf, r[1]))).T
            return vals if np.ndim(X) > 1 else vals[:, 0]

        c = self.cfg
        constraints = [NonlinearConstraint(cons, 0.0, np.inf)] if self.n_constraints else []
        differential_evolution(fun, [(0.0, 1.0)] * self.dim, strategy=c.strategy, popsize=c.popsize,
                               mutation=c.mutation, recombination=c.recombination, tol=c.tol, maxiter=100000,
                               rng=self.seed + chain, polish=False, init="sobol", vectorized=True,
                               updating="deferred", constraints=constraints)
