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
hypervolume that only it dominates) among those no chain started from or visited; with
``walk`` (opt-in, docs/mobo.md), a chain that steps one level from an exact front point
(``levels.candidate_levels``) from the secant prediction of its design. Determinism
and resume: the chains are replayed from their start on the told data (``SLSQPChain``), so the
state is the chains' starts, the visited points and the told gradients.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.mobo.config import PolishConfig
from wingbo.optim.mobo.levels import candidate_levels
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
    levels ``eps`` of the others, whether it ended and why, and its best feasible point ``best``
    (``d``; None while or where it has none). ``step``: None for a chain at ``x0``'s own levels,
    else ``(held objective, direction)`` of a chain that moves one level from an exact point
    ``x0`` (``levels.candidate_levels``); such a chain first tells its ``guesses`` (the predicted
    design, then, where that misses the chain's constraints, its Newton correction) and runs
    SLSQP from the best of them, ``start``. ``end_fix``: the Newton correction of the chain's
    last point, told after SLSQP stops there outside the constraints with a better objective
    than its best feasible point (it stalls a hair outside the lift boundary)."""

    x0: tuple[float, ...]
    objective: int
    eps: tuple[float, ...]
    done: bool = False
    reason: str = ""
    best: tuple[float, ...] | None = None
    step: tuple[int, int] | None = None
    guesses: list[tuple[float, ...]] = field(default_factory=list)
    start: tuple[float, ...] | None = None
    end_fix: tuple[float, ...] | None = None

    def __post_init__(self) -> None:  # a checkpoint may give lists
        self.x0, self.eps = tuple(self.x0), tuple(self.eps)
        self.best = None if self.best is None else tuple(self.best)
        self.step = None if self.step is None else (int(self.step[0]), int(self.step[1]))
        self.guesses = [tuple(g) for g in self.guesses]
        self.start = None if self.start is None else tuple(self.start)
        self.end_fix = None if self.end_fix is None else tuple(self.end_fix)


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
        """The next chain, or None: a step to the level of largest predicted hypervolume gain from
        an exact front point (``levels.candidate_levels``), else a chain at its own levels from the
        untried front point with the largest exclusive hypervolume."""
        opt = self.opt
        rows = torch.nonzero(opt.front_mask()).squeeze(-1)
        if not len(rows):
            return None
        Y = opt.data.objectives[rows]
        ref = opt.reference_for(Y)
        keys = [point_key(opt.data.u[r].numpy()) for r in rows]
        chain = self._step_chain(rows, Y, ref, keys) if self.cfg.walk else None
        if chain is None:
            starts = {point_key(np.asarray(ch.x0)) for ch in self.chains}
            untried = [c for c in range(len(rows)) if keys[c] not in starts | self.visited]
            if not untried:
                return None
            share = exclusive_hypervolumes(Y, ref)
            best = max(untried, key=lambda c: (float(share[c]), -c))
            eps = tuple(float(Y[best, j]) for j in range(opt.n_objectives) if j != self.objective)
            chain = EpsilonChain(tuple(opt.data.u[rows[best]].tolist()), self.objective, eps)
        self.chains.append(chain)
        return chain

    def _step_chain(self, rows: Tensor, Y: Tensor, ref: Sequence[float], keys: list[bytes]) -> EpsilonChain | None:
        """A chain one level away from an exact front point (a finished chain's best), or None."""
        ends = {point_key(np.asarray(ch.best)) for ch in self.chains if ch.done and ch.best is not None}
        exact = torch.tensor([k in ends for k in keys], dtype=torch.bool)
        if not exact.any():
            return None
        # a step failed where it found no feasible point new to the chains (its start is one)
        failed: dict[tuple[bytes, int, int], int] = {}
        found: set[bytes] = set()
        for ch in self.chains:
            best = None if ch.best is None else point_key(np.asarray(ch.best))
            if ch.step is not None and ch.done and (best is None or best in found | {point_key(np.asarray(ch.x0))}):
                key = (point_key(np.asarray(ch.x0)), *ch.step)
                failed[key] = failed.get(key, 0) + 1
            if ch.done and best is not None:
                found.add(best)
        cands = candidate_levels(Y, exact, self.objective, ref, lambda r, j, s: failed.get((keys[r], j, s), 0),
                                 self.cfg.walk_max_failures)
        if not cands:
            return None
        c = cands[0]
        others = [j for j in range(self.opt.n_objectives) if j != self.objective]
        eps = tuple(c.level if j == c.held else float(Y[c.origin, j]) for j in others)
        u = self.opt.data.u
        chain = EpsilonChain(tuple(u[rows[c.origin]].tolist()), self.objective, eps, step=(c.held, c.sign))
        if c.partner is not None:  # the secant predictor: the designs move as the level does
            e, q = u[rows[c.origin]], u[rows[c.partner]]
            t = (c.level - float(Y[c.origin, c.held])) / float(Y[c.partner, c.held] - Y[c.origin, c.held])
            chain.guesses.append(tuple((e + t * (q - e)).clamp(0.0, 1.0).tolist()))
        return chain

    def _view(self, chain: EpsilonChain, x0: Sequence[float]) -> EpsilonView:
        return EpsilonView(self.memo, chain.objective, chain.eps, np.asarray(x0), self.cfg.margin)

    def _next_guess(self, chain: EpsilonChain) -> np.ndarray | None:
        """The guess the chain waits on (untold), or None once its ``start`` is set: the best told
        guess (feasible for the chain and least objective, else least violation), after at most one
        Newton correction of an infeasible prediction."""
        if chain.start is not None:
            return None
        told = [(g, self._view(chain, chain.x0).get(np.asarray(g))) for g in chain.guesses]
        for g, rec in told:
            if rec is None:
                return np.asarray(g)
        usable = [(g, rec) for g, rec in told if not rec[4] and np.isfinite(rec[3]).all() and np.isfinite(rec[1]).all()]
        if len(chain.guesses) == 1 and usable and (usable[0][1][2] < 0).any():
            fix = self._correction(*usable[0])
            if fix is not None:
                chain.guesses.append(tuple(fix.tolist()))
                return fix
        def rank(item):
            obj, _, sl, _, _ = item[1]
            return (float(np.clip(-sl, 0, None).max()) if (sl < 0).any() else 0.0, obj)
        chain.start = min(usable, key=rank)[0] if usable else chain.x0
        return None

    def _end_fix(self, chain: EpsilonChain, start: Sequence[float], step) -> np.ndarray | None:
        """The untold end correction of a stopped chain (``EpsilonChain.end_fix``), or None once it
        is told (then ``chain.best`` is it where it is feasible and better) or not wanted."""
        view = self._view(chain, start)
        if chain.end_fix is not None:
            rec = view.get(np.asarray(chain.end_fix))
            if rec is None:
                return np.asarray(chain.end_fix)
            best = None if chain.best is None else view.get(np.asarray(chain.best))
            if not rec[4] and (rec[2] >= 0).all() and (best is None or rec[0] < best[0]):
                chain.best = chain.end_fix
            return None
        if step.last_x is None:
            return None
        rec = view.get(step.last_x)
        best = None if chain.best is None else view.get(np.asarray(chain.best))
        if (rec is None or rec[4] or not (rec[2] < 0).any() or not np.isfinite(rec[3]).all()
                or (best is not None and not rec[0] < best[0])):
            return None
        fix = self._correction(tuple(step.last_x.tolist()), rec)
        if fix is None or point_key(fix) in self.visited:
            return None
        chain.end_fix = tuple(fix.tolist())
        return fix

    def _correction(self, g: tuple[float, ...], rec) -> np.ndarray | None:
        """The least-norm step that brings the violated slacks of the chain's view to
        ``repair_margin`` (unit-cube distance) on their linearisation and keeps the satisfied
        levels' slacks as they are; None if it does not move."""
        _, _, sl, sg, _ = rec
        norms = np.linalg.norm(sg, axis=1)
        bad = sl < 0
        if not (-sl[bad] <= self.cfg.repair_max * norms[bad]).all():
            return None
        k = self.opt.n_constraints
        rows = bad | (np.arange(sl.shape[0]) >= k)  # the violated slacks and every level's slack
        A = sg[rows]
        target = np.where(bad[rows], -sl[rows] + self.cfg.repair_margin * norms[rows], 0.0)
        step = np.linalg.lstsq(A, target, rcond=None)[0]
        x = np.clip(np.asarray(g) + step, 0.0, 1.0)
        return x if np.abs(x - np.asarray(g)).max() > 0 else None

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
            guess = self._next_guess(active)
            if guess is not None:
                if is_pending(guess):
                    return [], []
                return self._point(guess, {"phase": "polish", "chain": index, "guess": len(active.guesses)})
            start = active.start if active.start is not None else active.x0
            walking = active.step is not None
            step = SLSQPChain(start, c.maxiter, c.ftol, c.margin, c.max_evals, False,
                              c.walk_patience if walking else c.patience, c.min_step, scale_slacks=True,
                              improve_rtol=c.improve_rtol, first_step=c.walk_first_step if walking else None).replay(
                self._view(active, start), is_pending)
            active.best = None if step.best_x is None else tuple(float(v) for v in step.best_x)
            if step.done:
                fix = self._end_fix(active, start, step) if c.walk else None
                if fix is not None:
                    if is_pending(fix):
                        return [], []
                    return self._point(fix, {"phase": "polish", "chain": index, "end_fix": True})
                active.done, active.reason = True, step.reason
                continue
            if step.x is None:  # waits on a pending point
                return [], []
            return self._point(step.x, {"phase": "polish", "chain": index, "chain_points": step.n_points,
                                        "chain_best": step.best})

    def _point(self, x: np.ndarray, info: dict[str, Any]) -> tuple[list[Tensor], list[dict[str, Any]]]:
        self.visited.add(point_key(x))
        self.n_points += 1
        return [torch.as_tensor(x, dtype=torch.float64)], [info]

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
