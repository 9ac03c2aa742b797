"""BoTorch glue of BO: the constraint sign, the acquisition functions, their optimisation.

Acquisition. ``qLogExpectedImprovement`` (default) or ``qLogNoisyExpectedImprovement`` of
the (negated: BoTorch maximises) objective, weighted by the probability of feasibility
through BoTorch's ``constraints=`` callables. Sign convention, converted in one place
(``botorch_constraints``): our slacks are >= 0 feasible, BoTorch's callables are <= 0
feasible, so each callable is ``-slack / scale``, where ``scale`` is the standard deviation
of that modelled slack over the data: the sigmoid temperature ``eta`` then means "a
fraction of the slack's spread" whatever the slack's units. Known constraints (e.g. the
hover problem's Re, a closed form of the design) are not modelled: their exact slack
enters the acquisition as the same smoothed indicator, ``log sigmoid(slack / (scale
eta))`` added to the log acquisition (``_KnownConstraintWeighted``), and the qLogNEI
baseline keeps only points that satisfy them. While no feasible point is known the
acquisition is the (log) probability of feasibility (``qLogProbabilityOfFeasibility`` plus
the known-constraint terms).

Optimisation (``optimize_acquisition``). Raw candidates from a scrambled Sobol draw in the
box plus the given starts, the best ``num_restarts`` of them improved by L-BFGS-B
(``gen_candidates_scipy``); the best candidate that is not a told or pending point wins.
``posterior_mean_optimum`` is the exploitation step: the GP's own constrained optimum, by
SLSQP on the posterior mean.

Every function here that may touch the global RNG is called by the optimiser inside
``botorch.utils.sampling.manual_seed``; the QMC samplers and raw candidates are seeded
explicitly.
"""

from __future__ import annotations

import warnings
from typing import Callable, Sequence

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.bo.config import BOConfig
from wingbo.optim.slsqp import point_key

__all__ = ["botorch_constraints", "make_acquisition", "optimize_acquisition", "posterior_mean_optimum"]


def botorch_constraints(columns: Sequence[int], scales: Sequence[float]) -> list[Callable[[Tensor], Tensor]]:
    """The one place where our sign convention meets BoTorch's.

    Our slacks: ``s >= 0`` feasible. BoTorch's ``constraints=`` callables: ``c(Y) <= 0``
    feasible. So ``c(Y) = -Y[..., j] / scale_j`` for model output column ``j``; dividing by
    the slack's std makes ``eta`` a fraction of its spread.
    """
    return [(lambda Y, j=int(j), s=float(s): -Y[..., j] / s) for j, s in zip(columns, scales)]


def _known_indicator(X: Tensor, fns: Sequence[Callable[[Tensor], Tensor]], scales: Sequence[float],
                     eta: float) -> Tensor:
    """``sum_q sum_k log sigmoid(slack_k(x_q) / (scale_k eta))`` for ``b x q x d`` X -> ``b``."""
    out = X.new_zeros(X.shape[:-2])
    for fn, s in zip(fns, scales):
        out = out + torch.nn.functional.logsigmoid(fn(X) / (s * eta)).sum(-1)
    return out


def _make_known_weighted(model, base, fns, scales, eta):
    from botorch.acquisition import AcquisitionFunction

    class _KnownConstraintWeighted(AcquisitionFunction):
        """log acquisition + smoothed log indicators of the known (closed-form) constraints."""

        def __init__(self) -> None:
            super().__init__(model=model)
            self.base = base

        def forward(self, X: Tensor) -> Tensor:  # X: b x q x d -> b
            val = self.base(X) if self.base is not None else X.new_zeros(X.shape[:-2])
            return val + _known_indicator(X, fns, scales, eta)

    return _KnownConstraintWeighted()


