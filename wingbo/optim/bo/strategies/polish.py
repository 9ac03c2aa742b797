"""bo-grad's gradient polish (``Polish``; docs/bo.md): SLSQP chains on the evaluator's gradients from
the best feasible point (a relocated epoch's), replayed in ask/tell form (``slsqp.SLSQPChain``), ``gap``
evaluations apart. A chain ending at a KKT point starts the trust region's confirmation; its collapse
is convergence, and a run that goes on relocates away from the KKT point."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.base import ObservedData
from wingbo.optim.bo.config import require
from wingbo.optim.bo.strategies.base import AskState, Strategy
from wingbo.optim.slsqp import GradientMemo, SLSQPChain, kkt_check, point_key

__all__ = ["Polish", "PolishChain", "PolishConfig"]


@dataclass(frozen=True)
class PolishConfig:
    gap: int = 10
    """BO evaluations between chains (BO moves the incumbent before the next chain)."""
    max_evals: int = 100
    """Points per chain at most."""
    maxiter: int = 200
    """SLSQP iterations per chain."""
    ftol: float = 1e-10
    """SLSQP's relative tolerance on the (scaled) objective."""
    margin: float = 1e-9
    """Chains ask slack >= margin, so that their end points are strictly feasible."""
    patience: int | None = 30
    """End a chain after this many points without a better feasible one (None: never)."""
    min_step: float | None = 1e-8
    """End a chain when SLSQP asks for a point this close (max-norm) to a visited one (a stalled line search)."""
    nudge: float = 0.01
    """Move a start this far off a symmetry plane (unit cube; 0: never)."""
    kkt_tol: float = 1e-4
    """The KKT check's stationarity tolerance, relative to the objective's gradient."""
    active_tol: float = 1e-6
    """Slacks at most this count as active constraints in the KKT check."""
    confirm_length: float = 0.0625
    """The trust region's side when it confirms a KKT point."""

    def __post_init__(self) -> None:
        require(self.gap >= 0 and self.max_evals >= 1 and self.maxiter >= 1 and 0 <= self.nudge < 0.5,
                f"need gap >= 0, max_evals >= 1, maxiter >= 1 and 0 <= nudge < 0.5, got {self}")
        require(self.ftol > 0 and self.margin >= 0 and self.kkt_tol > 0 and self.active_tol >= 0
                and self.confirm_length > 0,
                f"need ftol > 0, margin >= 0, kkt_tol > 0, active_tol >= 0, confirm_length > 0: {self}")


@dataclass
class PolishChain:
    """One chain: its start ``x0``, how it ended, the coordinates its start was nudged in (then untold)."""

    x0: tuple[float, ...]
    done: bool = False
    reason: str = ""
    end: int = -1
    nudged: tuple[int, ...] = ()

    def __post_init__(self) -> None:  # a checkpoint may give lists
        self.x0, self.nudged = tuple(self.x0), tuple(int(i) for i in self.nudged)


