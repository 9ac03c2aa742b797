"""BoTorch glue of BO: the constraint sign, the acquisition functions and their optimisation, and
the model steps' SLSQP on the posterior mean."""

from __future__ import annotations

import warnings
from typing import Callable, Sequence

import numpy as np
import torch
from botorch.acquisition import AcquisitionFunction, qLogExpectedImprovement
from botorch.acquisition.analytic import _log_ei_helper
from botorch.acquisition.logei import qLogProbabilityOfFeasibility
from botorch.acquisition.objective import GenericMCObjective
from botorch.generation.gen import gen_candidates_scipy
from botorch.sampling import SobolQMCNormalSampler
from botorch.utils.probability.utils import log_ndtr
from scipy.optimize import minimize
from torch import Tensor

from wingbo.optim.bo.config import AcquisitionConfig
from wingbo.optim.bo.discrete import StepGrid
from wingbo.optim.bo.model import FastPosterior
from wingbo.optim.slsqp import point_key

__all__ = ["botorch_constraints", "make_acquisition", "optimize_acquisition", "posterior_mean_most_feasible",
           "posterior_mean_optimum"]

#: L-BFGS-B iterations and line-search steps per iteration of the acquisition's optimisation
ACQ_MAXITER, ACQ_MAXLS = 40, 10


def botorch_constraints(columns: Sequence[int], scales: Sequence[float]) -> list[Callable[[Tensor], Tensor]]:
    """``c(Y) = -Y[..., j] / scale_j`` (BoTorch's sign, <= 0 feasible) of each output column ``j``
    (>= 0 feasible); the scale (the slack's std) makes ``eta`` a fraction of it."""
    return [(lambda Y, j=int(j), s=float(s): -Y[..., j] / s) for j, s in zip(columns, scales)]


class _KnownWeighted(AcquisitionFunction):
    """``base`` (or 0) + ``sum_q sum_k log sigmoid(slack_k(x_q) / (scale_k eta))``, ``b x q x d`` -> ``b``:
    the known (closed-form) constraints as smoothed indicators."""

    def __init__(self, model, base, fns, scales, eta: float) -> None:
        super().__init__(model=model)
        self.base, self.fns, self.scales, self.eta = base, fns, scales, eta

    def forward(self, X: Tensor) -> Tensor:
        val = self.base(X) if self.base is not None else X.new_zeros(X.shape[:-2])
        ind = X.new_zeros(X.shape[:-2])
        for fn, s in zip(self.fns, self.scales):
            ind = ind + torch.nn.functional.logsigmoid(fn(X) / (s * self.eta)).sum(-1)
        return val + ind


class _FastLogCEI(AcquisitionFunction):
    """BoTorch's ``LogConstrainedExpectedImprovement`` (``LogProbabilityOfFeasibility`` when
    ``feasibility``) of output 0 to minimise, slacks in outputs ``1..n_slacks`` feasible at >= 0,
    on ``FastPosterior``: the same values (tested) at a fraction of the cost; ``b x 1 x d`` -> ``b``."""

    def __init__(self, model, feasibility: bool, n_slacks: int, best_f: float | None) -> None:
        super().__init__(model=model)
        self.post, self.feasibility, self.n_slacks, self.best_f = FastPosterior(model), feasibility, n_slacks, best_f

    def forward(self, X: Tensor) -> Tensor:
        mean, var = self.post(X.reshape(-1, X.shape[-1]))
        sigma, k = var.clamp_min(1e-12).sqrt(), self.n_slacks
        out = X.new_zeros(mean.shape[0])
        if not self.feasibility:
            out = _log_ei_helper((self.best_f - mean[:, 0]) / sigma[:, 0]) + sigma[:, 0].log()
        if k:  # our sign: P(s >= 0) = Phi(mean / sigma)
            out = out + log_ndtr(mean[:, 1:1 + k] / sigma[:, 1:1 + k]).sum(-1)
        return out.reshape(X.shape[:-2])


def make_acquisition(model, cfg: AcquisitionConfig, feasibility: bool, slack_scales: Sequence[float],
                     known_fns: Sequence[Callable[[Tensor], Tensor]], known_scales: Sequence[float], seed: int,
                     X_pending: Tensor | None, best_f: float | None = None):
    """The log acquisition (``b x q x d`` -> ``b``): analytic log CEI (log PoF while nothing is
    feasible) for one point, qLogEI (qLogPoF) with ``X_pending`` ``p x d``; each constraint scaled
    by its std (``slack_scales``, ``known_scales``); ``best_f`` the best transformed objective."""
    if X_pending is None:  # feasibility without modelled slacks: the known constraints' indicators alone
        base = _FastLogCEI(model, feasibility, len(slack_scales), best_f) if (
            not feasibility or len(slack_scales)) else None
    else:
        cons = botorch_constraints(range(1, 1 + len(slack_scales)), slack_scales)
        sampler = SobolQMCNormalSampler(sample_shape=torch.Size([cfg.mc_samples]), seed=seed)
        if feasibility:
            base = (qLogProbabilityOfFeasibility(model, cons, sampler=sampler, X_pending=X_pending, eta=cfg.eta)
                    if cons else None)
        else:
            objective = GenericMCObjective(lambda Yc, X=None: -Yc[..., 0])
            base = qLogExpectedImprovement(model, best_f=None if best_f is None else -best_f, sampler=sampler,
                                           objective=objective, constraints=cons or None, eta=cfg.eta,
                                           X_pending=X_pending)
    return _KnownWeighted(model, base, known_fns, known_scales, cfg.known_eta)


