"""Model steps (docs/bo.md): the GP's constrained optimum instead of the acquisition's maximiser on some
BO asks (the acquisition proposes when it is already a sample). ``EndgameExploit``: in the region's
end-game, argmin of the mean objective s.t. the mean slacks >= 0. ``FeasibilityStep``: while nothing is
feasible, the same from the least-violating points, else the point the mean slacks predict most feasible."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

from wingbo.optim.bo.acquisition import posterior_mean_most_feasible, posterior_mean_optimum
from wingbo.optim.bo.config import require
from wingbo.optim.bo.strategies.base import AskState, Strategy

__all__ = ["EndgameExploit", "EndgameExploitConfig", "FeasibilityStep", "FeasibilityStepConfig"]


@dataclass(frozen=True)
class EndgameExploitConfig:
    every: int = 2
    """Take the step on every this-many BO asks (every second: the acquisition keeps exploring)."""
    tr_length: float = 0.1
    """Only once the region's side is at most this (its end-game, where the GP is dense)."""

    def __post_init__(self) -> None:
        require(self.every >= 1 and self.tr_length > 0, f"need every >= 1 and tr_length > 0, got {self}")


@dataclass
class EndgameExploit(Strategy):
    cfg: EndgameExploitConfig = field(default_factory=EndgameExploitConfig)
    name = "endgame-exploit"
    needs_model = True

    def wants(self, state: AskState) -> bool:
        ctx, n, e = state.ctx, state.opt._n_bo_asks, self.cfg.every
        return ctx.phase == "tr" and (n - 1) % e == e - 1 and state.opt.trust_region.length <= self.cfg.tr_length

    def propose(self, state: AskState) -> tuple[list[Tensor], list[dict[str, Any]]]:
        c = state.ctx
        x = posterior_mean_optimum(c.model, c.lb, c.ub, c.starts, c.pending, c.X_all, c.search_fns)
        return ([], []) if x is None else ([x], [{"step": "exploit"}])


@dataclass(frozen=True)
class FeasibilityStepConfig:
    every: int = 2
    """Take the step on every this-many BO asks that found nothing feasible."""
    after: int = 10
    """Only after this many such asks: the probability of feasibility keeps short feasibility phases."""
    margin: float = 0.1
    """The most-feasible fallback's cap on the smallest predicted slack, in units of its spread."""

    def __post_init__(self) -> None:
        require(self.every >= 1 and self.after >= 0 and self.margin > 0,
                f"need every >= 1, after >= 0 and margin > 0, got {self}")


@dataclass
class FeasibilityStep(Strategy):
    cfg: FeasibilityStepConfig = field(default_factory=FeasibilityStepConfig)
    name = "feasibility-step"
    needs_model = True

    def wants(self, state: AskState) -> bool:
        # every BO ask before the first feasible point is a feasibility ask: those before this one number n - 1
        past = state.opt._n_bo_asks - 1 - self.cfg.after
        return state.ctx.best_f is None and past >= 0 and past % self.cfg.every == self.cfg.every - 1

    def propose(self, state: AskState) -> tuple[list[Tensor], list[dict[str, Any]]]:
        c = state.ctx
        least = [c.X_all[i] for i in torch.argsort(c.viol)[:3].tolist()]
        x = posterior_mean_optimum(c.model, c.lb, c.ub, least, c.pending, c.X_all, c.search_fns)
        if x is None:
            x = posterior_mean_most_feasible(c.model, c.lb, c.ub, least, c.pending, c.X_all, c.search_fns,
                                             c.slack_scales, self.cfg.margin)
        return ([], []) if x is None else ([x], [{"step": "feasibility-exploit"}])
