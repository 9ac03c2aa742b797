"""Constrained Bayesian optimisation on BoTorch/GPyTorch (the main method), in ask/tell form.

``BayesianOptimizer`` (``name = "bo"``) and its gradient-aware variant
``GradientBayesianOptimizer`` (``name = "bo-grad"``) compose the pieces of this package:

* ``config``: ``BOConfig``, every option, validated;
* ``model``: the GP's training data (transforms, failed rows imputed), its fit (warm
  start, jitter retries) and hyperparameters;
* ``acquisition``: qLogEI / qLogNEI x probability of feasibility (or the log probability of
  feasibility alone while no feasible point is known), the known constraints as exact
  smoothed indicators, and the optimisation of the acquisition;
* ``trust_region``: the SCBO-style trust region the acquisition is maximised in;
* ``polish``: bo-grad's SLSQP chains on the evaluator's gradients.

One BO ask: the first ``n_init`` asks return the initial design; then (bo-grad) the polish
chains' next points; then BO points: fit the GP (from the previous hyperparameters), build
the acquisition, maximise it in the trust region (the whole box in the feasibility phase or
without a trust region).

Batches. ``ask(n)`` builds the n points sequentially (greedy): each point is proposed with
the previous ones (and every asked-but-untold point) as ``X_pending``.

Robustness. When every try of the fit (and its use) fails, the point is the next point of a
Sobol stream, and ``last_ask_info`` says so (``{"fallback": "sobol", "reason": ...}``).

Determinism and resume. Every BoTorch/GPyTorch step that may touch the global RNG runs
inside ``botorch.utils.sampling.manual_seed(s)`` with ``s`` drawn from ``self.generator``;
QMC samplers and raw candidates are seeded from ``s`` too. The state is the told data, the
generator, the last hyperparameters, the trust region, the pending points and (polish) the
gradients and chains; the next asks after a round trip are bit-identical.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from types import MappingProxyType
from typing import Any

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.base import Optimizer
from wingbo.optim.bo.acquisition import (make_acquisition, optimize_acquisition, posterior_mean_most_feasible,
                                         posterior_mean_optimum, posterior_mean_slacks, thompson_point)
from wingbo.optim.bo.config import OPTIONS_BEFORE_ADDED, BOConfig
from wingbo.optim.bo.elimination import KnownElimination
from wingbo.optim.bo.model import (TrainingData, fit_gp, hyperparameters, total_violation, training_data,
                                  with_jitter_retries)
from wingbo.optim.bo.local_search import LocalSearch
from wingbo.optim.bo.polish import Polish
from wingbo.optim.bo.trust_region import TrustRegion
from wingbo.optim.slsqp import kkt_check, point_key
from wingbo.problems.base import KnownConstraint, Outcome, Problem
from wingbo.sampling import sample_unit, sobol

__all__ = ["BayesianOptimizer", "GradientBayesianOptimizer"]


@dataclass
class _AskContext:
    """What every point of one BO ask shares (``BayesianOptimizer._context``). Points are in
    BO's search cube: ``center`` ``d`` (None: no region), ``lb``/``ub`` ``d`` (the region's box,
    else the whole cube), ``X_all`` ``n x d`` (every told point), ``starts`` and ``pending``
    lists of ``d``; ``viol`` ``n`` while nothing is feasible (else None). The known constraints
    enter as ``hard`` constraints of the maximisation or as ``known_fns`` indicators
    (``known_scales``: their slacks' std); ``slack_scales``: each modelled output's std;
    ``best_f`` (LogEI's incumbent) or ``X_baseline`` (qLogNEI's); ``tr_info``: the region's
    keys of every ask info; ``t_fit``: the fit's seconds."""

    model: Any
    phase: str
    center: Tensor | None
    viol: Tensor | None
    X_all: Tensor
    pending: list[Tensor]
    lb: Tensor
    ub: Tensor
    starts: list[Tensor]
    search_fns: list
    hard: list
    known_fns: list
    known_scales: list[float]
    slack_scales: list[float]
    acq_cfg: BOConfig
    best_f: float | None
    X_baseline: Tensor | None
    thompson: bool
    tr_info: dict[str, Any]
    t_fit: float

    @property
    def feasibility(self) -> bool:
        """Whether nothing is feasible yet (the acquisition is the log probability of feasibility)."""
        return self.phase.startswith("feasibility")


class BayesianOptimizer(Optimizer):
    """Constrained BO (GP per output, q(Log)EI / qLogNEI x probability of feasibility).

    Args:
        dim, n_constraints, seed, known_constraints: as ``Optimizer``.
        config: a ``BOConfig``; or give its fields as keyword options.

    ``last_ask_info``: ``{"phase": "init" | "feasibility" | "bo" | "tr" | "polish" | "local", ...}``
    with ``tr_length``, ``acq_value``, ``fit_attempts``, and ``fallback``/``reason`` when a
    Sobol point replaced a failed proposal.
    """

    name = "bo"
    options_source = BOConfig  # the options a user may give (type-checked by the registry)
    #: BOConfig's options added since BO's first version at their "before" value
    #: (``config.OPTIONS_BEFORE_ADDED``), and the one ``config()`` entry added with one of them:
    #: ``known_eliminated`` (with known_elimination, a86c408; None: no elimination). bo-grad
    #: inherits them: a bo-grad run that lacks an option resumes with the option's "before" value,
    #: whatever bo-grad's own default now (``_GRAD_DEFAULTS``, e.g. converge_restart).
    options_before_added = MappingProxyType({**OPTIONS_BEFORE_ADDED, "known_eliminated": None})

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0,
                 known_constraints: tuple[KnownConstraint, ...] = (), config: BOConfig | None = None,
                 **options: Any) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints)
        if config is not None and options:
            raise TypeError("give either config or options, not both")
        self.cfg = config if config is not None else BOConfig(**options)
        for kc in self.known_constraints:
            if not 0 <= kc.index < n_constraints:
                raise ValueError(f"known constraint index {kc.index} out of range for {n_constraints} constraints")
        self._known = tuple(kc for kc in self.known_constraints if self.cfg.use_known_constraints)
        known_idx = {kc.index for kc in self._known}
        self._modelled = tuple(j for j in range(n_constraints) if j not in known_idx)
        self.n_init = self.cfg.n_init if self.cfg.n_init is not None else 2 * (dim + 1)
        self._n_init_base = self.n_init  # n_init may grow once (``_resolve_n_init``), never shrink
        self._init_design: Tensor | None = None
        self.trust_region = TrustRegion.initial(self.cfg)
        self.polish = Polish(dim, n_constraints, self.cfg)
        self.local_search = LocalSearch(dim, n_constraints, self.cfg)
        self._pending: dict[bytes, str] = {}      # asked, not told: point_key -> phase
        self._n_fallback = 0                      # Sobol fallback points drawn
        self._fallbacks = 0                       # proposals that fell back
        self._hypers: dict[str, Tensor] | None = None
        self._n_bo_asks = 0
        self._kkt: dict[str, Any] | None = None   # the KKT point a confirmation runs around
        # BO's search cube (wingbo.optim.bo.elimination): one known constraint by construction
        self._elim = (KnownElimination.detect(self._known, dim)
                      if self.cfg.known_elimination and self._known else None)
        self._search_known = tuple(kc for kc in self._known if self._elim is None or kc.index != self._elim.index)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "BayesianOptimizer":
        """An optimiser for ``problem`` (its dim, constraints and known constraints)."""
        allowed = set(BOConfig.__dataclass_fields__)
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise TypeError(f"{cls.__name__} ({cls.name!r}) got unexpected option(s) {unknown}; "
                            f"its options are {sorted(allowed)}")
        return cls(problem.dim, problem.n_constraints, seed=seed,
                   known_constraints=tuple(problem.known_constraints), **options)

    @property
    def wants_gradients(self) -> bool:  # type: ignore[override]
        return bool(self.cfg.polish)

    def config(self) -> dict[str, Any]:
        cfg = asdict(self.cfg)
        cfg["fit_jitters"] = list(cfg["fit_jitters"])
        return {**super().config(), **cfg, "n_init_resolved": self._n_init_base,
                "known_constraints_used": [kc.index for kc in self._known],
                "known_eliminated": None if self._elim is None else {"constraint": self._elim.index,
                                                                     "coordinate": self._elim.j}}

    # ------------------------------------------------------------------ ask
    def _resolve_n_init(self) -> None:
        """bo-grad (``polish_off_init``): once the first ``n_init`` points are told, if the
        objective's gradient is exactly 0 in some coordinate at each of them (no SLSQP chain
        will run, and a cell search only after BO's trust region restarted: ``polish``), the
        initial design goes on to BO's 2 (d + 1) points. Why: bo-grad's smaller design is for
        the polish, which needs a start, not a global model; without the polish it is BO from
        too few points (PressureVessel, 2026-12-16: bo-grad 3.3 % at 100 against bo's 0.363 %).
        A function of the first told points only, so resume recomputes it and it never changes
        back."""
        n0, full = self._n_init_base, 2 * (self.dim + 1)
        if (self.n_init != n0 or n0 >= full or not (self.cfg.polish and self.cfg.polish_off_init)
                or len(self.data) < n0):
            return
        if self.polish.memo.objective_zero_coordinates(points=self.data.u[:n0].numpy()):
            asked = self.initial_design()  # the n0 points already asked stay first
            self.n_init, self._init_design = full, None
            self._init_design = torch.cat([asked, self.initial_design()[n0:]])  # Sobol, SLHD: its prefix

    def initial_design(self) -> Tensor:
        """The ``n_init x d`` initial design (deterministic in ``seed``)."""
        if self._init_design is None:
            kind, n, d = self.cfg.init_design, self.n_init, self.dim
            if kind == "slhd":
                from wingbo.optim.design import slhd

                # an SLHD of fewer than 2 (d + 1) points is rarely of full rank: draw that many, keep n
                self._init_design = slhd(max(n, 2 * (d + 1)), d, torch.Generator().manual_seed(self.seed))[:n]
            else:
                self._init_design = sample_unit(kind, n, d, seed=self.seed)
            self._init_design = self._to_problem(self._init_design)
        return self._init_design

    @property
    def convergence(self) -> str | None:
        """Declared (bo-grad) once a polish chain ended at a KKT point and the trust region
        collapsed around it without improvement (``BOConfig.converge_*``); None otherwise."""
        if not (self.trust_region.collapsed and self._kkt is not None):
            return None
        return (f"the polish ended at a KKT point (evaluation {self._kkt['eval_index']}, "
                f"{self._kkt['check']}) and the trust region around it collapsed below "
                f"{self.cfg.tr_length_min:g} without improvement")

    def _ask(self, n: int) -> Tensor:
        # one BLAS thread: the fits, acquisition and SLSQP problems here are tiny, and
        # OpenBLAS's threads on a busy machine made scipy's L-BFGS-B steps 100x slower (measured)
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            return self._ask_points(n)

    def _ask_points(self, n: int) -> Tensor:
        self.trust_region.last_q = n
        kkt = (self._to_search(self.data.u[self._kkt["eval_index"]]).tolist()
               if self.trust_region.collapsed and self._kkt is not None else None)
        self.trust_region.reopen(self.cfg, kkt)  # a run that goes on after convergence explores again
        points: list[Tensor] = []
        infos: list[dict[str, Any]] = []
        self._resolve_n_init()
        n_init_left = self.n_init - min(self.n_asked, self.n_init)
        if n_init_left > 0:
            k = min(n, n_init_left)
            start = self.n_asked
            points += list(self.initial_design()[start:start + k])
            infos += [{"phase": "init"}] * k
        # why no polish chain may run (read once per ask: it scans every told gradient)
        quantised = self.polish.quantised if self.cfg.polish else []
        polish_off = self.polish.off_reason(quantised) if self.cfg.polish else None
        if self.cfg.polish and polish_off is None and len(points) < n:
            done_before = sum(c.done for c in self.polish.chains)
            bo_restarted = self.trust_region.restarts > 0 or not self.cfg.trust_region
            row, epoch_best, _ = self._region_center()
            start_row = row if self.trust_region.epoch_start > 0 and epoch_best is not None else None
            p, i = self.polish.next_points(n - len(points), points, self.data, self.n_told, self._pending,
                                           quantised, bo_restarted, start_row)
            points += p
            infos += i
            # a cell search's end is no KKT point: the objective's cost in its cells is unseen
            if sum(c.done for c in self.polish.chains) > done_before and not quantised:
                self._check_convergence()
        if self.local_search.active and len(points) < n:
            p, i = self.local_search.next_points(n - len(points), points, self.data, self.n_told, self._pending,
                                                 self.trust_region.restarts, self.trust_region.length)
            points += p
            infos += i
        if len(points) < n:
            p, i = self._bo_points(n - len(points), points)
            if polish_off is not None:
                i = [{**info, "polish": polish_off} for info in i]
            points += p
            infos += i
        if len(self.data) in self.local_search.rugged_shares:  # the ruggedness test ran at this count
            share = self.local_search.rugged_shares[len(self.data)]
            infos = [{**info, "rugged_noise": share} for info in infos]
        u = torch.stack(points).reshape(n, self.dim).clamp(0.0, 1.0)
        for row, info in zip(u.numpy(), infos):
            self._pending[point_key(row)] = info["phase"]
        self.last_ask_info = infos[0] if n == 1 else {"phase": infos[0]["phase"], "points": infos}
        return u

    def _check_convergence(self) -> None:
        """After a polish chain ended: if the best feasible point satisfies the KKT conditions,
        re-centre the trust region on it for the confirmation (``TrustRegion.confirm``). In a
        relocated epoch (``converge_restart = "relocate"``): if the epoch's best point does, it
        goes tabu and the region relocates again (the run's convergence was declared before)."""
        relocated = self.trust_region.epoch_start > 0 and self.cfg.converge_restart == "relocate"
        if relocated:
            row, value, _ = self._region_center()
            best = None if value is None else (row, value)
        else:
            best = self.data.best_feasible()
        rec = None if best is None else self.polish.memo.get(self.data.u[best[0]].numpy())
        if rec is None or not self.cfg.trust_region:
            return
        _obj, og, sl, sg, bad = rec
        check = kkt_check(self.data.u[best[0]].numpy(), og, sl, sg, self.cfg.converge_active_tol)
        if bad or not check.satisfied(self.cfg.converge_kkt_tol):
            return
        if relocated:
            self.trust_region.exhausted(self._to_search(self.data.u[best[0]]).tolist())
            return
        self._kkt = {"eval_index": int(best[0]), "check": check.describe()}
        self.trust_region.confirm(self.cfg)

    def _sobol_point(self) -> Tensor:
        x = self._to_problem(sobol(1, self.dim, seed=self.seed, skip=self.n_init + self._n_fallback))[0]
        self._n_fallback += 1
        return x

    def _to_search(self, u: Tensor) -> Tensor:
        """Problem-cube points ``... x d`` -> BO's search cube (the same without elimination)."""
        return u if self._elim is None else self._elim.to_search(u)

    def _to_problem(self, v: Tensor) -> Tensor:
        """BO's search cube -> the problem's cube."""
        return v if self._elim is None else self._elim.to_problem(v)

    def _search_fns(self) -> list:
        """The known constraints BO still handles, as functions of search-cube points."""
        if self._elim is None:
            return [kc.fn for kc in self._search_known]
        return [(lambda v, fn=kc.fn: fn(self._elim.to_problem(v))) for kc in self._search_known]

    def _known_slacks(self, X: Tensor) -> Tensor:
        """``... x k`` exact slacks of the known constraints BO handles, at search-cube points."""
        fns = self._search_fns()
        if not fns:
            return X.new_zeros(X.shape[:-1] + (0,))
        return torch.stack([fn(X) for fn in fns], -1)

    def _fit_model(self, X: Tensor, Y: Tensor, warm: dict[str, Tensor] | None = None, optimise: bool = True,
                   endgame: bool = False):
        """``wingbo.optim.bo.model.fit_gp`` with this optimiser's settings (a method, so that
        tests can force failures here); ``endgame``: with ``cfg.endgame_noise`` as the noise, or
        with the noise inferred (``cfg.infer_noise == "endgame"``)."""
        cfg = self.cfg
        if endgame and cfg.endgame_noise is not None:
            cfg = replace(cfg, fixed_noise=cfg.endgame_noise)
        if endgame and cfg.infer_noise == "endgame":
            cfg = replace(cfg, infer_noise="always")
        return fit_gp(X, Y, cfg, warm, optimise)

    # ------------------------------------------------------------------ BO proposals
    def _bo_points(self, k: int, already: list[Tensor]) -> tuple[list[Tensor], list[dict[str, Any]]]:
        seed = int(torch.randint(0, 2 ** 31 - 1, (1,), generator=self.generator))
        pending = [torch.as_tensor(np.frombuffer(kb, dtype=np.float64).copy()) for kb in self._pending] + list(already)
        n_ok = int((~self.data.failed).sum())
        if n_ok < 2:
            pts = [self._sobol_point() for _ in range(k)]
            return pts, [{"phase": "init", "reason": "too few evaluated points for a GP"}] * k
        result, errors = with_jitter_retries(lambda attempt: self._propose(k, pending, seed, warm=attempt == 0),
                                             self.cfg.fit_jitters, seed)
        if result is not None:
            pts, infos = result
            if infos and infos[0]["phase"] == "explore":
                self.trust_region.explore = max(0, self.trust_region.explore - k)
            elif infos and infos[0]["phase"] == "relocate":
                best = self.data.best_feasible()
                self.trust_region.begin_epoch(self.cfg, len(self.data), None if best is None else best[1])
            for info in infos:
                info["fit_attempts"] = len(errors) + 1
                if errors:
                    info["fit_errors"] = errors
            return pts, infos
        self._fallbacks += k
        pts = [self._sobol_point() for _ in range(k)]
        reason = errors[-1] if errors else "unknown"
        return pts, [{"phase": "fallback", "fallback": "sobol", "reason": reason, "fit_errors": errors,
                      "fit_attempts": len(errors)}] * k

    def _violation(self) -> Tensor:
        """``n``: each told point's total constraint violation (``model.total_violation``, in the
        units of the initial design's slacks)."""
        return total_violation(self.data, self.n_init)

    def _propose(self, k: int, pending: list[Tensor], seed: int,
                 warm: bool = True) -> tuple[list[Tensor], list[dict[str, Any]]]:
        """``k`` BO points (fit, acquisition, its maximisation) and their ask infos: the GP is
        fitted once (``_region``: on which points, around which centre), then each point is the
        ask's model step (``_model_step_kind``: the first point only), a Thompson sample, or the
        acquisition's maximiser, in that order of precedence."""
        cfg = self.cfg
        train = training_data(self.data, self._modelled, cfg.log_objective, cfg.constraint_transform,
                              cfg.objective_tail, cfg.log_objective_floor,
                              self.n_init if cfg.constraint_scale_init else None)
        X_all = self._to_search(train.X)
        pending = [self._to_search(x) for x in pending]
        phase, center, idx, endgame, viol = self._region(X_all)
        t_fit = time.perf_counter()
        reuse = warm and self._hypers is not None and self._n_bo_asks % cfg.refit_every != 0
        warm_hypers = self._hypers if (warm and (cfg.warm_start or reuse)) else None
        model = self._fit_model(X_all[idx], train.Y[idx], warm_hypers, optimise=not reuse, endgame=endgame)
        self._hypers = hyperparameters(model)
        self._n_bo_asks += 1
        ctx = self._context(model, phase, center, viol, X_all, idx, train, pending, time.perf_counter() - t_fit)
        step = self._model_step_kind(ctx, endgame)
        # the predicted slacks as hard constraints (egobox's "mean constraint"); one model for every point of the batch
        mean_slacks = (posterior_mean_slacks(model, len(ctx.slack_scales))
                       if cfg.constraint_infill == "mean" and not ctx.feasibility and ctx.slack_scales else [])
        out: list[Tensor] = []
        infos: list[dict[str, Any]] = []
        for j in range(k):
            t_acq = time.perf_counter()
            x, proposed_by = None, "acquisition"
            if j == 0 and step is not None:
                x, proposed_by = self._model_step(ctx, step, seed), step
                info = {"phase": phase, "step": step, "fit_seconds": ctx.t_fit}
            if x is None and ctx.thompson:
                known_scales = ctx.known_scales if ctx.known_fns else [1.0] * len(ctx.search_fns)
                x, val = thompson_point(model, ctx.lb, ctx.ub, center if phase == "tr" else None, ctx.slack_scales,
                                        ctx.search_fns, known_scales, pending + out, X_all, seed + 7919 * (j + 1),
                                        cfg.ts_candidates)
                info, proposed_by = {"phase": phase, "step": "thompson", "ts_value": val,
                                     "fit_seconds": ctx.t_fit if j == 0 else 0.0}, "thompson"
            if x is None:
                (x, info), proposed_by = self._acquisition_point(ctx, j, seed, out, mean_slacks), "acquisition"
            info.update(acq_seconds=time.perf_counter() - t_acq, **ctx.tr_info)
            if proposed_by == "acquisition":  # its points (and fallbacks) say how the log objective went
                if not train.log_objective and cfg.log_objective:
                    info["log_objective"] = "off (non-positive objective values)"
                elif train.n_floored:
                    info["log_objective"] = f"{train.n_floored} non-positive values floored"
            out.append(x)
            infos.append(info)
        return [self._to_problem(x) for x in out], infos

    def _region(self, X_all: Tensor) -> tuple[str, Tensor | None, Tensor, bool, Tensor | None]:
        """This ask's phase, the trust region's centre (search cube, ``d``; None: no region),
        the rows the GP is fitted on (``n'`` indices), whether the region is in its end-game
        (side <= ``exploit_tr_length``) and, while nothing is feasible, each told point's total
        violation (``n``; else None). ``X_all``: every told point, search cube, ``n x d``."""
        cfg = self.cfg
        best = self.data.best_feasible()
        phase = "feasibility" if best is None else ("tr" if cfg.trust_region else "bo")
        if phase == "tr" and self.trust_region.explore > 0:  # after a restart: the whole box
            phase = "explore"
        elif phase == "tr" and cfg.explore_every > 0 and (self._n_bo_asks + 1) % cfg.explore_every == 0:
            phase = "explore"  # this ask's number is n_bo_asks + 1 (counted at the fit)
        elif phase == "tr" and self.trust_region.relocate:  # the whole box but the tabu balls
            phase = "relocate"
        idx = torch.arange(X_all.shape[0])
        center = None
        endgame = (cfg.exploit_tr_length is not None and phase == "tr"
                   and self.trust_region.length <= cfg.exploit_tr_length)
        viol = self._violation() if best is None else None  # the region's centre, the feasibility step's starts
        if best is not None:
            center = X_all[self._region_center()[0]]  # the run's best outside a relocated epoch
            local = cfg.endgame_local_points if endgame and cfg.endgame_local_points is not None \
                else cfg.tr_local_points
            if phase == "tr" and local is not None and X_all.shape[0] > local:
                idx = torch.argsort((X_all - center).norm(dim=-1))[:local]
        elif cfg.trust_region and cfg.tr_infeasible and torch.isfinite(viol).any():
            phase = "feasibility-tr"
            center = X_all[int(torch.argmin(viol))]
        return phase, center, idx, endgame, viol

    def _context(self, model, phase: str, center: Tensor | None, viol: Tensor | None, X_all: Tensor, idx: Tensor,
                 train: TrainingData, pending: list[Tensor], t_fit: float) -> "_AskContext":
        """What every point of this ask shares (``_AskContext``): the search box, the acquisition's
        starts, the known constraints and the slacks' scales, the incumbent's value or (qLogNEI)
        the baseline, from the GP's rows ``idx``."""
        cfg = self.cfg
        feas = self.data.feasible
        slack_scales = [float(train.Y[:, 1 + i].std().clamp(min=1e-12)) for i in range(len(self._modelled))]
        search_fns = self._search_fns()
        hard = search_fns if cfg.known_handling == "hard" else []
        known_fns = [] if hard else search_fns
        known_scales = []
        if known_fns:
            ks = self._known_slacks(X_all)
            known_scales = [float(ks[:, i].std().clamp(min=1e-12)) for i in range(len(known_fns))]
        lb, ub = torch.zeros(self.dim, dtype=torch.float64), torch.ones(self.dim, dtype=torch.float64)  # the cube
        if phase in ("tr", "feasibility-tr"):
            lb, ub = self.trust_region.bounds(model, center, cfg.tr_lengthscale_weights)
        starts = []
        if phase == "relocate":  # the acquisition's optimum outside the exhausted centres' balls
            if cfg.known_handling == "hard":
                hard = hard + [self._tabu_slack]
            else:
                known_fns, known_scales = known_fns + [self._tabu_slack], known_scales + [cfg.tr_tabu_radius]
        elif phase == "tr" and self.trust_region.epoch_start > 0:
            starts = [center]  # a relocated region: its own centre, not the run's best points
        elif feas.any():
            inf = torch.tensor(float("inf"), dtype=torch.float64)
            order = torch.argsort(torch.where(feas, self.data.objective, inf))
            starts = [X_all[i] for i in order[: min(5, int(feas.sum()))].tolist()]
        elif center is not None:
            starts = [center]
        feasibility = phase.startswith("feasibility")
        # Thompson sampling takes the region's (or, without one, the box's) points; the other
        # phases keep the analytic LogEI / LogCEI / log PoF
        acq_cfg = replace(cfg, acquisition="logei") if cfg.acquisition == "ts" else cfg
        best_f = X_baseline = None
        if not feasibility and acq_cfg.acquisition in ("qlogei", "logei"):
            best_f = float(train.Y[:, 0][feas].min())
        elif not feasibility:
            X = X_all[idx]
            okb = ~self.data.failed[idx]
            if search_fns:
                okb = okb & (self._known_slacks(X) >= 0).all(-1)
            X_baseline = X[okb] if okb.any() else X
        tr_info = ({"tr_length": self.trust_region.length, "tr_restarts": self.trust_region.restarts}
                   if phase in ("tr", "feasibility-tr") else {})
        return _AskContext(model=model, phase=phase, center=center, viol=viol, X_all=X_all, pending=pending,
                           lb=lb, ub=ub, starts=starts, search_fns=search_fns, hard=hard, known_fns=known_fns,
                           known_scales=known_scales, slack_scales=slack_scales, acq_cfg=acq_cfg, best_f=best_f,
                           X_baseline=X_baseline, thompson=cfg.acquisition == "ts" and phase in ("tr", "bo"),
                           tr_info=tr_info, t_fit=t_fit)

    def _model_step_kind(self, ctx: "_AskContext", endgame: bool) -> str | None:
        """The model step this ask's first point takes instead of the acquisition's maximiser
        ("exploit": the GP's constrained mean optimum in the region's end-game, every
        ``exploit_every``-th ask; "global-exploit": the same over the whole box, every
        ``global_exploit_every``-th; "feasibility-exploit": while nothing is feasible, every
        ``feasibility_exploit_every``-th ask after ``feasibility_exploit_after``), or None.
        Counted with ``_n_bo_asks`` after this ask's fit."""
        cfg, n = self.cfg, self._n_bo_asks
        if (not ctx.feasibility and cfg.exploit_every > 0 and (n - 1) % cfg.exploit_every == cfg.exploit_every - 1
                and (cfg.exploit_tr_length is None or endgame)
                and ctx.phase != "relocate"):  # the GP's optimum ignores the tabu
            return "exploit"
        if (ctx.phase == "tr" and cfg.global_exploit_every > 0 and n % cfg.global_exploit_every == 0
                and self.trust_region.restarts >= cfg.global_exploit_after_restarts):
            return "global-exploit"
        # every BO ask before the first feasible point is a feasibility ask, so the asks that
        # found nothing feasible before this one number n - 1
        past_delay = n - 1 - cfg.feasibility_exploit_after
        if (ctx.feasibility and cfg.feasibility_exploit_every > 0 and past_delay >= 0
                and past_delay % cfg.feasibility_exploit_every == cfg.feasibility_exploit_every - 1):
            return "feasibility-exploit"
        return None

    def _model_step(self, ctx: "_AskContext", step: str, seed: int) -> Tensor | None:
        """The point (search cube, ``d``) of ``step`` (``_model_step_kind``), or None where it has
        none (then the acquisition proposes); ``seed``: the global step's Sobol starts."""
        if step == "exploit":
            return posterior_mean_optimum(ctx.model, ctx.lb, ctx.ub, ctx.starts, ctx.pending, ctx.X_all,
                                          ctx.search_fns, self.cfg.exploit_beta)
        if step == "global-exploit":
            lo, hi = torch.zeros(self.dim, dtype=torch.float64), torch.ones(self.dim, dtype=torch.float64)
            starts = [ctx.center] + self._mean_feasible_lowest(ctx.model, ctx.search_fns, 2, seed)
            return posterior_mean_optimum(ctx.model, lo, hi, starts, ctx.pending, ctx.X_all, ctx.search_fns,
                                          self.cfg.exploit_beta)
        least = [ctx.X_all[i] for i in torch.argsort(ctx.viol)[:3].tolist()]
        x = None
        if self.cfg.feasibility_step == "optimum":
            x = posterior_mean_optimum(ctx.model, ctx.lb, ctx.ub, least, ctx.pending, ctx.X_all, ctx.search_fns, 0.0)
        if x is None:
            x = posterior_mean_most_feasible(ctx.model, ctx.lb, ctx.ub, least, ctx.pending, ctx.X_all, ctx.search_fns,
                                             ctx.slack_scales, self.cfg.feasibility_margin)
        return x

    def _acquisition_point(self, ctx: "_AskContext", j: int, seed: int, out: list[Tensor],
                           mean_slacks: list) -> tuple[Tensor, dict[str, Any]]:
        """The ``j``-th point of the ask (search cube, ``d``) as the acquisition's maximiser, with
        ``out`` (this ask's earlier points) and the pending points as ``X_pending``; a Sobol point
        when the maximisation finds no distinct candidate. With ``mean_slacks``, first the log EI
        of the objective alone subject to them."""
        cfg = self.cfg
        X_pend = torch.stack(ctx.pending + out) if (ctx.pending or out) else None
        x, infill = None, None
        if mean_slacks:  # log EI of the objective alone, s.t. the predicted slacks >= 0
            acq = make_acquisition(ctx.model, ctx.acq_cfg, ctx.feasibility, [], ctx.known_fns, ctx.known_scales,
                                   seed + j, X_pend, ctx.best_f, ctx.X_baseline)
            x, val = optimize_acquisition(acq, ctx.lb, ctx.ub, ctx.starts, seed + 7919 * (j + 1), ctx.pending + out,
                                          ctx.X_all, cfg, ctx.hard + mean_slacks)
            infill = "mean" if x is not None else "probability (no candidate predicted feasible)"
        if x is None:
            acq = make_acquisition(ctx.model, ctx.acq_cfg, ctx.feasibility, ctx.slack_scales, ctx.known_fns,
                                   ctx.known_scales, seed + j, X_pend, ctx.best_f, ctx.X_baseline)
            x, val = optimize_acquisition(acq, ctx.lb, ctx.ub, ctx.starts, seed + 7919 * (j + 1), ctx.pending + out,
                                          ctx.X_all, cfg, ctx.hard)
        if x is None:
            self._fallbacks += 1
            return self._to_search(self._sobol_point()), {"phase": ctx.phase, "fallback": "sobol",
                                                          "reason": "no distinct candidate",
                                                          "fit_seconds": ctx.t_fit if j == 0 else 0.0}
        info = {"phase": ctx.phase, "acq_value": val}
        if cfg.exploit_every or cfg.feasibility_exploit_every or cfg.global_exploit_every:
            info["step"] = "acquisition"
        if infill is not None:
            info["infill"] = infill
        info["fit_seconds"] = ctx.t_fit if j == 0 else 0.0
        return x, info

    def _mean_feasible_lowest(self, model, known_fns, n: int, seed: int) -> list[Tensor]:
        """The ``n`` points (search cube, ``d`` each) of lowest posterior-mean objective among
        ``raw_samples`` scrambled Sobol points over the search cube whose predicted modelled
        slacks and known slacks are >= 0 (fewer when fewer are)."""
        pts = torch.quasirandom.SobolEngine(self.dim, scramble=True, seed=seed).draw(
            self.cfg.raw_samples, dtype=torch.float64)
        with torch.no_grad():
            mean = model.posterior(pts).mean.reshape(pts.shape[0], -1)
        ok = (mean[:, 1:] >= 0).all(-1) if mean.shape[1] > 1 else torch.ones(pts.shape[0], dtype=torch.bool)
        for fn in known_fns:
            ok &= fn(pts).reshape(-1) >= 0
        order = torch.argsort(torch.where(ok, mean[:, 0], torch.tensor(float("inf"), dtype=torch.float64)))
        return [pts[i] for i in order[: min(n, int(ok.sum()))].tolist()]

    # ------------------------------------------------------------------ tell
    def _region_center(self) -> tuple[int | None, float | None, float | None]:
        """The trust region's centre row, the best feasible objective of its epoch (None: none
        feasible) and, while none is, the epoch's least total violation (else None); the
        epoch: the told rows from ``epoch_start`` on (``trust_region``'s relocation; all rows
        outside a relocated epoch, or while its first point is untold). (None, None, None)
        while no row is usable; a relocated epoch with no usable row: the run's best."""
        n = len(self.data)
        start = self.trust_region.epoch_start if self.trust_region.epoch_start < n else 0
        rows = torch.arange(start, n)
        feas = self.data.feasible[rows]
        if feas.any():
            obj = torch.where(feas, self.data.objective[rows], torch.tensor(float("inf"), dtype=torch.float64))
            i = int(rows[torch.argmin(obj)])
            return i, float(self.data.objective[i]), None
        v = self._violation()[rows]
        if torch.isfinite(v).any():
            j = int(torch.argmin(v))
            return int(rows[j]), None, float(v[j])
        best = self.data.best_feasible()
        return (None, None, None) if best is None else (best[0], best[1], None)

    def _tabu_slack(self, X: Tensor) -> Tensor:
        """``...``: the max-norm distance of search-cube points ``X`` (``... x d``) to the nearest
        tabu centre less ``cfg.tr_tabu_radius`` (>= 0: outside every ball)."""
        centres = torch.tensor(self.trust_region.tabu, dtype=X.dtype, device=X.device)
        return (X.unsqueeze(-2) - centres).abs().amax(-1).amin(-1) - self.cfg.tr_tabu_radius

    def _tell(self, u: Tensor, outcome: Outcome) -> None:
        phases = [self._pending.pop(point_key(row), None) for row in u.numpy()]
        self.polish.tell(u, outcome)
        self.local_search.tell(u, outcome)
        best = self.data.best_feasible()
        row, region_best, viol = self._region_center()  # the epoch's (the run's outside a relocation)
        center = None if row is None else self._to_search(self.data.u[row]).tolist()
        self.trust_region.update(region_best, any(p in ("tr", "feasibility-tr") for p in phases), self.cfg,
                                 self.dim, viol if self.cfg.tr_infeasible else None, self._near_duplicate(u, phases),
                                 run_best=None if best is None else best[1], center=center)

    def _near_duplicate(self, u: Tensor, phases: list[str | None]) -> bool:
        """Whether a told region point (``u``: the told batch, ``n x d``, the last rows of
        ``self.data``) lies within ``cfg.tr_duplicate_tol`` (max-norm) of an earlier point."""
        tol = self.cfg.tr_duplicate_tol
        earlier = self.data.u[: len(self.data) - u.shape[0]]
        if tol is None or len(earlier) == 0:
            return False
        return any(ph in ("tr", "feasibility-tr") and float((earlier - row).abs().max(-1).values.min()) < tol
                   for row, ph in zip(u, phases))

    # ------------------------------------------------------------------ state
    def _extra_state(self) -> dict[str, Any]:
        return {"tr": self.trust_region.state_dict(), "pending": [(k, v) for k, v in self._pending.items()],
                "n_fallback": self._n_fallback, "fallbacks": self._fallbacks, "hypers": self._hypers,
                "n_bo_asks": self._n_bo_asks, "kkt": self._kkt, **self.polish.state_dict(self.data),
                **self.local_search.state_dict()}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        self.trust_region = TrustRegion.from_state_dict(state.get("tr", {}), self.cfg)
        self._pending = {k: v for k, v in state.get("pending", [])}
        self._n_fallback = int(state.get("n_fallback", 0))
        self._fallbacks = int(state.get("fallbacks", 0))
        self._hypers = state.get("hypers")
        self._n_bo_asks = int(state.get("n_bo_asks", 0))
        self._kkt = state.get("kkt")
        self.polish.load_state_dict(state, self.data)
        self.local_search.load_state_dict(state, self.data)