@dataclass
class Polish(Strategy):
    cfg: PolishConfig = field(default_factory=PolishConfig)
    name = "polish"
    wants_gradients = True

    def __post_init__(self) -> None:
        self.memo: GradientMemo | None = None
        self.chains: list[PolishChain] = []
        self.visited: set[bytes] = set()  # every point a chain has asked for
        self.kkt: dict[str, Any] | None = None  # the KKT point a confirmation runs around

    def begin_ask(self, state: AskState) -> None:
        opt = state.opt
        tabu = (opt._to_search(opt.data.u[self.kkt["eval_index"]]).tolist()
                if opt.trust_region.collapsed and self.kkt is not None else None)
        opt.trust_region.reopen(opt.cfg.trust_region, tabu)  # a run that goes on after convergence relocates

    def wants(self, state: AskState) -> bool:
        return True

    def observe(self, opt, u: Tensor, outcome) -> None:
        if self.memo is None:
            self.memo = GradientMemo(opt.dim, opt.n_constraints)
        self.memo.add(u, outcome)

    def convergence(self, opt) -> str | None:
        if not (opt.trust_region.collapsed and self.kkt is not None):
            return None
        return (f"the polish ended at a KKT point (evaluation {self.kkt['eval_index']}, {self.kkt['check']}) and "
                f"the trust region around it collapsed below {opt.cfg.trust_region.tr_length_min:g} without improvement")

    def _off_symmetry_planes(self, x0: np.ndarray, fixed: tuple[int, ...]) -> tuple[np.ndarray, tuple[int, ...]]:
        """``x0`` moved ``nudge`` towards 0.5 in each coordinate (but ``fixed``) in which every partial is
        exactly 0 there (a symmetry plane), and those coordinates."""
        rec = self.memo.get(x0)
        if rec is None or self.cfg.nudge <= 0:
            return x0, ()
        _obj, og, _sl, sg, bad = rec
        if bad or not (np.isfinite(og).all() and np.isfinite(sg).all()):
            return x0, ()
        flat = (og == 0) & (sg == 0).all(axis=0)
        flat[list(fixed)] = False
        frozen = np.flatnonzero(flat)
        if frozen.size == 0:
            return x0, ()
        x = x0.copy()
        x[frozen] += np.where(x[frozen] <= 0.5, self.cfg.nudge, -self.cfg.nudge)
        return x, tuple(frozen.tolist())

    def propose(self, state: AskState) -> tuple[list[Tensor], list[dict[str, Any]]]:
        opt, c, data = state.opt, self.cfg, state.data
        if self.memo is None:
            self.memo = GradientMemo(opt.dim, opt.n_constraints)
        row, epoch_best, _ = opt._region_center()
        start_row = row if opt.trust_region.epoch_start > 0 and epoch_best is not None else None
        fixed = tuple(opt.grid.steps)
        out, infos = [], []  # points, ask infos
        keys_already = {point_key(a.numpy()) for a in state.already}
        is_pending = lambda x: point_key(x) in opt._pending or point_key(x) in keys_already  # noqa: E731
        done_before = sum(ch.done for ch in self.chains)
        for _ in range(state.k):
            active = [(i, ch) for i, ch in enumerate(self.chains) if not ch.done]
            if not active:
                best = data.best_feasible()
                last_end = max((ch.end for ch in self.chains), default=None)
                start = start_row if start_row is not None else best[0] if best is not None else None
                if start is None or (last_end is not None and opt.n_told - last_end < c.gap):
                    break
                start_key = point_key(data.u[start].numpy())
                if start_key in self.visited or any(point_key(np.asarray(ch.x0)) == start_key for ch in self.chains):
                    break
                x0, nudged = self._off_symmetry_planes(data.u[start].numpy(), fixed)
                if nudged:  # no second chain from the same told start
                    self.visited.add(start_key)
                self.chains.append(PolishChain(tuple(x0.tolist()), nudged=nudged))
                active = [(len(self.chains) - 1, self.chains[-1])]
            index, chain = active[0]
            step = SLSQPChain(chain.x0, c.maxiter, c.ftol, c.margin, c.max_evals, False, c.patience, c.min_step,
                              fixed=fixed).replay(self.memo, is_pending)
            if step.done:
                chain.done, chain.reason, chain.end = True, step.reason, opt.n_told
                continue
            if step.x is None:  # blocked by a pending point
                break
            keys_already.add(point_key(step.x))
            self.visited.add(point_key(step.x))
            out.append(torch.as_tensor(step.x, dtype=torch.float64))
            info = {"phase": "polish", "chain": index, "chain_points": step.n_points, "chain_best": step.best}
            if chain.nudged and step.n_points == 0:
                info["nudged"] = list(chain.nudged)
            infos.append(info)
        if sum(ch.done for ch in self.chains) > done_before:
            self._check_convergence(opt)
        return out, infos

    def _check_convergence(self, opt) -> None:
        """After a chain ended: a best point (a relocated epoch's) at a KKT point is confirmed (in a
        relocated epoch: goes tabu)."""
        if relocated := opt.trust_region.epoch_start > 0:
            row, value, _ = opt._region_center()
            best = None if value is None else (row, value)
        else:
            best = opt.data.best_feasible()
        rec = None if best is None else self.memo.get(opt.data.u[best[0]].numpy())
        if rec is None or not opt.cfg.trust_region.trust_region:
            return
        _obj, og, sl, sg, bad = rec
        check = kkt_check(opt.data.u[best[0]].numpy(), og, sl, sg, self.cfg.active_tol)
        if bad or not check.satisfied(self.cfg.kkt_tol):
            return
        if relocated:
            opt.trust_region.exhausted(opt._to_search(opt.data.u[best[0]]).tolist())
            return
        self.kkt = {"eval_index": int(best[0]), "check": check.describe()}
        opt.trust_region.confirm(self.cfg.confirm_length)

    def state_dict(self, data: ObservedData) -> dict[str, Any]:
        """``chains``, ``visited``, ``kkt`` and the memo's gradients in the order of ``data``."""
        return {"chains": [asdict(ch) for ch in self.chains], "visited": sorted(self.visited), "kkt": self.kkt,
                "grads": self.memo.gradient_state(data) if self.memo is not None else None}

    def load_state_dict(self, state: dict[str, Any], data: ObservedData) -> None:
        self.chains = [PolishChain(**ch) for ch in state.get("chains", [])]
        self.visited = set(state.get("visited", []))
        self.kkt = state.get("kkt")
        self.memo = GradientMemo(data.dim, data.m)
        self.memo.load_gradient_state(data, state.get("grads"))
