"""The SCBO trust region of BO (docs/bo.md): a box around the incumbent, sides scaled by the objective's
lengthscales, doubled on successes, halved on failures, restarted (data kept) below its minimum.
``exhausted`` makes a local optimum tabu and the next ask relocate, starting an *epoch* with its own
best; ``confirm`` holds it on a KKT point (the polish's convergence check) until ``collapsed``."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from torch import Tensor

from wingbo.optim.bo.config import TrustRegionConfig

__all__ = ["TrustRegion"]


@dataclass
class TrustRegion:
    """``length``: the side (unit cube, before the lengthscale weights); ``best``/``violation``: the
    epoch's best feasible objective / least violation at the last tell; ``tabu``: exhausted centres."""

    length: float
    success: int = 0
    failure: int = 0
    restarts: int = 0
    best: float | None = None
    last_q: int = 1
    confirming: bool = False
    collapsed: bool = False
    violation: float | None = None
    epoch_start: int = 0
    relocate: bool = False
    tabu: list[list[float]] = field(default_factory=list)

    def bounds(self, model, center: Tensor) -> tuple[Tensor, Tensor]:
        """(lower, upper) ``d``: the box of side ``length`` around ``center``, each side scaled by
        the objective's lengthscale over their geometric mean, clipped to the cube."""
        dim = center.shape[-1]
        ls = model.covar_module.lengthscale.detach().reshape(-1, dim)[0].double()
        ls = (ls * model.input_transform.ranges.reshape(-1)).clamp(min=1e-6)
        w = ls / ls.mean()
        w = w / w.log().mean().exp()
        half = w * self.length / 2.0
        return (center - half).clamp(0.0, 1.0), (center + half).clamp(0.0, 1.0)

    def confirm(self, length: float) -> None:
        """Start a confirmation around the run's best feasible point at side ``length``."""
        self.length, self.success, self.failure = length, 0, 0
        self.confirming, self.collapsed = True, False
        self.epoch_start, self.relocate = 0, False

    def begin_epoch(self, cfg: TrustRegionConfig, first_row: int) -> None:
        """After a relocating ask: an epoch from told row ``first_row`` at ``tr_length_init``."""
        self.relocate, self.epoch_start, self.length = False, first_row, cfg.tr_length_init
        self.best = self.violation = None  # the epoch's own best is not known before its first tell
        self.success = self.failure = 0

    def reopen(self, cfg: TrustRegionConfig, tabu_center: list[float] | None = None) -> None:
        """Before an ask: a collapsed region restarts; ``tabu_center`` then goes tabu."""
        if self.collapsed:
            self.success = self.failure = 0
            self.confirming = self.collapsed = False
            self.length, self.restarts = cfg.tr_length_init, self.restarts + 1
            if tabu_center is not None:
                self.exhausted(tabu_center)

    def exhausted(self, center: list[float]) -> None:
        """``center`` (search cube) is a local optimum: it goes tabu and the next BO ask relocates."""
        self.tabu.append([float(c) for c in center])
        self.relocate = True

    def update(self, cfg: TrustRegionConfig, dim: int, new_best: float | None, told_tr_points: bool,
               new_violation: float | None = None, near_duplicate: bool = False) -> None:
        """After a tell: count a success or failure of the region's points (``told_tr_points``)
        against the epoch's ``new_best`` (``new_violation`` while none is feasible); resize or restart."""
        new, old = (new_best, self.best) if new_best is not None else (new_violation, self.violation)
        improved = None
        if cfg.trust_region and told_tr_points and new is not None and old is not None:
            improved = new < old - cfg.tr_success_threshold * abs(old)
        if improved is not None:
            if improved:
                self.success, self.failure, self.confirming = self.success + 1, 0, False
            else:
                self.failure, self.success = self.failure + 1, 0
            fail_tol = 1 if self.confirming else (cfg.tr_failure_tol or math.ceil(max(4.0, float(dim)) / self.last_q))
            if not improved and near_duplicate:
                self.failure = max(self.failure, fail_tol)
            if self.success >= cfg.tr_success_tol:
                self.length = min(2.0 * self.length, cfg.tr_length_max)
                self.success = 0
            elif self.failure >= fail_tol:
                self.length /= 2.0
                self.failure = 0
            floor = (max(cfg.tr_length_min, cfg.tr_infeasible_length_min)
                     if new_best is None and cfg.tr_infeasible_length_min is not None else cfg.tr_length_min)
            if self.length < floor:
                if self.confirming:
                    self.collapsed = True
                else:
                    self.length, self.restarts = cfg.tr_length_init, self.restarts + 1
        self.best, self.violation = new_best, new_violation

    def state_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> "TrustRegion":
        return cls(**{**state, "tabu": [[float(c) for c in row] for row in state.get("tabu", [])]})