def _finite(v: Tensor) -> Tensor:
    return torch.where(torch.isfinite(v), v, torch.full_like(v, -float("inf")))


def optimize_acquisition(acq, lb: Tensor, ub: Tensor, starts: Sequence[Tensor], seed: int, avoid: Sequence[Tensor],
                         observed: Tensor, cfg: AcquisitionConfig,
                         grid: StepGrid | None = None) -> tuple[Tensor | None, float]:
    """The maximiser ``d`` of ``acq`` in ``[lb, ub]`` and its value: Sobol points and ``starts``
    scored, the best improved by L-BFGS-B, rounded onto ``grid`` and rescored (``optimize_acqf``'s
    post-processing); the best one 1e-8 from ``avoid``, 1e-10 from ``observed`` ``n x d``; else (None, NaN)."""
    dim = lb.shape[-1]
    engine = torch.quasirandom.SobolEngine(dim, scramble=True, seed=seed)
    raw = lb + (ub - lb) * engine.draw(cfg.raw_samples, dtype=torch.float64)
    if starts:
        raw = torch.cat([raw, torch.stack(list(starts)).clamp(lb, ub)])
    with torch.no_grad():
        vals = _finite(torch.cat([acq(chunk.unsqueeze(-2)) for chunk in raw.split(256)]))
    top = torch.argsort(vals, descending=True)[: cfg.num_restarts]
    # ABNORMAL line searches are harmless; BoTorch re-enables its warnings, so record and drop them
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("ignore")
        cands, cvals = gen_candidates_scipy(raw[top].unsqueeze(-2), acq, lower_bounds=lb, upper_bounds=ub,
                                            options={"maxiter": ACQ_MAXITER, "maxls": ACQ_MAXLS})
    # the raw starts compete too
    allc = torch.cat([cands.detach().reshape(-1, dim), raw[top]])
    allv = torch.cat([cvals.detach().reshape(-1), vals[top]])
    if grid:
        allc = grid.round(allc)
        with torch.no_grad():
            allv = acq(allc.unsqueeze(-2)).reshape(-1)
    allv = _finite(allv)
    for i in torch.argsort(allv, descending=True).tolist():
        x = allc[i].clamp(0.0, 1.0)
        if not torch.isfinite(allv[i]):
            break
        if all(float((x - a).abs().max()) > 1e-8 for a in avoid) and \
                not bool((observed - x).abs().max(-1).values.le(1e-10).any()):
            return x, float(allv[i])
    return None, float("nan")


class _MeanValues:
    """``values(x)`` (NumPy ``d``) -> ``(v, J)``, cached by point: ``v`` ``m`` = [objective mean,
    modelled-slack means, known slacks - 1e-9], ``J`` ``m x d`` their gradients (for SLSQP)."""

    def __init__(self, model, known_fns: Sequence[Callable[[Tensor], Tensor]]) -> None:
        self.fast, self.known_fns = FastPosterior(model), list(known_fns)
        self.cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, x_np: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        kx = point_key(x_np)
        if kx not in self.cache:
            x = torch.as_tensor(np.array(x_np, dtype=np.float64)).reshape(1, -1).requires_grad_(True)
            # the known slacks are exact: keep a hair inside
            outs = list(self.fast(x)[0].reshape(-1)) + [fn(x).reshape(()) - 1e-9 for fn in self.known_fns]
            vals = torch.stack(outs)
            grads = torch.stack([torch.autograd.grad(o, x, retain_graph=True)[0].reshape(-1) for o in outs])
            self.cache[kx] = (vals.detach().numpy().astype(np.float64), grads.detach().numpy().astype(np.float64))
        return self.cache[kx]


def is_new(x: Tensor, avoid: Sequence[Tensor], observed: Tensor) -> bool:
    """Whether ``x`` (``d``) lies more than 1e-7 (max-norm) from ``avoid`` and ``observed``'s rows."""
    known = torch.cat([torch.stack(list(avoid)).reshape(-1, x.shape[-1]), observed]) if len(avoid) else observed
    return known.shape[0] == 0 or bool(((x - known).abs().amax(-1) > 1e-7).all())


