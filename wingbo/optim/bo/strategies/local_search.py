"""bo's derivative-free local search (``LocalSearch``; docs/bo.md): COBYLA chains from the best feasible
point once the trust region has restarted ``after`` times. A chain takes the asks until it ends; one
that improved the best by over ``rechain`` is followed by another, else the next waits for a later
restart and an unvisited best. A chain (objective over ``|f(x0)|``, slacks over their spread, step
variables held) is replayed on the told values each ask (``slsqp.ValueMemo``): resume needs only its
start and scales. With ``rugged_noise`` (opt-in) a COBYQA chain starts early on a rugged objective."""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import numpy as np
import torch
from botorch.fit import fit_gpytorch_mll
from botorch.models import SingleTaskGP
from botorch.models.transforms import Standardize
from gpytorch.mlls import ExactMarginalLogLikelihood
from scipy.optimize import Bounds, NonlinearConstraint, minimize
from torch import Tensor

from wingbo.optim.base import ObservedData
from wingbo.optim.bo.model import FIT_ERRORS
from wingbo.optim.bo.config import require
from wingbo.optim.bo.strategies.base import AskState, Strategy
from wingbo.optim.slsqp import ChainStop, NeedEvaluation, ValueMemo, point_key

__all__ = ["LocalChain", "LocalSearch", "LocalSearchConfig", "objective_noise_share"]

#: the solvers' final trust-region radius (unit cube): far below any tolerance the suite measures
FINAL_RADIUS = 1e-9
#: the ruggedness test's cadence in told points (each test is a GP fit), and its fit's iterations
RUGGED_TEST_EVERY, RUGGED_FIT_MAXITER = 5, 100


@dataclass(frozen=True)
class LocalSearchConfig:
    solver: str = "cobyla"
    """'cobyla' (linear models: the engineering optima are vertices of their active sets) or 'cobyqa'."""
    after: int = 2
    """The trust region's restarts before the first chain (the first restart comes too early on hover)."""
    radius: float = 1e-3
    """The solver's initial radius (unit cube): a refinement of BO's incumbent, not a new search."""
    max_evals: int = 60
    """Points per chain at most."""
    patience: int = 60
    """End a chain after this many points without a better feasible one (after its first model's)."""
    margin: float = 1e-12
    """Constraints slack / spread >= margin: the solvers approach an active constraint from outside."""
    rechain: float = 1e-3
    """A chain that improved the best by more than this (relative) is followed at once by another."""
    rugged_noise: float | None = None
    """Opt-in (None: off): start a COBYQA chain early when the noise share of the objective reaches this."""
    rugged_after: int = 70
    """Run the ruggedness test from this many told points on (every 5th): before, smooth and rugged overlap."""
    rugged_radius: float = 0.2
    """The rugged chain's initial radius (unit cube): large enough to step over the ripples."""

    def __post_init__(self) -> None:
        require(self.solver in ("cobyla", "cobyqa"), f"solver must be 'cobyla' or 'cobyqa', got {self.solver!r}")
        require(self.after >= 0 and self.max_evals >= 1 and self.patience >= 1,
                "need after >= 0, max_evals >= 1 and patience >= 1")
        require(0 < self.radius < 0.5 and self.margin >= 0 and self.rechain >= 0,
                "need 0 < radius < 0.5, margin >= 0 and rechain >= 0")
        require((self.rugged_noise is None or 0 < self.rugged_noise < 1) and self.rugged_after >= 3
                and 0 < self.rugged_radius < 0.5,
                "need 0 < rugged_noise < 1 (or None), rugged_after >= 3 and 0 < rugged_radius < 0.5")


def objective_noise_share(data: ObservedData) -> float | None:
    """The noise variance, a share of the objective's, of a GP with inferred noise (BoTorch's defaults)
    on the finite objectives: they are deterministic, so this is structure the GP cannot resolve.
    None for fewer than 3 points, a constant objective or a failed fit."""
    y = data.objective
    ok = ~data.failed & torch.isfinite(y)
    if int(ok.sum()) < 3 or float(y[ok].std()) == 0.0:
        return None
    X, Y = data.u[ok].to(torch.float64), y[ok].to(torch.float64).unsqueeze(-1)
    try:
        # a failed fit retries from the priors' samples: seeded, so the share is a function of the data
        with warnings.catch_warnings(), torch.random.fork_rng():
            torch.manual_seed(0)
            warnings.simplefilter("ignore")
            model = SingleTaskGP(X, Y, outcome_transform=Standardize(1))
            fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model),
                             optimizer_kwargs={"options": {"maxiter": RUGGED_FIT_MAXITER}})
        share = float(model.likelihood.noise.detach().reshape(-1)[0])
    except FIT_ERRORS:
        return None
    return share if share == share else None  # NaN: the fit failed without raising


