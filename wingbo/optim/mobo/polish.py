"""mobo-grad's polish: epsilon-constraint SLSQP chains on the evaluator's gradients, one from each
chosen front point.

A chain starts at a told feasible front point ``x0`` and minimises one objective ``f_i`` (the
first modelled one: P* on the hover problem) subject to every other objective at most its value
at ``x0`` (``f_j(x) <= f_j(x0)``) and the problem's slacks >= 0: the epsilon-constraint problem
whose solution is the exact front point at ``x0``'s levels of the other objectives. It runs as
``wingbo.optim.slsqp.SLSQPChain`` (the reference optimiser's and bo-grad's machinery) on a view
of the told points (``EpsilonView``) in which ``f_i`` is the objective and ``f_j(x0) - f_j`` are
extra slacks, with every slack scaled by its gradient's norm at ``x0`` (``scale_slacks``).

One model-phase point in ``every`` goes to the polish while a chain can go on; a new chain starts
from the front point with the largest exclusive hypervolume (the share of the front's
hypervolume that only it dominates) among those no chain started from or visited. Determinism
and resume: the chains are replayed from their start on the told data (``SLSQPChain``), so the
state is the chains' starts, the visited points and the told gradients.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.mobo.config import PolishConfig
from wingbo.optim.pareto import hypervolume
from wingbo.optim.slsqp import SLSQPChain, point_key
from wingbo.problems.base import Outcome

if TYPE_CHECKING:  # pragma: no cover
    from wingbo.optim.mobo.optimizer import MultiObjectiveBO

__all__ = ["ObjectivesMemo", "EpsilonView", "EpsilonChain", "Polish", "exclusive_hypervolumes"]


class ObjectivesMemo:
    """Told points by exact bytes (``point_key``): ``(objectives k, their gradients k x d, slacks
    m, slack gradients m x d, bad)``; gradients NaN where the point was told without them, ``bad``
    where it failed or a value is not finite."""

    def __init__(self, dim: int, k: int, m: int) -> None:
        self.dim, self.k, self.m = dim, k, m
        self.rows: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]] = {}

    def add(self, u: Tensor, outcome: Outcome) -> None:
        u_np = torch.as_tensor(u, dtype=torch.float64).reshape(-1, self.dim).numpy()
        n = u_np.shape[0]
        obj = outcome.objective_values.double().numpy().reshape(n, self.k)
        og = (outcome.objectives_grad.double().numpy() if outcome.objectives_grad is not None
              else np.full((n, self.k, self.dim), np.nan))
        sl = outcome.slacks.double().numpy().reshape(n, self.m)
        sg = (outcome.slack_grad.double().numpy().reshape(n, self.m, self.dim) if outcome.slack_grad is not None
              else np.full((n, self.m, self.dim), np.nan))
        failed = outcome.failed.numpy()
        for r in range(n):
            bad = bool(failed[r]) or not (np.isfinite(obj[r]).all() and np.isfinite(sl[r]).all())
            self.rows[point_key(u_np[r])] = (obj[r].copy(), og[r].copy(), sl[r].copy(), sg[r].copy(), bad)

    def gradient_state(self, u: Tensor) -> dict[str, Tensor]:
        """The gradients of the told points ``u`` (``n x d``, in order), for a checkpoint:
        ``objectives_grad`` ``n x k x d``, ``slack_grad`` ``n x m x d`` (NaN where unknown)."""
        n = u.shape[0]
        og = torch.full((n, self.k, self.dim), float("nan"), dtype=torch.float64)
        sg = torch.full((n, self.m, self.dim), float("nan"), dtype=torch.float64)
        for r in range(n):
            rec = self.rows.get(point_key(u[r].numpy()))
            if rec is not None:
                og[r], sg[r] = torch.as_tensor(rec[1]), torch.as_tensor(rec[3])
        return {"objectives_grad": og, "slack_grad": sg}


class EpsilonView:
    """The memo as ``SLSQPChain`` reads it (``get(x)``: objective, its gradient, slacks, their
    gradients, bad) for the epsilon-constraint problem min ``f_i`` s.t. ``f_j <= eps_j``
    (``j != i``) and the slacks >= 0.

    The chain asks every slack >= ``margin`` in units of its gradient's norm at its start
    (``SLSQPChain(scale_slacks=True)``); the levels ``eps_j`` hold with equality instead (their
    slacks are offset by that margin), so that a start at a bound of ``f_j`` (the smallest tip
    radius the box allows) keeps a feasible epsilon-constraint problem."""

    def __init__(self, memo: ObjectivesMemo, objective: int, eps: Sequence[float], x0: np.ndarray | None = None,
                 margin: float = 0.0) -> None:
        self.memo, self.i = memo, objective
        self.others = [j for j in range(memo.k) if j != objective]
        self.eps = np.asarray(eps, dtype=np.float64)
        self.offset = np.zeros(len(self.others))
        start = None if x0 is None else memo.rows.get(point_key(np.asarray(x0, dtype=np.float64)))
        if start is not None and margin > 0:
            norms = np.linalg.norm(start[1][self.others], axis=1)
            self.offset = margin * np.where(np.isfinite(norms) & (norms > 0), norms, 1.0)

    def get(self, x: np.ndarray):
        rec = self.memo.rows.get(point_key(x))
        if rec is None:
            return None
        obj, og, sl, sg, bad = rec
        return (float(obj[self.i]), og[self.i], np.concatenate([sl, self.eps - obj[self.others] + self.offset]),
                np.concatenate([sg, -og[self.others]], 0), bad)


@dataclass
class EpsilonChain:
    """One chain: its start ``x0`` (``d``, a told front point), the objective it minimises, the
    levels ``eps`` of the others (their values at ``x0``), whether it ended and why."""

    x0: tuple[float, ...]
    objective: int
    eps: tuple[float, ...]
    done: bool = False
    reason: str = ""

    def __post_init__(self) -> None:  # a checkpoint may give lists
        self.x0, self.eps = tuple(self.x0), tuple(self.eps)


def exclusive_hypervolumes(Y: Tensor, reference: Sequence[float]) -> Tensor:
    """``p``: the hypervolume that only row ``r`` of the front ``Y`` (``p x k``, minimised)
    dominates (the front's hypervolume less that of the front without it)."""
    total = hypervolume(Y, reference)
    keep = torch.ones(Y.shape[0], dtype=torch.bool)
    out = torch.empty(Y.shape[0], dtype=torch.float64)
    for r in range(Y.shape[0]):
        keep[r] = False
        out[r] = total - hypervolume(Y[keep], reference)
        keep[r] = True
    return out


class Polish:
    """mobo-grad's epsilon-constraint chains (module docstring); ``opt`` is the optimiser."""

    def __init__(self, cfg: PolishConfig, opt: "MultiObjectiveBO") -> None:
        self.cfg, self.opt = cfg, opt
        modelled = [i for i in range(opt.n_objectives) if i not in {o.index for o in opt.known_objectives}]
        self.objective = cfg.objective if cfg.objective is not None else modelled[0]
        if not 0 <= self.objective < opt.n_objectives:
            raise ValueError(f"polish.objective must name one of the {opt.n_objectives} objectives (0 to "
                             f"{opt.n_objectives - 1}), got {self.objective}")
        self.memo = ObjectivesMemo(opt.dim, opt.n_objectives, opt.n_constraints)
        self.chains: list[EpsilonChain] = []
        self.visited: set[bytes] = set()  # every point a chain asked for
        self.n_points = 0                 # points the polish proposed

    def observe(self, u: Tensor, outcome: Outcome) -> None:
        self.memo.add(u, outcome)

    def _turn(self, n_already: int) -> bool:
        """Whether the next model-phase point is the polish's: it keeps its share at most 1 / every."""
        model_points = self.opt.n_asked + n_already - self.opt.n_init
        return self.n_points * self.cfg.every <= model_points

    def _new_chain(self) -> EpsilonChain | None:
        """A chain from the untried front point with the largest exclusive hypervolume, or None."""
        opt = self.opt
        mask = opt.front_mask()
        rows = torch.nonzero(mask).squeeze(-1)
        starts = {point_key(np.asarray(ch.x0)) for ch in self.chains}
        untried = [int(r) for r in rows if point_key(opt.data.u[r].numpy()) not in starts | self.visited]
        if not untried:
            return None
        Y = opt.data.objectives[rows]
        ref = opt.reference_for(Y)
        share = exclusive_hypervolumes(Y, ref)
        pos = {int(r): c for c, r in enumerate(rows)}
        best = max(untried, key=lambda r: (float(share[pos[r]]), -r))
        y = opt.data.objectives[best]
        eps = tuple(float(y[j]) for j in range(opt.n_objectives) if j != self.objective)
        chain = EpsilonChain(tuple(opt.data.u[best].tolist()), self.objective, eps)
        self.chains.append(chain)
        return chain

    def propose(self, already: list[Tensor]) -> tuple[list[Tensor], list[dict[str, Any]]]:
        """At most one polish point (this ask's ``already`` points count as pending), or nothing
        where it is not the polish's turn or no chain can go on."""
        if not self._turn(len(already)):
            return [], []
        opt, c = self.opt, self.cfg
        keys = {point_key(a.numpy()) for a in already} | set(opt._pending)
        is_pending = lambda x: point_key(x) in keys  # noqa: E731
        while True:
            active = next((ch for ch in self.chains if not ch.done), None) or self._new_chain()
            if active is None:
                return [], []
            index = self.chains.index(active)
            step = SLSQPChain(active.x0, c.maxiter, c.ftol, c.margin, c.max_evals, False, c.patience, c.min_step,
                              scale_slacks=True).replay(
                EpsilonView(self.memo, active.objective, active.eps, np.asarray(active.x0), c.margin), is_pending)
            if step.done:
                active.done, active.reason = True, step.reason
                continue
            if step.x is None:  # waits on a pending point
                return [], []
            self.visited.add(point_key(step.x))
            self.n_points += 1
            return [torch.as_tensor(step.x, dtype=torch.float64)], [
                {"phase": "polish", "chain": index, "chain_points": step.n_points, "chain_best": step.best}]

    def state_dict(self) -> dict[str, Any]:
        return {"chains": [asdict(ch) for ch in self.chains], "visited": sorted(self.visited),
                "n_points": self.n_points, "grads": self.memo.gradient_state(self.opt.data.u)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.chains = [EpsilonChain(**ch) for ch in state["chains"]]
        self.visited = set(state["visited"])
        self.n_points = int(state["n_points"])
        data, g = self.opt.data, state["grads"]
        self.memo = ObjectivesMemo(self.opt.dim, self.opt.n_objectives, self.opt.n_constraints)
        if len(data):
            self.memo.add(data.u, Outcome(data.objective, data.slacks, data.failed,
                                          objectives=data.objectives, objectives_grad=g["objectives_grad"],
                                          slack_grad=g["slack_grad"]))