class GradientBayesianOptimizer(BayesianOptimizer):
    """BO with a gradient polish (``polish=True``; see ``wingbo.optim.bo.polish``).
    ``name = "bo-grad"``, ``wants_gradients = True``."""

    name = "bo-grad"

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0,
                 known_constraints: tuple[KnownConstraint, ...] = (), config: BOConfig | None = None,
                 **options: Any) -> None:
        if config is None:
            options = {**_GRAD_DEFAULTS, "n_init": dim + 2, **options}
        super().__init__(dim, n_constraints, seed, known_constraints, config, **options)


#: defaults of the gradient-aware variant (on top of BOConfig's; and n_init = d + 2: the polish
#: needs a start, not a global model, and every evaluation before it is one more to the optimum;
#: no exploitation step: its chains do the local work, and with bo's step one welded-beam seed
#: ended at 29 %, screen 19 in the README; no feasibility step: on Ackley-10 it found the first
#: feasible point sooner but ended at 3.05 against 2.61 at 100, screen 29; after convergence the
#: run goes on away from the KKT point, converge_restart = "relocate": level with "reset" on
#: every problem at 100, screen 41, and on hover-60g to 200 with polish_restore it took the seed
#: converged in the 24 % basin to the optimum, screen 43; no derivative-free local search: its
#: gradient chains are the local phase, and bo-grad with both was not screened)
_GRAD_DEFAULTS: dict[str, Any] = {"polish": True, "exploit_every": 0, "feasibility_exploit_every": 0,
                                  "converge_restart": "relocate", "local_search": "none"}
