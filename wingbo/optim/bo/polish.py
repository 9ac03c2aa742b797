"""The gradient polish of ``GradientBayesianOptimizer`` (``BOConfig.polish=True``).

BO runs the global phase; then a constrained local polish: SLSQP (``jac=True``) on the
evaluator's autograd gradients of the objective (plain, divided by its value at the start:
with log P* SLSQP heads for f -> 0 and stalls) and slacks, in the unit cube, from the best
feasible point. SLSQP runs in ask/tell form by replay (``wingbo.optim.slsqp.SLSQPChain``):
every told point is memoised with its gradients, SLSQP is re-run from its start at each
ask, and the first untold point it needs becomes the ask. One forward+backward evaluation
is one evaluation and one recorded sample. When a chain ends, BO resumes; a new chain
starts (after ``polish_gap`` more evaluations) only from a best feasible point that no
chain has visited.

A chain does not start on a symmetry plane: where the objective's and every slack's partial in
a coordinate are exactly 0 at the start point, SLSQP (first order, its BFGS Hessian starts at
the identity) never moves that coordinate, and a stationary point of the slice it then finds
may be a saddle of the whole problem. Such coordinates are moved ``polish_nudge`` towards the
centre of the box first (the chain's first ask is then that point; ``PolishChain.nudged``).
Measured: on the wing, G(t) is even in C_theta, so every output's C_theta-partial is 0 at
C_theta = 0 (its lower bound, where trust-region proposals often land). bo-grad's chain on
hover seed 4 started there and ended at P* = 0.0300 W/g, 29 % above the optimum, with C_theta
still exactly 0; from the same start with C_theta moved by 0.01 (of its range) the chain reaches
P*_ref in 26 evaluations.

Where the objective's gradient is exactly zero in some coordinate at every told point
(``GradientMemo.objective_zero_coordinates``), the objective is piecewise constant there
(quantised), so SLSQP cannot see its cost and the KKT check would pass at points that are not
stationary. Measured: BoTorch's PressureVessel rounds the thicknesses in its objective, its
autograd gradient in Ts and Th is 0 at every sample, and SLSQP chains on all coordinates
converged to 5924-6200 (f* = 5634) while BO alone reaches 5645-5832. There a chain is the cell
search of ``wingbo.optim.quantised`` (``CellChain``; ``polish_quantised``), and it starts only
once BO's trust region has restarted: the search is local (its cost, 25-60 evaluations, pays
only from the cell BO has converged to), and before that BO is still moving between cells.
With ``polish_quantised`` off no chain runs there (``Polish.off_reason``). Both checks are
functions of the told data, so resume needs no state for them; a chain keeps the coordinates
it searches (``PolishChain.quantised``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Container, Sequence

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.base import ObservedData
from wingbo.optim.bo.config import BOConfig
from wingbo.optim.quantised import CellChain
from wingbo.optim.slsqp import GradientMemo, SLSQPChain, point_key
from wingbo.problems.base import Outcome

__all__ = ["PolishChain", "Polish", "RESTORE_TOL"]

#: the restoration step's largest violation, in units of the slack's spread over the told points
RESTORE_TOL = 1e-3


@dataclass
class PolishChain:
    """One chain: its start ``x0`` (``d``), whether it ended, why, ``n_told`` when it did, the
    coordinates its start was nudged in, and the quantised coordinates it searches (a
    ``CellChain`` when there are any, else SLSQP)."""

    x0: tuple[float, ...]
    done: bool = False
    reason: str = ""
    end: int = -1
    nudged: tuple[int, ...] = ()  # coordinates moved off a symmetry plane (x0 is then untold)
    quantised: tuple[int, ...] = ()
    restored: bool = False  # its restoration step was asked (``polish_restore``)

    def __post_init__(self) -> None:  # a checkpoint may give lists
        self.nudged = tuple(int(i) for i in self.nudged)
        self.quantised = tuple(int(i) for i in self.quantised)


def _least_violation(data: ObservedData) -> int | None:
    """Index of the told point with the least total violation (``model.total_violation``; None
    when no row is usable)."""
    from wingbo.optim.bo.model import total_violation

    v = total_violation(data)
    return int(torch.argmin(v)) if torch.isfinite(v).any() else None


class Polish:
    """The polish chains and the gradient memo they replay on.

    Args:
        dim, n_constraints: of the problem.
        cfg: the optimiser's ``BOConfig`` (``polish_*`` settings; ``polish`` says whether
            told gradients are memoised and kept in the state).
    """

    def __init__(self, dim: int, n_constraints: int, cfg: BOConfig) -> None:
        self.cfg = cfg
        self.memo = GradientMemo(dim, n_constraints)
        self.chains: list[PolishChain] = []
        self.visited: set[bytes] = set()  # every point a chain has asked for

    @property
    def quantised(self) -> list[int]:
        """The coordinates in which the objective's gradient is exactly 0 at every told point."""
        return self.memo.objective_zero_coordinates()

    def off_reason(self, quantised: list[int]) -> str | None:
        """Why no chain may run, given ``quantised`` (see the module docstring), or None."""
        if not quantised or self.cfg.polish_quantised:
            return None
        return (f"off: the objective's gradient is exactly 0 in coordinate(s) {quantised} at every told point "
                f"(piecewise constant there)")

    def _off_symmetry_planes(self, x0: np.ndarray) -> tuple[np.ndarray, tuple[int, ...]]:
        """``x0`` (``d``, a told point) moved ``polish_nudge`` towards 0.5 in every coordinate in
        which the objective's and every slack's partial are exactly 0 there, and those coordinates."""
        rec = self.memo.get(x0)
        if rec is None or self.cfg.polish_nudge <= 0:
            return x0, ()
        _obj, og, _sl, sg, bad = rec
        if bad or not (np.isfinite(og).all() and np.isfinite(sg).all()):
            return x0, ()
        frozen = np.flatnonzero((og == 0) & (sg == 0).all(axis=0))
        if frozen.size == 0:
            return x0, ()
        x = x0.copy()
        x[frozen] += np.where(x[frozen] <= 0.5, self.cfg.polish_nudge, -self.cfg.polish_nudge)
        return x, tuple(frozen.tolist())

    def _slsqp(self, x0: tuple[float, ...]) -> SLSQPChain:
        c = self.cfg
        # plain (scaled) objective: with log P* SLSQP heads for f -> 0 (P* -> 0) and stalls; measured
        return SLSQPChain(x0, c.polish_maxiter, c.polish_ftol, c.polish_margin, c.polish_max_evals, False,
                          c.polish_patience, c.polish_min_step)

    def _chain(self, chain: PolishChain) -> SLSQPChain | CellChain:
        if chain.quantised:
            return CellChain(chain.x0, chain.quantised, self._slsqp(chain.x0))
        return self._slsqp(chain.x0)

    def next_points(self, k: int, already: list[Tensor], data: ObservedData, n_told: int,
                    pending: Container[bytes], quantised: Sequence[int] = (),
                    bo_restarted: bool = False, start_row: int | None = None
                    ) -> tuple[list[Tensor], list[dict[str, Any]]]:
        """Up to ``k`` points ``d`` from the chains (fewer, possibly none, when no chain may
        run now or the active one waits on a pending point) and their ask infos. The caller
        asks only while ``off_reason(quantised)`` is None.

        already: points asked earlier in this batch; data, n_told: the optimiser's told
        data; pending: the keys (``point_key``) of the points asked but not told; quantised:
        ``self.quantised`` (read once per ask); bo_restarted: whether BO's trust region has
        restarted (a cell search starts only then); start_row: the told row a new chain starts
        from (None: the best feasible one; a relocated trust region's epoch gives its own best).
        """
        cfg = self.cfg
        out: list[Tensor] = []
        infos: list[dict[str, Any]] = []
        keys_already = {point_key(a.numpy()) for a in already}
        is_pending = lambda x: point_key(x) in pending or point_key(x) in keys_already  # noqa: E731
        for _ in range(k):
            active = [(i, c) for i, c in enumerate(self.chains) if not c.done]
            if not active:
                best = data.best_feasible()
                last_end = max((c.end for c in self.chains), default=None)
                start = start_row if start_row is not None else best[0] if best is not None else (
                    _least_violation(data) if cfg.polish_infeasible_start and not self.chains else None)
                if start is None or n_told < cfg.polish_after or (quantised and not bo_restarted):
                    break
                if last_end is not None and n_told - last_end < cfg.polish_gap:
                    break
                x0 = data.u[start].numpy()
                if point_key(x0) in self.visited or any(point_key(np.asarray(c.x0)) == point_key(x0)
                                                        for c in self.chains):
                    break
                start_key = point_key(x0)
                x0, nudged = self._off_symmetry_planes(x0)
                if nudged:  # no second chain from the same told start
                    self.visited.add(start_key)
                self.chains.append(PolishChain(tuple(x0.tolist()), nudged=nudged, quantised=tuple(quantised)))
                active = [(len(self.chains) - 1, self.chains[-1])]
            index, chain = active[0]
            step = self._chain(chain).replay(self.memo, is_pending)
            if step.done and cfg.polish_restore and not chain.restored and not chain.quantised:
                chain.restored = True
                x_r = self.restoration_point(data)
                if x_r is not None and not is_pending(x_r) and point_key(x_r) not in self.visited:
                    keys_already.add(point_key(x_r))
                    self.visited.add(point_key(x_r))
                    out.append(torch.as_tensor(x_r, dtype=torch.float64))
                    infos.append({"phase": "polish", "chain": index, "chain_points": step.n_points,
                                  "chain_best": step.best, "restore": True})
                    continue  # the chain ends at the next ask
            if step.done:
                chain.done, chain.reason, chain.end = True, step.reason, n_told
                continue
            if step.x is None:  # blocked by a pending point
                break
            x = torch.as_tensor(step.x, dtype=torch.float64)
            keys_already.add(point_key(step.x))
            self.visited.add(point_key(step.x))
            out.append(x)
            info = {"phase": "polish", "chain": index, "chain_points": step.n_points, "chain_best": step.best}
            if chain.nudged and step.n_points == 0:
                info["nudged"] = list(chain.nudged)
            if chain.quantised:
                info["cell_step"] = step.reason
            infos.append(info)
        return out, infos

    def restoration_point(self, data: ObservedData) -> np.ndarray | None:
        """The restoration step (``polish_restore``) when a chain ends: the chains' point of least
        objective below the best feasible one whose violations are all within
        ``RESTORE_TOL`` of the slack's spread (its std over the told points), moved onto its
        violated constraints' linearisation, as far inside as it was outside, and along its
        nearly active ones (slack within ``RESTORE_TOL`` of the spread): the least-norm
        ``delta`` with ``G delta = 2 |s| + margin`` for the violated rows and 0 for the nearly
        active ones, the coordinates at a bound that it would push out held. None when there
        is no such point. Why: SLSQP approaches an active constraint from outside and its
        iterates may stay a hair infeasible; measured on hover-60g, bo-grad seed 2: a chain's
        last points were 2 % above the optimum with the Re slack at -1e-9 to -2e-8, none
        counted feasible, and the run ended at 192 %. One evaluation tries the Newton step
        that makes such a point feasible."""
        if len(data) == 0 or not data.m:
            return None
        ok = ~data.failed & torch.isfinite(data.slacks).all(-1)
        if not ok.any():
            return None
        spread = data.slacks[ok].std(0).clamp(min=1e-12).numpy() if int(ok.sum()) > 1 else np.ones(data.m)
        best = data.best_feasible()
        bound = math.inf if best is None else best[1]
        pick = None
        for row in range(len(data)):
            x = data.u[row].numpy()
            if point_key(x) not in self.visited or not bool(ok[row]):
                continue
            rec = self.memo.get(x)
            if rec is None or rec[4] or not np.isfinite(rec[3]).all():
                continue
            obj, _og, sl, sg, _bad = rec
            viol = np.maximum(-sl, 0.0) / spread
            if obj < bound and viol.max() > 0 and viol.max() <= RESTORE_TOL and (pick is None or obj < pick[0]):
                pick = (obj, x, sl, sg, (sl >= 0) & (sl / spread <= RESTORE_TOL))
        if pick is None:
            return None
        _obj, x, sl, sg, near = pick
        bad = sl < 0
        act = bad | near  # the violated constraints move inside, the nearly active ones stay put
        G = sg[act]
        r = np.where(bad[act], 2.0 * np.abs(sl[act]) + self.cfg.polish_margin, 0.0)
        free = np.ones(x.shape[0], dtype=bool)
        for _ in range(2):  # hold the coordinates the step would push out of the cube
            step = np.linalg.lstsq(G[:, free], r, rcond=None)[0]  # the least-norm solution
            delta = np.zeros_like(x)
            delta[free] = step
            out = ((x + delta < 0.0) | (x + delta > 1.0)) & free
            if not out.any():
                break
            free &= ~out
            if not free.any():
                return None
        x_new = np.clip(x + delta, 0.0, 1.0)
        return None if np.array_equal(x_new, x) else x_new

    def tell(self, u: Tensor, outcome: Outcome) -> None:
        """Memoise told points ``n x d`` with their gradients (only with ``cfg.polish``)."""
        if self.cfg.polish:
            self.memo.add(u, outcome)

    def state_dict(self, data: ObservedData) -> dict[str, Any]:
        """``chains``, ``chain_keys`` and (with ``cfg.polish``) ``grads``, the memo's gradients
        in the order of ``data``."""
        st: dict[str, Any] = {"chains": [asdict(c) for c in self.chains], "chain_keys": sorted(self.visited)}
        if self.cfg.polish:
            st["grads"] = self.memo.gradient_state(data)
        return st

    def load_state_dict(self, state: dict[str, Any], data: ObservedData) -> None:
        """The inverse of ``state_dict`` (``data`` already loaded)."""
        self.chains = [PolishChain(**c) for c in state.get("chains", [])]
        self.visited = set(state.get("chain_keys", []))
        if self.cfg.polish:
            self.memo.load_gradient_state(data, state.get("grads"))
