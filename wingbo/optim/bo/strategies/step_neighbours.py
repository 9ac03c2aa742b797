"""Chains from the neighbouring grid values of the step variables (``StepNeighbours``; docs/bo.md): the
region and the local search hold them at the incumbent's, and the next value's best may lie far away.
Once the region has restarted ``after`` times, a COBYLA chain starts from the incumbent with one step
variable moved one step (each variable and side in turn; one per restart unless the last improved)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from wingbo.optim.bo.strategies.base import AskState
from wingbo.optim.bo.strategies.local_search import LocalChain, LocalSearch, LocalSearchConfig
from wingbo.optim.slsqp import point_key

__all__ = ["StepNeighbours"]


@dataclass
class StepNeighbours(LocalSearch):
    """A ``LocalSearch`` whose chains start one grid step away from the incumbent."""

    cfg: LocalSearchConfig = field(default_factory=lambda: LocalSearchConfig(radius=0.05, max_evals=40, patience=20))
    name = "step-neighbours"

    def wants(self, state: AskState) -> bool:
        return bool(state.opt.grid) and state.opt.cfg.trust_region.trust_region

    def _new_chain(self, state: AskState) -> LocalChain | None:
        opt, data, restarts = state.opt, state.data, state.opt.trust_region.restarts
        best = data.best_feasible()
        if restarts < self.cfg.after or best is None:
            return None
        last = self.chains[-1] if self.chains else None
        if last is not None and not last.improved and restarts <= last.restarts:
            return None
        x_best = data.u[best[0]].numpy()
        starts = {point_key(np.asarray(c.x0)) for c in self.chains}
        for j, step in opt.grid.steps.items():
            for side in (-1.0, 1.0):
                x0 = x_best.copy()
                x0[j] = x0[j] + side * step
                if not 0.0 <= x0[j] <= 1.0 + 1e-12:
                    continue
                x0 = opt.grid.round(torch.as_tensor(x0).reshape(1, -1))[0].numpy()
                if point_key(x0) in starts or point_key(x0) in {point_key(r) for r in data.u.numpy()}:
                    continue
                return LocalChain.start(x0, data, float(best[1]), restarts, self.cfg.radius, self.cfg.solver)
        return None
