"""The core's BO proposal (``bo_points``): one GP fit per ask, then each point the acquisition's
maximiser with the earlier ones pending (the first may be a model step's). Phases: ``feasibility``
(``-tr``: in a region around the least-violating point), ``tr`` (around the incumbent), ``relocate``
(outside the tabu balls), ``bo`` (no region); ``fallback`` (Sobol) when every fit fails."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.bo.acquisition import is_new, make_acquisition, optimize_acquisition
from wingbo.optim.bo.model import (FIT_JITTERS, TrainingData, fit_gp, hyperparameters, training_data,
                                   with_jitter_retries)

if TYPE_CHECKING:
    from wingbo.optim.bo.optimizer import BayesianOptimizer
    from wingbo.optim.bo.strategies.base import AskState

__all__ = ["AskContext", "bo_points", "region_center"]


@dataclass
class AskContext:
    """What every point of one BO ask shares, in the search cube: ``X_all`` ``n x d``, ``lb``, ``ub``
    ``d``; ``viol`` ``n`` and ``best_f`` (LogEI's incumbent) None while nothing / something is feasible;
    ``search_fns`` the known constraints BO handles (``known_fns`` plus the tabu balls); their stds."""

    model: Any
    phase: str
    viol: Tensor | None
    X_all: Tensor
    pending: list[Tensor]
    lb: Tensor
    ub: Tensor
    starts: list[Tensor]
    search_fns: list
    known_fns: list
    known_scales: list[float]
    slack_scales: list[float]
    best_f: float | None
    tr_info: dict[str, Any]
    t_fit: float


def bo_points(opt: "BayesianOptimizer", k: int, state: "AskState") -> tuple[list[Tensor], list[dict[str, Any]]]:
    """``k`` BO points (problem cube) and their ask infos."""
    seed = int(torch.randint(0, 2 ** 31 - 1, (1,), generator=opt.generator))
    pending = [torch.as_tensor(np.frombuffer(kb, dtype=np.float64).copy()) for kb in opt._pending] + list(state.already)
    if int((~opt.data.failed).sum()) < 2:
        return [opt._sobol_point() for _ in range(k)], [{"phase": "init", "reason": "too few evaluated points for a GP"}] * k
    result, errors = with_jitter_retries(lambda attempt: _propose(opt, k, pending, seed, attempt == 0, state),
                                         FIT_JITTERS, seed)
    if result is not None:
        pts, infos = result
        if infos and infos[0]["phase"] == "relocate":
            opt.trust_region.begin_epoch(opt.cfg.trust_region, len(opt.data))
        for info in infos:
            info.update(fit_attempts=len(errors) + 1, **({"fit_errors": errors} if errors else {}))
        return pts, infos
    return [opt._sobol_point() for _ in range(k)], [{"phase": "fallback", "fallback": "sobol", "reason": errors[-1],
                                                     "fit_errors": errors, "fit_attempts": len(errors)}] * k


def _propose(opt: "BayesianOptimizer", k: int, pending: list[Tensor], seed: int, warm: bool,
             state: "AskState") -> tuple[list[Tensor], list[dict[str, Any]]]:
    cfg = opt.cfg
    train = training_data(opt.data, opt._modelled, cfg.model.log_objective, cfg.model.objective_tail)
    X_all = opt._to_search(train.X)
    pending = [opt._to_search(x) for x in pending]
    t_fit = time.perf_counter()
    model = fit_gp(X_all, train.Y, cfg.model, opt._hypers if warm else None)
    opt._hypers = hyperparameters(model)
    opt._n_bo_asks += 1
    ctx = _context(opt, model, X_all, train, pending, time.perf_counter() - t_fit)
    steps = [s for s in opt.strategies if s.needs_model]
    state.ctx = ctx
    out, infos = [], []  # points (search cube), ask infos
    for j in range(k):
        t_acq = time.perf_counter()
        x, info = None, {}
        if j == 0 and (step := next((s for s in steps if s.wants(state)), None)) is not None:
            p, i = step.propose(state)
            x = (opt.grid.round(p[0]) if opt.grid else p[0]) if p else None
            if x is not None and (not opt.grid or is_new(x, pending, X_all)):
                info = {"phase": ctx.phase, **i[0], "fit_seconds": ctx.t_fit}
            else:
                x = None
        if x is None:
            x, info = _acquisition_point(opt, ctx, j, seed, out)
            if steps and "fallback" not in info:
                info["step"] = "acquisition"
            if not train.log_objective and cfg.model.log_objective:
                info["log_objective"] = "off (non-positive objective values)"
            elif train.n_floored:
                info["log_objective"] = f"{train.n_floored} non-positive values floored"
        info.update(acq_seconds=time.perf_counter() - t_acq, **ctx.tr_info)
        out.append(x)
        infos.append(info)
    return [opt._to_problem(x) for x in out], infos


def _context(opt: "BayesianOptimizer", model, X_all: Tensor, train: TrainingData, pending: list[Tensor],
             t_fit: float) -> AskContext:
    """This ask's phase, region centre, search box, acquisition starts, constraints' scales, incumbent."""
    best, on = opt.data.best_feasible(), opt.cfg.trust_region.trust_region
    phase = "feasibility" if best is None else ("tr" if on else "bo")
    if phase == "tr" and opt.trust_region.relocate:  # the whole box but the tabu balls
        phase = "relocate"
    center, viol = None, (opt._violation() if best is None else None)
    if best is not None:
        center = X_all[opt._region_center()[0]]  # the run's best outside a relocated epoch
    elif on and torch.isfinite(viol).any():
        phase, center = "feasibility-tr", X_all[int(torch.argmin(viol))]
    feas = opt.data.feasible
    slack_scales = [float(train.Y[:, 1 + i].std().clamp(min=1e-12)) for i in range(len(opt._modelled))]
    search_fns = opt._search_fns()
    known_fns, known_scales = list(search_fns), []
    if known_fns:
        ks = torch.stack([fn(X_all) for fn in known_fns], -1)
        known_scales = [float(ks[:, i].std().clamp(min=1e-12)) for i in range(len(known_fns))]
    lb, ub = torch.zeros(opt.dim, dtype=torch.float64), torch.ones(opt.dim, dtype=torch.float64)
    if phase in ("tr", "feasibility-tr"):
        lb, ub = opt.trust_region.bounds(model, center)
    starts = []
    if phase == "relocate":  # the acquisition's optimum outside the exhausted centres' balls
        known_fns, known_scales = known_fns + [lambda X: tabu_slack(opt, X)], known_scales + [TABU_RADIUS]
    elif phase == "tr" and opt.trust_region.epoch_start > 0:
        starts = [center]  # a relocated region: its own centre, not the run's best points
    elif feas.any():
        inf = torch.tensor(float("inf"), dtype=torch.float64)
        order = torch.argsort(torch.where(feas, opt.data.objective, inf))
        starts = [X_all[i] for i in order[: min(5, int(feas.sum()))].tolist()]
    elif center is not None:
        starts = [center]
    best_f = None if phase.startswith("feasibility") else float(train.Y[:, 0][feas].min())
    tr_info = ({"tr_length": opt.trust_region.length, "tr_restarts": opt.trust_region.restarts}
               if phase in ("tr", "feasibility-tr") else {})
    return AskContext(model=model, phase=phase, viol=viol, X_all=X_all, pending=pending, lb=lb, ub=ub,
                      starts=starts, search_fns=search_fns, known_fns=known_fns, known_scales=known_scales,
                      slack_scales=slack_scales, best_f=best_f, tr_info=tr_info, t_fit=t_fit)


#: the max-norm radius (search cube) of the tabu balls around exhausted centres (``relocate``)
TABU_RADIUS = 0.2


def _acquisition_point(opt: "BayesianOptimizer", ctx: AskContext, j: int, seed: int,
                       out: list[Tensor]) -> tuple[Tensor, dict[str, Any]]:
    """The ask's ``j``-th point ``d``, the acquisition's maximiser with ``out`` (this ask's earlier
    points) pending too; a Sobol point when no distinct candidate is left."""
    X_pend = torch.stack(ctx.pending + out) if (ctx.pending or out) else None
    acq = make_acquisition(ctx.model, opt.cfg.acquisition, ctx.best_f is None, ctx.slack_scales, ctx.known_fns,
                           ctx.known_scales, seed + j, X_pend, ctx.best_f)
    x, val = optimize_acquisition(acq, ctx.lb, ctx.ub, ctx.starts, seed + 7919 * (j + 1), ctx.pending + out,
                                  ctx.X_all, opt.cfg.acquisition, opt.grid)
    if x is None:
        return opt._to_search(opt._sobol_point()), {"phase": ctx.phase, "fallback": "sobol",
                                                    "reason": "no distinct candidate",
                                                    "fit_seconds": ctx.t_fit if j == 0 else 0.0}
    return x, {"phase": ctx.phase, "acq_value": val, "fit_seconds": ctx.t_fit if j == 0 else 0.0}


def tabu_slack(opt: "BayesianOptimizer", X: Tensor) -> Tensor:
    """``...``: max-norm distance of ``X`` (``... x d``) to the nearest tabu centre less ``TABU_RADIUS``."""
    centres = torch.tensor(opt.trust_region.tabu, dtype=X.dtype, device=X.device)
    return (X.unsqueeze(-2) - centres).abs().amax(-1).amin(-1) - TABU_RADIUS


def region_center(opt: "BayesianOptimizer") -> tuple[int | None, float | None, float | None]:
    """(the region's centre row, the epoch's best feasible objective, its least violation while none
    is feasible) over the rows from ``epoch_start`` on; a relocated epoch without a usable row: the run's best."""
    n = len(opt.data)
    start = opt.trust_region.epoch_start if opt.trust_region.epoch_start < n else 0
    rows = torch.arange(start, n)
    feas = opt.data.feasible[rows]
    if feas.any():
        obj = torch.where(feas, opt.data.objective[rows], torch.tensor(float("inf"), dtype=torch.float64))
        i = int(rows[torch.argmin(obj)])
        return i, float(opt.data.objective[i]), None
    v = opt._violation()[rows]
    if torch.isfinite(v).any():
        j = int(torch.argmin(v))
        return int(rows[j]), None, float(v[j])
    best = opt.data.best_feasible()
    return (None, None, None) if best is None else (best[0], best[1], None)