def make_acquisition(model, cfg: BOConfig, feasibility: bool, slack_scales: Sequence[float],
                     known_fns: Sequence[Callable[[Tensor], Tensor]], known_scales: Sequence[float], seed: int,
                     X_pending: Tensor | None, best_f: float | None = None, X_baseline: Tensor | None = None):
    """The log acquisition function (``b x q x d`` -> ``b``) of one BO proposal.

    model: the GP, outputs ``[objective, modelled slacks...]`` (transformed, see
    ``wingbo.optim.bo.model``); feasibility: no feasible point known yet (log probability of
    feasibility instead of improvement); slack_scales: the std of each modelled slack
    column; known_fns, known_scales: the known constraints' exact slacks (``... x d`` ->
    ``...``) and their std over the data; seed: of the QMC sampler; X_pending: ``p x d``
    points asked but not told (or None); best_f: the best feasible (negated, transformed)
    objective (qLogEI); X_baseline: ``n x d`` baseline points (qLogNEI).
    """
    from botorch.acquisition import qLogExpectedImprovement, qLogNoisyExpectedImprovement
    from botorch.acquisition.logei import qLogProbabilityOfFeasibility
    from botorch.acquisition.objective import GenericMCObjective
    from botorch.sampling import SobolQMCNormalSampler

    cons = botorch_constraints(range(1, 1 + len(slack_scales)), slack_scales)
    sampler = SobolQMCNormalSampler(sample_shape=torch.Size([cfg.mc_samples]), seed=seed)
    if feasibility:
        base = (qLogProbabilityOfFeasibility(model, cons, sampler=sampler, X_pending=X_pending, eta=cfg.eta)
                if cons else None)
    else:
        objective = GenericMCObjective(lambda Yc, X=None: -Yc[..., 0])
        if cfg.acquisition == "qlogei":
            base = qLogExpectedImprovement(model, best_f=best_f, sampler=sampler, objective=objective,
                                           constraints=cons or None, eta=cfg.eta, X_pending=X_pending)
        else:
            base = qLogNoisyExpectedImprovement(model, X_baseline=X_baseline, sampler=sampler, objective=objective,
                                                constraints=cons or None, eta=cfg.eta, X_pending=X_pending,
                                                prune_baseline=True, cache_root=False)
    return _make_known_weighted(model, base, known_fns, known_scales,
                                cfg.known_eta if cfg.known_eta is not None else cfg.eta)


def optimize_acquisition(acq, lb: Tensor, ub: Tensor, starts: Sequence[Tensor], seed: int, avoid: Sequence[Tensor],
                         observed: Tensor, cfg: BOConfig) -> tuple[Tensor | None, float]:
    """The maximiser ``d`` of ``acq`` in the box ``[lb, ub]`` (``d`` each) and its value.

    ``cfg.raw_samples`` scrambled Sobol points (``seed``) and ``starts`` (clipped to the box)
    are scored, the best ``cfg.num_restarts`` improved by L-BFGS-B; the best candidate more
    than 1e-8 (inf-norm) from every point of ``avoid`` and 1e-10 from every row of
    ``observed`` (``n x d``) wins. (None, NaN) when no finite candidate is left.
    """
    from botorch.generation.gen import gen_candidates_scipy

    dim = lb.shape[-1]
    engine = torch.quasirandom.SobolEngine(dim, scramble=True, seed=seed)
    raw = lb + (ub - lb) * engine.draw(cfg.raw_samples, dtype=torch.float64)
    if starts:
        raw = torch.cat([raw, torch.minimum(torch.maximum(torch.stack(list(starts)), lb), ub)])
    with torch.no_grad():
        vals = torch.cat([acq(chunk.unsqueeze(-2)) for chunk in raw.split(256)])
    vals = torch.where(torch.isfinite(vals), vals, torch.full_like(vals, -float("inf")))
    top = torch.argsort(vals, descending=True)[: cfg.num_restarts]
    ic = raw[top].unsqueeze(-2)
    # ABNORMAL line searches are common and harmless here; BoTorch re-enables its own warnings
    # with simplefilter("always"), so record them (and drop them) instead of filtering
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("ignore")
        cands, cvals = gen_candidates_scipy(ic, acq, lower_bounds=lb, upper_bounds=ub,
                                            options={"maxiter": cfg.acq_maxiter, "maxls": cfg.acq_maxls})
    cands = cands.detach().reshape(-1, dim)
    cvals = cvals.detach().reshape(-1)
    # the raw starts compete too (L-BFGS-B can only improve them, but keep them as a safety net)
    allc = torch.cat([cands, raw[top]])
    allv = torch.cat([cvals, vals[top]])
    allv = torch.where(torch.isfinite(allv), allv, torch.full_like(allv, -float("inf")))
    for i in torch.argsort(allv, descending=True).tolist():
        x = allc[i].clamp(0.0, 1.0)
        if not torch.isfinite(allv[i]):
            break
        if all(float((x - a).abs().max()) > 1e-8 for a in avoid) and \
                not bool((observed - x).abs().max(-1).values.le(1e-10).any()):
            return x, float(allv[i])
    return None, float("nan")


