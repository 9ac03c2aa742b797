"""The SCBO-style trust region of BO (``BOConfig.trust_region=True``).

A box centred on the best feasible point, side ``length`` in the unit cube scaled per
dimension by the objective GP's lengthscales (TuRBO weights, geometric mean 1), clipped to
the cube. After each told batch that holds trust-region points: an improvement of the best
feasible objective by more than ``tr_success_threshold`` (relative) is a success, anything
else a failure; ``tr_success_tol`` successes in a row double the length (up to
``tr_length_max``), ``tr_failure_tol`` failures in a row (default ``ceil(max(4, d) / q)``)
halve it; below ``tr_length_min`` (while nothing is feasible: below the larger of it and
``tr_infeasible_length_min``, when set) the region restarts at ``tr_length_init``
(``tr_restart="reset"``, data kept) or stays at the minimum (``"hold"``). With
``tr_duplicate_tol``, a told batch that does not improve and holds a region point within
that distance of an earlier point (the acquisition has collapsed onto the data: the region
has nothing left to offer at this size) halves the length at once. With
``tr_restart_explore = k``, the k BO asks after a restart search the whole box (phase
``explore``; their points count neither as successes nor as failures), so that the region
restarts around the best point they find rather than around the exhausted incumbent.

Relocation (``tr_restart = "relocate"`` or ``"relocate-always"``; TuRBO's restart with the data
kept). The region's history is an *epoch*: the told rows from ``epoch_start`` on (0: all of
them). A restart after an epoch that did not improve the best feasible objective of the whole
run (relative ``tr_success_threshold``; ``"relocate-always"``: after every epoch) marks the
epoch's centre tabu and relocates: the next BO ask maximises the acquisition over the whole box
outside every tabu centre's max-norm ball of radius ``tr_tabu_radius`` (phase ``relocate``), and
a new epoch begins with that point. Its region is centred on the epoch's own best point (the
least-violating one while none of its points is feasible) and counts its successes against the
epoch's own best, so that it can descend into another basin while the incumbent is better. An
epoch that did improve the run's best restarts around the run's incumbent as ``"reset"`` does.
Why: on hover-60g, bo's restarts around the same incumbent never left a local basin (24 % above
the optimum, screens 37 and 38), where the optimum lies at the opposite corner in three
coordinates. bo-grad (``converge_restart = "relocate"``): a run that goes on after convergence
relocates away from the KKT point instead of reopening around it, its polish chains start from
the epoch's best point, and a chain that ends at a KKT point there relocates again
(``BayesianOptimizer._check_convergence``).

Confirmation (bo-grad's convergence check, ``confirm``): the region is re-centred on a point
that satisfies the KKT conditions, at side ``converge_tr_length``; every told batch of region
points that does not improve halves it (failure tolerance 1); below ``tr_length_min`` it is
``collapsed`` (no restart) until the next ask restarts it. An improvement ends the confirmation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

from wingbo.optim.bo.config import BOConfig

__all__ = ["TrustRegion"]


@dataclass
class TrustRegion:
    """The trust region's state.

    length: side in the unit cube (before the lengthscale weights); success, failure: the
    current run of successes / failures; restarts: how often the length was reset; best: the
    best feasible objective of the epoch after the last tell (None while there is none);
    last_q: the batch size of the last ask (for the default failure tolerance). Relocation:
    epoch_start: the first told row of the epoch; epoch_best0: the run's best feasible
    objective when the epoch began; relocate: the next BO ask relocates the region; tabu: the
    centres (search cube, ``d`` each) of the epochs that ended without improving the run's best.
    """

    length: float
    success: int = 0
    failure: int = 0
    restarts: int = 0
    best: float | None = None
    last_q: int = 1
    confirming: bool = False
    collapsed: bool = False
    violation: float | None = None
    explore: int = 0
    epoch_start: int = 0
    epoch_best0: float | None = None
    relocate: bool = False
    tabu: list[list[float]] = field(default_factory=list)

    @classmethod
    def initial(cls, cfg: BOConfig) -> "TrustRegion":
        """The state before any tell: length ``cfg.tr_length_init``."""
        return cls(length=cfg.tr_length_init)

    def bounds(self, model, center: Tensor, lengthscale_weights: bool = True) -> tuple[Tensor, Tensor]:
        """(lower, upper), ``d`` each: the box of side ``length`` around ``center`` (``d``),
        each side scaled by the objective GP's lengthscale relative to their geometric mean
        (``lengthscale_weights``), clipped to the unit cube."""
        dim = center.shape[-1]
        ls = model.covar_module.lengthscale.detach().reshape(-1, dim)[0].double()
        tf = model.input_transform
        rng = (tf.ranges.reshape(-1) if hasattr(tf, "ranges") else torch.ones(dim, dtype=torch.float64))
        ls = (ls * rng).clamp(min=1e-6)
        w = ls / ls.mean()
        w = w / w.log().mean().exp()
        if not lengthscale_weights:
            w = torch.ones_like(w)
        half = w * self.length / 2.0
        return (center - half).clamp(0.0, 1.0), (center + half).clamp(0.0, 1.0)

    def confirm(self, cfg: BOConfig) -> None:
        """Start a confirmation around the run's best feasible point (see the module docstring)."""
        self.length, self.success, self.failure = cfg.converge_tr_length, 0, 0
        self.confirming, self.collapsed = True, False
        self.epoch_start, self.relocate = 0, False

    def begin_epoch(self, cfg: BOConfig, first_row: int, run_best: float | None) -> None:
        """After a relocating ask: the epoch starts at told row ``first_row`` (the relocation
        point's), with ``run_best`` the run's best feasible objective now, at side
        ``tr_length_init``."""
        self.relocate, self.epoch_start, self.epoch_best0 = False, first_row, run_best
        self.length = cfg.tr_length_init
        self.best = self.violation = None  # the epoch's own best is not known before its first tell
        self.success = self.failure = 0

    def _restart(self, cfg: BOConfig, run_best: float | None, center: list[float] | None) -> None:
        """The length fell below ``tr_length_min`` outside a confirmation: reset (or relocate)."""
        self._reset(cfg)
        if not cfg.tr_restart.startswith("relocate") or run_best is None:
            return
        b0 = self.epoch_best0
        stalled = b0 is not None and not run_best < b0 - cfg.tr_success_threshold * abs(b0)
        if (stalled or cfg.tr_restart == "relocate-always") and center is not None:
            self.exhausted(center)
        else:  # the epoch paid: the next one is around the run's incumbent, as "reset"
            self.epoch_start, self.epoch_best0 = 0, run_best

    def reopen(self, cfg: BOConfig, center: list[float] | None = None) -> None:
        """Before an ask: a collapsed region restarts at ``tr_length_init`` (the run went on);
        with ``cfg.converge_restart = "relocate"`` it relocates, ``center`` (the KKT point, search
        cube) going tabu."""
        if self.collapsed:
            self.success, self.failure = 0, 0
            self.confirming = self.collapsed = False
            self._reset(cfg)
            if cfg.converge_restart == "relocate" and center is not None:
                self.exhausted(center)

    def _reset(self, cfg: BOConfig) -> None:
        """A restart: the side back to ``tr_length_init``, counted, the explore asks queued."""
        self.length = cfg.tr_length_init
        self.restarts += 1
        self.explore = cfg.tr_restart_explore

    def exhausted(self, center: list[float]) -> None:
        """``center`` (search cube) is a local optimum: it goes tabu and the next BO ask relocates."""
        self.tabu.append([float(c) for c in center])
        self.relocate = True

    def update(self, new_best: float | None, told_tr_points: bool, cfg: BOConfig, dim: int,
               new_violation: float | None = None, near_duplicate: bool = False,
               run_best: float | None = None, center: list[float] | None = None) -> None:
        """After a tell: ``new_best`` the epoch's best feasible objective now (None: none yet);
        ``told_tr_points``: the told batch holds points proposed in the region. Counts a
        success or a failure, resizes or restarts the region, and remembers ``new_best``.
        While no point of the epoch is feasible (``cfg.tr_infeasible``), ``new_violation``, the
        epoch's least total violation now, plays the objective's part (SCBO).
        ``near_duplicate``: the batch holds a region point within ``cfg.tr_duplicate_tol`` of an
        earlier point. Relocation only: ``run_best``, the run's best feasible objective now
        (None: ``new_best``), and ``center``, the region's centre (search cube)."""
        run_best = new_best if run_best is None else run_best
        if self.epoch_best0 is None and self.epoch_start == 0:
            self.epoch_best0 = run_best  # the first epoch begins with the first feasible point
        improved = None
        if cfg.trust_region and new_best is not None and self.best is not None and told_tr_points:
            improved = new_best < self.best - cfg.tr_success_threshold * abs(self.best)
        elif (cfg.trust_region and new_best is None and new_violation is not None and self.violation is not None
              and told_tr_points):
            improved = new_violation < self.violation - cfg.tr_success_threshold * abs(self.violation)
        if improved is not None:
            if improved:
                self.success += 1
                self.failure = 0
                self.confirming = False
            else:
                self.failure += 1
                self.success = 0
            fail_tol = 1 if self.confirming else (cfg.tr_failure_tol or math.ceil(max(4.0, float(dim)) / self.last_q))
            if not improved and near_duplicate:
                self.failure = max(self.failure, fail_tol)
            if self.success >= cfg.tr_success_tol:
                self.length = min(2.0 * self.length, cfg.tr_length_max)
                self.success = 0
            elif self.failure >= fail_tol:
                self.length /= 2.0
                self.failure = 0
            # while nothing is feasible the region may restart above tr_length_min (BOConfig)
            floor = cfg.tr_length_min
            if new_best is None and cfg.tr_infeasible_length_min is not None:
                floor = max(floor, cfg.tr_infeasible_length_min)
            if self.length < floor:
                if self.confirming:
                    self.collapsed = True
                elif cfg.tr_restart != "hold":
                    self._restart(cfg, run_best, center)
                else:
                    self.length = floor
        self.best = new_best
        self.violation = new_violation

    def state_dict(self) -> dict[str, Any]:
        return {"length": self.length, "success": self.success, "failure": self.failure,
                "restarts": self.restarts, "best": self.best, "last_q": self.last_q,
                "confirming": self.confirming, "collapsed": self.collapsed, "violation": self.violation,
                "explore": self.explore, "epoch_start": self.epoch_start, "epoch_best0": self.epoch_best0,
                "relocate": self.relocate, "tabu": [list(c) for c in self.tabu]}

    @classmethod
    def from_state_dict(cls, state: dict[str, Any], cfg: BOConfig) -> "TrustRegion":
        """The inverse of ``state_dict`` (missing entries: the initial state)."""
        return cls(length=float(state.get("length", cfg.tr_length_init)), success=int(state.get("success", 0)),
                   failure=int(state.get("failure", 0)), restarts=int(state.get("restarts", 0)),
                   best=state.get("best"), last_q=int(state.get("last_q", 1)),
                   confirming=bool(state.get("confirming", False)), collapsed=bool(state.get("collapsed", False)),
                   violation=state.get("violation"), explore=int(state.get("explore", 0)),
                   epoch_start=int(state.get("epoch_start", 0)), epoch_best0=state.get("epoch_best0"),
                   relocate=bool(state.get("relocate", False)),
                   tabu=[[float(c) for c in row] for row in state.get("tabu", [])])
