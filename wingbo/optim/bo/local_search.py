"""bo's derivative-free local search (``BOConfig.local_search``: ``"cobyla"``, the default, or
``"cobyqa"``; ``"none"`` turns it off).

Once BO's trust region has restarted ``local_search_after`` times (its local search has
converged where it is: the region fell below ``tr_length_min`` around the incumbent), a
*chain* of the scipy solver starts from the best feasible point and takes the asks until it
ends. A chain that improved the best by more than ``local_search_rechain`` (relative) is followed at
once by another from its best (the solver restarted there with a fresh interpolation set around
it); otherwise BO resumes, and a new
chain starts at a later restart only from a best feasible point that no chain has visited (so
from a point BO found after the last chain). No chain runs without a trust region.

*Descent chains* (``local_search_length``, opt-in): before that restart, a chain also starts once
the region's side is at most ``local_search_length``, with solver ``local_search_length_solver``
from an initial radius ``local_search_length_radius`` x the side: a large-radius model of the
objective for rugged problems whose GP cannot resolve their ripples (Ackley-10); each chain keeps
its solver and radius (``LocalChain``), so replay and resume see the same chain.

*Rugged chains* (``local_search_rugged_noise``, on by default; ``wingbo.optim.bo.ruggedness``):
before that restart, from ``local_search_rugged_after`` told points on, every ``RUGGED_TEST_EVERY``-th
told point while no chain runs, a GP with an inferred noise is fitted to the objective; when
that noise holds at least ``local_search_rugged_noise`` of its variance, a COBYQA chain starts at
radius ``local_search_rugged_radius``: a descent chain whose start the data decide (Ackley-10),
not the region's side.

*Wide chains* (``local_search_wide_radius``, opt-in): each restart's first chain starts at that
radius instead (and takes at most ``local_search_wide_max_evals`` points, when set), and when it
ends a chain at ``local_search_radius`` starts at once from the best feasible point, also when
that is the wide chain's own start (``LocalChain.wide``).

*Cell searches* (``local_search_cells``, on by default; ``wingbo.optim.bo.cell_search``): where a
chain's first points show that the objective rounds a coordinate (its start moved in that
coordinate alone, the objective exactly the same), the chain ends and a search moves the best
point into the next, cheaper rounding cell (``LocalChain.cell``, ``direction``); a move that paid
is followed by the next cell, then a chain at ``local_search_radius`` from the best point.

Why a model-based local solver after BO: bo's GPs carry a fixed noise (``fixed_noise``, 1e-6
of each output's variance), so their constrained optimum resolves an active constraint only to
a fraction of the slack's spread, and bo's end points sit that far inside it (speed-reducer: the
two active stress constraints at slack 3e-3 and 2e-4 at evaluation 100, 3.4e-5 % above the
optimum, where egobox's interpolating Kriging reaches 6e-9 %). The solvers' models interpolate
the told values exactly and converge onto the active set; no GP can be made to do that without
the interpolating fits that cost bo elsewhere (``infer_noise``, ``endgame_noise``: screens
31-33, 57). COBYLA's linear models need d + 1 points and fit optima that are vertices of their
active sets (the engineering problems'); COBYQA's quadratic ones need 2 d + 1 and stalled outside
the string's steep deflection constraint. Measured: ``BOConfig``'s docstring and docs/results_log.md
(2026-12-17 night, screens 60-64).

A chain is the solver (``scipy.optimize.minimize(method="COBYLA" | "COBYQA")``) on the objective
divided by ``|f(x0)|`` and the slacks divided by their spread over the told points when the chain
started (the std of each slack: bare slacks span 1e-6 to 1e5 on welded-beam, and the solvers'
merit functions weigh constraints by their units), constraints ``slack / spread >=
local_search_margin``, box ``[0, 1]^d``, initial radius ``local_search_radius``, final radius
1e-9. It is replayed from its start at each ask on a memo of the told values, as the ``cobyla``
and ``cobyqa`` peers and bo-grad's SLSQP chains are (``wingbo.optim.peers.scipy_methods``): the
first untold point it asks for is the ask, so resume needs no state beyond the chain's start and
scales. It ends when the solver returns, after ``local_search_max_evals`` points, or after
``local_search_patience`` points without a better feasible one beyond the solver's first d + 1
(COBYLA) or 2 d + 1 (COBYQA): the interpolation set it builds before its first model step.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from typing import Any, Callable, Container

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.base import ObservedData
from wingbo.optim.bo.cell_search import edge_probe, plateaus
from wingbo.optim.bo.config import BOConfig
from wingbo.optim.bo.ruggedness import objective_noise_share
from wingbo.optim.slsqp import ChainStop, NeedEvaluation, ValueMemo, point_key
from wingbo.problems.base import Outcome

__all__ = ["LocalChain", "LocalSearch"]

#: the solvers' final trust-region radius (unit cube): far below any tolerance the suite measures
FINAL_RADIUS = 1e-9
#: the ruggedness test's cadence in told points: each test is a GP fit (0.1-1 s), and a chain
#: that starts up to 4 points later loses little
RUGGED_TEST_EVERY = 5


@dataclass
class LocalChain:
    """One chain: its start ``x0`` (``d``), the objective's and each slack's scale fixed at
    its start (``fscale``, ``spread``: the replay must see the same function each time), whether
    it ended, why, and ``n_told`` when it did."""

    x0: tuple[float, ...]
    fscale: float
    spread: tuple[float, ...]
    restarts: int = 0  # the trust region's restarts when it started
    f0: float = math.nan  # the objective at x0
    radius: float = math.nan  # the solver's initial radius (NaN: local_search_radius; records before it)
    solver: str = ""  # "cobyla" or "cobyqa" ("": local_search; records before it)
    wide: bool = False  # a restart's first chain at local_search_wide_radius (a fine one follows)
    cell: int = -1  # a cell search's quantised coordinate (``cell_search``; -1: a plain chain)
    direction: int = 0  # the cell search's side in it (+1 / -1)
    done: bool = False
    improved: bool = False  # it ended below f0 by more than local_search_rechain (relative)
    reason: str = ""
    end: int = -1


class LocalSearch:
    """The local-search chains and the memo of told values they replay on.

    Args:
        dim, n_constraints: of the problem.
        cfg: the optimiser's ``BOConfig`` (``local_search*`` settings).
    """

    def __init__(self, dim: int, n_constraints: int, cfg: BOConfig) -> None:
        self.dim, self.m, self.cfg = dim, n_constraints, cfg
        self.memo = ValueMemo(n_constraints)
        self.chains: list[LocalChain] = []
        self.visited: set[bytes] = set()  # every point a chain has asked for
        # the ruggedness test's noise share per told count (None: no fit); a function of the data,
        # so not in the state: a resumed run refits what it needs
        self.rugged_shares: dict[int, float | None] = {}

    @property
    def active(self) -> bool:
        """Whether chains may run: a solver is set and BO has a trust region (whose restarts
        start them; without one there is no such signal, and no chain runs)."""
        return self.cfg.local_search != "none" and self.cfg.trust_region

    def solver(self, chain: LocalChain) -> str:
        """The chain's scipy solver, ``"cobyla"`` or ``"cobyqa"``."""
        return chain.solver or self.cfg.local_search

    def n_model_points(self, solver: str) -> int:
        """The points ``solver`` evaluates to build its first model, before its first model step:
        COBYQA's quadratic interpolation set (2 d + 1), COBYLA's linear one (d + 1)."""
        return 2 * self.dim + 1 if solver == "cobyqa" else self.dim + 1

    def tell(self, u: Tensor, outcome: Outcome) -> None:
        """Memoise told points ``n x d`` (only with the local search on)."""
        if self.active:
            self.memo.add(u, outcome)

    def _new_chain(self, data: ObservedData, restarts: int, length: float) -> LocalChain | None:
        """A chain from the best feasible point, or None when there is none or a chain started
        there. After a chain that improved, the next starts at once from its best point (the solver
        restarted there builds a fresh interpolation set around it); otherwise only after a
        later restart of the trust region, and not from a point a chain visited (BO has to have
        found it). Before the ``local_search_after``-th restart a chain starts only once the
        region's side ``length`` is at most ``local_search_length`` (when set), at initial radius
        ``local_search_length_radius * length``, or on a turn of the ruggedness test
        (``_rugged_turn``) that finds the objective rugged: COBYQA at ``local_search_rugged_radius``."""
        cfg = self.cfg
        last = self.chains[-1] if self.chains else None
        # after a wide chain or a cell search, a fine chain at once; otherwise a restart's first is wide
        fine_next = last is not None and (last.wide or last.cell >= 0) and last.done
        wide = rugged = False
        if restarts >= cfg.local_search_after:
            wide = (cfg.local_search_wide_radius is not None and not fine_next
                    and not (last is not None and last.improved))
            radius, solver = (cfg.local_search_wide_radius if wide else cfg.local_search_radius), cfg.local_search
        elif cfg.local_search_length is not None and length <= cfg.local_search_length:
            radius = min(cfg.local_search_length_radius * length, 0.49)
            solver = cfg.local_search_length_solver or cfg.local_search
        elif self._rugged_turn(data):  # the test itself (a GP fit) waits for the cheap checks below
            # COBYQA: its quadratic models see the bowl under the ripples (COBYLA's linear ones: no)
            radius, solver, rugged = cfg.local_search_rugged_radius, "cobyqa", True
        else:
            return None
        best = data.best_feasible()
        if best is None:
            return None
        x0 = data.u[best[0]].numpy()
        # one chain per start point (a wide chain's start may also start its fine follow-up)
        after_cell = fine_next and last.cell >= 0  # then also from the interrupted chain's start
        if any(point_key(np.asarray(c.x0)) == point_key(x0) and not (fine_next and (c.wide or after_cell))
               for c in self.chains):
            return None
        if (last is not None and not last.improved and not fine_next
                and (restarts <= last.restarts or point_key(x0) in self.visited)):
            return None
        if rugged and not self._rugged(data):
            return None
        ok = ~data.failed & torch.isfinite(data.slacks).all(-1)
        sl = data.slacks[ok]
        spread = sl.std(0).clamp(min=1e-12).tolist() if len(sl) > 1 else [1.0] * data.m
        fscale = abs(float(best[1])) or 1.0
        return LocalChain(tuple(x0.tolist()), fscale, tuple(float(s) for s in spread), restarts, float(best[1]),
                          radius=radius, solver=solver, wide=wide)

    def _rugged_turn(self, data: ObservedData) -> bool:
        """Whether the ruggedness test is due at this many told points: from
        ``local_search_rugged_after`` on, every ``RUGGED_TEST_EVERY``-th."""
        n, after = len(data), self.cfg.local_search_rugged_after
        return (self.cfg.local_search_rugged_noise is not None and n >= after
                and (n - after) % RUGGED_TEST_EVERY == 0)

    def _rugged(self, data: ObservedData) -> bool:
        """The ruggedness test at this many told points (``objective_noise_share`` >=
        ``local_search_rugged_noise``); each count's share is fitted once and kept in
        ``rugged_shares`` (the ask info reports the last one)."""
        n = len(data)
        if n not in self.rugged_shares:
            self.rugged_shares[n] = objective_noise_share(data)
        share = self.rugged_shares[n]
        return share is not None and share >= self.cfg.local_search_rugged_noise

    def _replay(self, chain: LocalChain, is_pending: Callable[[np.ndarray], bool]) -> tuple[np.ndarray | None, str]:
        """Re-run ``chain`` on the memo: ``(x, "")`` for the next point to ask, ``(None, reason)``
        when it ended, ``(None, "pending")`` while it waits on an asked point."""
        from scipy.optimize import Bounds, NonlinearConstraint, minimize

        cfg = self.cfg
        radius = chain.radius if math.isfinite(chain.radius) else cfg.local_search_radius
        solver = self.solver(chain)
        n_model_points = self.n_model_points(solver)
        spread = np.asarray(chain.spread)
        max_evals = cfg.local_search_max_evals
        if chain.wide and cfg.local_search_wide_max_evals is not None:
            max_evals = cfg.local_search_wide_max_evals
        start = point_key(np.asarray(chain.x0))
        seen: dict[bytes, None] = {}  # the chain's told points but its start
        best = [math.inf, 0]  # best feasible objective so far, and the chain's point count then
        # a cell search, after its probe: the probe's points, the edge point's total violation and the
        # least of its solver's points (``_replay``'s futility stop)
        watch = {"n_probe": -1, "v_edge": math.inf, "v_min": math.inf}

        def violation(sl: np.ndarray) -> float:
            return float(np.clip(-sl / spread, 0.0, None).sum()) if np.isfinite(sl).all() else math.inf

        def lookup(x: np.ndarray) -> tuple[float, np.ndarray]:
            x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
            key = point_key(x)
            rec = self.memo.rows.get(key)
            if rec is None:
                if is_pending(x):
                    raise ChainStop("pending")
                if len(seen) >= max_evals:
                    raise ChainStop("max_evals")
                # the solver's first points build its interpolation set: patience after them
                if len(seen) - max(best[1], n_model_points) >= cfg.local_search_patience:
                    raise ChainStop("patience")
                if (watch["n_probe"] >= 0 and len(seen) - n_model_points >= cfg.local_search_cell_patience
                        and best[1] <= watch["n_probe"] and watch["v_min"] > 0.5 * watch["v_edge"]):
                    raise ChainStop("cell: no feasible point in reach")
                raise NeedEvaluation(x.copy())
            obj, sl = rec
            if key not in seen:  # the start is never in ``seen`` but counts for the best
                if key != start:
                    seen[key] = None
                    if watch["n_probe"] >= 0:
                        watch["v_min"] = min(watch["v_min"], violation(sl))
                if math.isfinite(obj) and (sl >= 0).all() and obj < best[0]:
                    best[0], best[1] = obj, len(seen)
            return obj / chain.fscale, sl / spread

        x_start, embed = np.asarray(chain.x0), (lambda z: z)
        try:
            if chain.cell >= 0:  # a cell search: the edge of the next cell, then the solver in the rest
                edge = edge_probe(lambda x: lookup(x)[0] * chain.fscale, np.asarray(chain.x0), chain.cell,
                                  chain.direction, cfg.local_search_radius, cfg.local_search_cell_tol)
                if edge is None:
                    return None, "cell: no cheaper cell on that side"
                free = np.array([j for j in range(self.dim) if j != chain.cell])
                n_model_points = len(seen) + len(free)  # the edge (told) and one step per free coordinate
                watch["n_probe"], watch["v_edge"] = len(seen), violation(self.memo.rows[point_key(edge)][1])
                radius = cfg.local_search_cell_radius

                def embed(z: np.ndarray, edge: np.ndarray = edge) -> np.ndarray:
                    x = edge.copy()
                    x[free] = z
                    return x
                x_start = edge[free]
        except NeedEvaluation as need:
            return need.x, ""
        except ChainStop as stop:
            return None, stop.reason
        cons = [NonlinearConstraint(lambda z: lookup(embed(z))[1], cfg.local_search_margin, np.inf)] if self.m else []
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                if solver == "cobyqa":
                    options = {"maxfev": 10 * cfg.local_search_max_evals, "initial_tr_radius": radius,
                               "final_tr_radius": FINAL_RADIUS, "disp": False}
                else:
                    options = {"maxiter": 10 * cfg.local_search_max_evals, "rhobeg": radius,
                               "tol": FINAL_RADIUS, "disp": False}
                res = minimize(lambda z: lookup(embed(z))[0], x_start, method=solver.upper(),
                               bounds=Bounds(0.0, 1.0), constraints=cons, options=options)
        except NeedEvaluation as need:
            return need.x, ""
        except ChainStop as stop:
            return None, stop.reason
        return None, f"{solver}: {res.message}"

    def next_points(self, k: int, already: list[Tensor], data: ObservedData, n_told: int,
                    pending: Container[bytes], restarts: int,
                    length: float = math.inf) -> tuple[list[Tensor], list[dict[str, Any]]]:
        """Up to ``k`` points ``d`` from the chains (at most one: a chain's next point depends on
        the last one's value; none when no chain may run now or the active one waits on a
        pending point) and their ask infos. ``restarts``: the trust region's restarts so far;
        ``length``: its side now."""
        if not self.active or k < 1:
            return [], []
        keys_already = {point_key(a.numpy()) for a in already}
        is_pending = lambda x: point_key(x) in pending or point_key(x) in keys_already  # noqa: E731
        while True:
            chain = next((c for c in self.chains if not c.done), None)
            if chain is not None and chain.cell < 0:
                cell = self._cell_search(chain, data)
                if cell is not None:  # the chain's first points show a quantised coordinate
                    self._end(chain, "quantised", data, n_told)
                    self.chains.append(cell)
                    chain = cell
            if chain is None:
                chain = self._next_cell(data) or self._new_chain(data, restarts, length)
                if chain is None:
                    return [], []
                self.chains.append(chain)
            x, reason = self._replay(chain, is_pending)
            if x is not None:
                self.visited.add(point_key(x))
                info = {"phase": "local", "chain": self.chains.index(chain)}
                if chain.cell >= 0:
                    info["cell"] = chain.cell
                return [torch.as_tensor(x, dtype=torch.float64)], [info]
            if reason == "pending":
                return [], []
            self._end(chain, reason, data, n_told)

    def _end(self, chain: LocalChain, reason: str, data: ObservedData, n_told: int) -> None:
        best = data.best_feasible()
        chain.done, chain.reason, chain.end = True, reason, n_told
        chain.improved = best is not None and best[1] < chain.f0 - self.cfg.local_search_rechain * chain.fscale

    def _cell_search(self, chain: LocalChain, data: ObservedData) -> LocalChain | None:
        """A cell search (``cell_search``) when the told points show a coordinate quantised around
        ``chain``'s start (its solver's first steps), else None (``_cell_chain``'s rules)."""
        if not self._cells_left():
            return None
        found = plateaus(self.memo.rows, np.asarray(chain.x0))
        return self._cell_chain(data, *found[0], chain) if found else None

    def _next_cell(self, data: ObservedData) -> LocalChain | None:
        """After a cell search that improved the best, the next one at once in the same coordinate
        and side (the best point sits at its cell's edge, where a solver's first steps cannot show
        the plateau again), else None."""
        last = self.chains[-1] if self.chains else None
        if last is None or last.cell < 0 or not last.done or not self._cells_left():
            return None
        return self._cell_chain(data, last.cell, last.direction, last)

    def _cells_left(self) -> bool:
        """Fewer than ``local_search_cells`` cell searches ran, the last one (if any) improved the best."""
        cells = [c for c in self.chains if c.cell >= 0]
        return len(cells) < self.cfg.local_search_cells and not (cells and not cells[-1].improved)

    def _cell_chain(self, data: ObservedData, i: int, direction: int, like: LocalChain) -> LocalChain | None:
        """A cell search in coordinate ``i`` to side ``direction`` from the best feasible point, with
        ``like``'s slack spreads; None where there is none or a cell search started there."""
        best = data.best_feasible()
        if best is None:
            return None
        x0 = data.u[best[0]].numpy()
        if any(c.cell >= 0 and point_key(np.asarray(c.x0)) == point_key(x0) for c in self.chains):
            return None
        return LocalChain(tuple(x0.tolist()), abs(float(best[1])) or 1.0, like.spread, like.restarts,
                          float(best[1]), radius=self.cfg.local_search_cell_radius, solver="cobyla", cell=i,
                          direction=direction)

    def state_dict(self) -> dict[str, Any]:
        """``local_chains`` and ``local_keys`` (the memo is rebuilt from the told data)."""
        return {"local_chains": [asdict(c) for c in self.chains], "local_keys": sorted(self.visited)}

    def load_state_dict(self, state: dict[str, Any], data: ObservedData) -> None:
        """The inverse of ``state_dict`` (``data`` already loaded)."""
        self.chains = [LocalChain(**{**c, "x0": tuple(c["x0"]), "spread": tuple(c["spread"])})
                       for c in state.get("local_chains", [])]
        self.visited = set(state.get("local_keys", []))
        if self.active:
            self.memo.rebuild(data)