def posterior_mean_optimum(model, lb: Tensor, ub: Tensor, starts: Sequence[Tensor], avoid: Sequence[Tensor],
                           observed: Tensor, known_fns: Sequence[Callable[[Tensor], Tensor]],
                           beta: float) -> Tensor | None:
    """argmin ``d`` of the GP mean of the objective s.t. the predicted slacks (mean - beta std)
    >= 0 and the known constraints >= 1e-9, in ``[lb, ub]``, by SLSQP from the first three
    ``starts``. None when no start ends feasible or the optimum lies within 1e-7 of a point
    of ``avoid`` or a row of ``observed`` (``n x d``)."""
    from scipy.optimize import minimize

    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def values(x_np: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        kx = point_key(x_np)
        if kx not in cache:
            x = torch.as_tensor(np.array(x_np, dtype=np.float64)).reshape(1, -1).requires_grad_(True)
            post = model.posterior(x.unsqueeze(0))
            mean = post.mean.reshape(-1)
            outs = [mean[0]]
            if mean.shape[0] > 1:
                cons = mean[1:]
                if beta:
                    cons = cons - beta * post.variance.reshape(-1)[1:].clamp(min=1e-30).sqrt()
                outs += list(cons)
            outs += [fn(x).reshape(()) - 1e-9 for fn in known_fns]  # exact: keep a hair inside
            vals = torch.stack(outs)
            grads = torch.stack([torch.autograd.grad(o, x, retain_graph=True)[0].reshape(-1) for o in outs])
            cache[kx] = (vals.detach().numpy().astype(np.float64), grads.detach().numpy().astype(np.float64))
        return cache[kx]

    bounds = list(zip(lb.tolist(), ub.tolist()))
    cons = [{"type": "ineq", "fun": lambda x: values(x)[0][1:], "jac": lambda x: values(x)[1][1:]}]
    best: tuple[float, np.ndarray] | None = None
    for s0 in list(starts)[:3]:
        x0 = torch.minimum(torch.maximum(s0, lb), ub).numpy()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                res = minimize(lambda x: (values(x)[0][0], values(x)[1][0]), x0, jac=True, method="SLSQP",
                               bounds=bounds, constraints=cons if len(values(x0)[0]) > 1 else [],
                               options={"maxiter": 100, "ftol": 1e-12})
            except (ValueError, RuntimeError, ArithmeticError):
                continue
        x = np.clip(res.x, lb.numpy(), ub.numpy())
        v, _ = values(x)
        if len(v) > 1 and v[1:].min() < -1e-9:
            continue
        if best is None or v[0] < best[0]:
            best = (float(v[0]), x)
    if best is None:
        return None
    xt = torch.as_tensor(best[1], dtype=torch.float64)
    if any(float((xt - a).abs().max()) <= 1e-7 for a in avoid) or \
            bool((observed - xt).abs().max(-1).values.le(1e-7).any()):
        return None
    return xt