def posterior_mean_optimum(model, lb: Tensor, ub: Tensor, starts: Sequence[Tensor], avoid: Sequence[Tensor],
                           observed: Tensor, known_fns: Sequence[Callable[[Tensor], Tensor]]) -> Tensor | None:
    """argmin ``d`` in ``[lb, ub]`` of the mean objective s.t. the mean slacks >= 0, the known ones
    >= 1e-9 (SLSQP from three ``starts``); None when none ends feasible or it is not ``is_new``."""
    values = _MeanValues(model, known_fns)
    bounds = list(zip(lb.tolist(), ub.tolist()))
    cons = [{"type": "ineq", "fun": lambda x: values(x)[0][1:], "jac": lambda x: values(x)[1][1:]}]
    x0s = [s0.clamp(lb, ub).numpy() for s0 in list(starts)[:3]]

    def end(x_end: np.ndarray) -> tuple[float, np.ndarray] | None:
        x = np.clip(x_end, lb.numpy(), ub.numpy())
        v, _ = values(x)
        return None if len(v) > 1 and v[1:].min() < -1e-9 else (float(v[0]), x)

    return _multistart_slsqp(lambda x: (values(x)[0][0], values(x)[1][0]), x0s, bounds,
                             lambda x0: cons if len(values(x0)[0]) > 1 else [], end, avoid, observed)


def posterior_mean_most_feasible(model, lb: Tensor, ub: Tensor, starts: Sequence[Tensor], avoid: Sequence[Tensor],
                                 observed: Tensor, known_fns: Sequence[Callable[[Tensor], Tensor]],
                                 slack_scales: Sequence[float], margin: float) -> Tensor | None:
    """argmax ``d`` in ``[lb, ub]`` of ``min(margin, min_i mean_i(x) / slack_scales[i])`` s.t. the known
    slacks >= 1e-9 (SLSQP on ``(x, t)`` from three ``starts``): unlike the PoF, which a large std
    raises, it walks the predicted violation down. None without modelled slacks or when not new."""
    k = len(slack_scales)
    if not k:
        return None
    values = _MeanValues(model, known_fns)
    inv = 1.0 / np.asarray(slack_scales, dtype=np.float64)
    d = lb.shape[-1]

    def cons_fun(z: np.ndarray) -> np.ndarray:
        v, _ = values(z[:d])
        return np.concatenate([v[1:1 + k] * inv - z[d], v[1 + k:]])

    def cons_jac(z: np.ndarray) -> np.ndarray:
        _, J = values(z[:d])
        Jm = np.concatenate([J[1:1 + k] * inv[:, None], J[1 + k:]])
        tcol = np.concatenate([-np.ones(k), np.zeros(Jm.shape[0] - k)])[:, None]
        return np.hstack([Jm, tcol])

    bounds = list(zip(lb.tolist(), ub.tolist())) + [(None, margin)]
    cons = [{"type": "ineq", "fun": cons_fun, "jac": cons_jac}]
    def t_of(x: np.ndarray) -> float:  # the smallest scaled mean slack, capped at margin
        return min(margin, float((values(x)[0][1:1 + k] * inv).min()))

    z0s = [np.concatenate([x0, [t_of(x0)]]) for x0 in (s0.clamp(lb, ub).numpy() for s0 in list(starts)[:3])]

    def end(z_end: np.ndarray) -> tuple[float, np.ndarray] | None:
        x = np.clip(z_end[:d], lb.numpy(), ub.numpy())
        v, _ = values(x)
        return None if len(v) > 1 + k and v[1 + k:].min() < -1e-9 else (-t_of(x), x)  # the largest t wins

    return _multistart_slsqp(lambda z: (-z[d], np.concatenate([np.zeros(d), [-1.0]])), z0s, bounds,
                             lambda z0: cons, end, avoid, observed)


def _multistart_slsqp(objective, z0s: Sequence[np.ndarray], bounds, constraints,
                      end: Callable[[np.ndarray], tuple[float, np.ndarray] | None], avoid: Sequence[Tensor],
                      observed: Tensor) -> Tensor | None:
    """SLSQP (``objective`` -> value, gradient) from each of ``z0s``; ``end(z)`` scores an end point
    as ``(score, x)`` (None: rejected); the lowest score's ``x`` if it ``is_new``, else None."""
    best: tuple[float, np.ndarray] | None = None
    for z0 in z0s:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                res = minimize(objective, z0, jac=True, method="SLSQP", bounds=bounds, constraints=constraints(z0),
                               options={"maxiter": 100, "ftol": 1e-12})
            except (ValueError, RuntimeError, ArithmeticError):
                continue
        scored = end(res.x)
        if scored is not None and (best is None or scored[0] < best[0]):
            best = scored
    if best is None:
        return None
    xt = torch.as_tensor(best[1], dtype=torch.float64)
    return xt if is_new(xt, avoid, observed) else None