@dataclass
class LocalChain:
    """One chain: its start ``x0`` ``d``, the objective's and slacks' scales there (every replay sees
    the same function), the region's restarts then, ``f(x0)``, solver, radius, and how it ended."""

    x0: tuple[float, ...]
    fscale: float
    spread: tuple[float, ...]
    restarts: int
    f0: float
    radius: float
    solver: str
    done: bool = False
    improved: bool = False
    reason: str = ""
    end: int = -1

    @classmethod
    def start(cls, x0: np.ndarray, data: ObservedData, f0: float, restarts: int, radius: float,
              solver: str) -> "LocalChain":
        """A chain from ``x0``, the slacks' spread taken over the told data."""
        sl = data.slacks[~data.failed & torch.isfinite(data.slacks).all(-1)]
        spread = sl.std(0).clamp(min=1e-12).tolist() if len(sl) > 1 else [1.0] * data.m
        return cls(tuple(x0.tolist()), abs(f0) or 1.0, tuple(float(s) for s in spread), restarts, f0,
                   radius=radius, solver=solver)


@dataclass
class LocalSearch(Strategy):
    """The chains and the memo of told values they replay on."""

    cfg: LocalSearchConfig = field(default_factory=LocalSearchConfig)
    name = "local-search"

    def __post_init__(self) -> None:
        self.memo: ValueMemo | None = None
        self.chains: list[LocalChain] = []
        self.visited: set[bytes] = set()  # every point a chain has asked for
        self.rugged_shares: dict[int, float | None] = {}  # told count -> noise share (a function of the data)

    def wants(self, state: AskState) -> bool:
        return state.opt.cfg.trust_region.trust_region

    def observe(self, opt, u: Tensor, outcome) -> None:
        if opt.cfg.trust_region.trust_region:
            self.memo = self.memo or ValueMemo(opt.n_constraints)
            self.memo.add(u, outcome)

    def _new_chain(self, state: AskState) -> LocalChain | None:
        """A chain from the best feasible point (see the module docstring), or None."""
        cfg, data, restarts = self.cfg, state.data, state.opt.trust_region.restarts
        last = self.chains[-1] if self.chains else None
        rugged = False
        if restarts >= cfg.after:
            radius, solver = cfg.radius, cfg.solver
        elif (cfg.rugged_noise is not None and len(data) >= cfg.rugged_after
              and (len(data) - cfg.rugged_after) % RUGGED_TEST_EVERY == 0):  # the test (a GP fit) comes last
            radius, solver, rugged = cfg.rugged_radius, "cobyqa", True
        else:
            return None
        best = data.best_feasible()
        x0 = None if best is None else data.u[best[0]].numpy()
        if (x0 is None or any(point_key(np.asarray(c.x0)) == point_key(x0) for c in self.chains)
                or (last is not None and not last.improved and (restarts <= last.restarts
                                                                or point_key(x0) in self.visited))
                or (rugged and not self._rugged(data))):
            return None
        return LocalChain.start(x0, data, float(best[1]), restarts, radius, solver)

    def _rugged(self, data: ObservedData) -> bool:
        if len(data) not in self.rugged_shares:
            self.rugged_shares[len(data)] = objective_noise_share(data)
        share = self.rugged_shares[len(data)]
        return share is not None and share >= self.cfg.rugged_noise

    def _replay(self, chain: LocalChain, is_pending: Callable[[np.ndarray], bool],
                free: list[int] | None) -> tuple[np.ndarray | None, str]:
        """Re-run ``chain`` on the memo moving the coordinates ``free`` (None: all): ``(x, "")`` the next
        point to ask, ``(None, reason)`` when it ended or waits (``"pending"``): the solver returned,
        ``max_evals`` points, or ``patience`` without a better one beyond its first model's (d + 1, 2 d + 1)."""
        cfg, memo = self.cfg, self.memo
        n_model_points = 2 * len(chain.x0) + 1 if chain.solver == "cobyqa" else len(chain.x0) + 1
        spread = np.asarray(chain.spread)
        start = point_key(np.asarray(chain.x0))
        seen: dict[bytes, None] = {}  # the chain's told points but its start
        best = [math.inf, 0]  # best feasible objective so far, and the chain's point count then

        def lookup(x: np.ndarray) -> tuple[float, np.ndarray]:
            x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
            key = point_key(x)
            rec = memo.rows.get(key)
            if rec is None:
                if is_pending(x):
                    raise ChainStop("pending")
                if len(seen) >= cfg.max_evals:
                    raise ChainStop("max_evals")
                if len(seen) - max(best[1], n_model_points) >= cfg.patience:
                    raise ChainStop("patience")
                raise NeedEvaluation(x.copy())
            obj, sl = rec
            if key not in seen:  # the start is never in ``seen`` but counts for the best
                if key != start:
                    seen[key] = None
                if math.isfinite(obj) and (sl >= 0).all() and obj < best[0]:
                    best[0], best[1] = obj, len(seen)
            return obj / chain.fscale, sl / spread

        x0 = np.asarray(chain.x0)
        free = list(range(x0.size)) if free is None else free

        def embed(z: np.ndarray) -> np.ndarray:  # the moved coordinates -> the point
            x = x0.copy()
            x[free] = z
            return x
        cons = [NonlinearConstraint(lambda z: lookup(embed(z))[1], cfg.margin, np.inf)] if memo.m else []
        if chain.solver == "cobyqa":
            options = {"maxfev": 10 * cfg.max_evals, "initial_tr_radius": chain.radius,
                       "final_tr_radius": FINAL_RADIUS, "disp": False}
        else:
            options = {"maxiter": 10 * cfg.max_evals, "rhobeg": chain.radius, "tol": FINAL_RADIUS, "disp": False}
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = minimize(lambda z: lookup(embed(z))[0], x0[free], method=chain.solver.upper(),
                               bounds=Bounds(0.0, 1.0), constraints=cons, options=options)
        except NeedEvaluation as need:
            return need.x, ""
        except ChainStop as stop:
            return None, stop.reason
        return None, f"{chain.solver}: {res.message}"

    def propose(self, state: AskState) -> tuple[list[Tensor], list[dict[str, Any]]]:
        """At most one point (a chain's next point depends on the last one's value)."""
        opt = state.opt
        self.memo = self.memo or ValueMemo(opt.n_constraints)
        keys_already = {point_key(a.numpy()) for a in state.already}
        is_pending = lambda x: point_key(x) in opt._pending or point_key(x) in keys_already  # noqa: E731
        free = opt.grid.free if opt.grid else None
        try:
            while True:
                chain = next((c for c in self.chains if not c.done), None)
                if chain is None:
                    chain = self._new_chain(state)
                    if chain is None:
                        return [], []
                    self.chains.append(chain)
                x, reason = self._replay(chain, is_pending, free)
                if x is not None:
                    self.visited.add(point_key(x))
                    return [torch.as_tensor(x, dtype=torch.float64)], [{"phase": "local",
                                                                        "chain": self.chains.index(chain)}]
                if reason == "pending":
                    return [], []
                best = state.data.best_feasible()
                chain.done, chain.reason, chain.end = True, reason, opt.n_told
                chain.improved = best is not None and best[1] < chain.f0 - self.cfg.rechain * chain.fscale
        finally:
            if len(state.data) in self.rugged_shares:
                state.notes["rugged_noise"] = self.rugged_shares[len(state.data)]

    def state_dict(self, data: ObservedData) -> dict[str, Any]:
        """``chains`` and ``visited`` (the memo is rebuilt from the told data)."""
        return {"chains": [asdict(c) for c in self.chains], "visited": sorted(self.visited)}

    def load_state_dict(self, state: dict[str, Any], data: ObservedData) -> None:
        self.chains = [LocalChain(**{**c, "x0": tuple(c["x0"]), "spread": tuple(c["spread"])})
                       for c in state.get("chains", [])]
        self.visited = set(state.get("visited", []))
        self.memo = ValueMemo(data.m)
        self.memo.rebuild(data)
