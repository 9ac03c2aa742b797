"""BoTorch glue of mobo: the sampler, the multi-output objective, the constraints, the acquisition
(qLogNEHVI, or the log probability of feasibility while nothing is feasible) and its optimisation.

Our objectives are minimised and our slacks feasible at >= 0; BoTorch maximises and its
``constraints=`` callables are feasible at <= 0. ``mo_objective`` and ``constraint_callables``
convert, in this module only. The known objectives and constraints are outputs of the model
(``model.build_model``: a ``GenericDeterministicModel``), so the acquisition sees their exact
values in every MC sample. Everything that may touch the global RNG runs under the caller's
``botorch.utils.sampling.manual_seed``; the samplers are seeded QMC (``seed``).
"""

from __future__ import annotations

import warnings
from typing import Callable, Sequence

import torch
from torch import Tensor

from wingbo.optim.mobo.config import MOBOConfig
from wingbo.optim.mobo.model import Layout

__all__ = ["make_sampler", "mo_objective", "constraint_callables", "reference_point", "make_acquisition",
           "optimize"]

#: largest log-objective value exponentiated (the MC samples of a log column are clamped to it)
LOG_CLAMP = 700.0


def make_sampler(layout: Layout, has_known: bool, mc_samples: int, seed: int):
    """The seeded sampler of the model's posterior: Sobol QMC normal samples of the GP, index
    samples of the deterministic outputs (``ListSampler`` when both exist)."""
    from botorch.sampling import ListSampler, SobolQMCNormalSampler
    from botorch.sampling.index_sampler import IndexSampler

    shape = torch.Size([mc_samples])
    if not has_known:
        return SobolQMCNormalSampler(shape, seed=seed)
    parts = ([SobolQMCNormalSampler(shape, seed=seed)] if layout.n_gp else []) + [IndexSampler(shape, seed=seed)]
    return ListSampler(*parts)


def mo_objective(layout: Layout):
    """BoTorch's (maximised) objectives from the model's outputs ``... x o``: minus each objective
    in the problem's units (``exp`` of a log-modelled column), ``... x k``."""
    from botorch.acquisition.multi_objective.objective import GenericMCMultiOutputObjective

    cols, logs = layout.objective_cols, layout.log_objective

    def negated(Y: Tensor, X: Tensor | None = None) -> Tensor:
        return torch.stack([-(Y[..., c].clamp(max=LOG_CLAMP).exp() if lg else Y[..., c])
                            for c, lg in zip(cols, logs)], -1)

    return GenericMCMultiOutputObjective(negated)


def constraint_callables(layout: Layout, scales: Sequence[float], cfg: MOBOConfig
                         ) -> tuple[list[Callable[[Tensor], Tensor]], Tensor]:
    """BoTorch's constraints ``c(Y) = -Y[..., col_j] / scale_j`` (feasible at <= 0) of every slack
    and their sigmoid temperatures (``eta`` for the modelled slacks, ``known_eta`` for the known)."""
    cons = [(lambda Y, c=int(c), s=float(s): -Y[..., c] / s) for c, s in zip(layout.slack_cols, scales)]
    eta = torch.tensor([cfg.known_eta if layout.is_known_slack(j) else cfg.eta for j in range(len(scales))],
                       dtype=torch.float64)
    return cons, eta


def reference_point(given: Sequence[float] | None, front: Tensor) -> Tensor:
    """The hypervolume reference point in BoTorch's (negated) space: ``-given`` (the problem's
    ``hypervolume_reference``), else ``infer_reference_point`` of the feasible front (``p x k``,
    minimised; its nadir + 10 % of its range)."""
    if given is not None:
        return -torch.as_tensor(given, dtype=torch.float64)
    from botorch.utils.multi_objective.hypervolume import infer_reference_point

    return infer_reference_point(-front)


def make_acquisition(model, layout: Layout, has_known: bool, cfg: MOBOConfig, scales: Sequence[float],
                     seed: int, X_baseline: Tensor, X_pending: Tensor | None, ref_point: Tensor | None):
    """The acquisition of one proposal: constrained ``qLogNoisyExpectedHypervolumeImprovement``
    (BoTorch's, on ``X_baseline``'s noisy front, the baseline pruned), or, with ``ref_point``
    None (nothing feasible yet), ``qLogProbabilityOfFeasibility`` of the constraints."""
    from botorch.acquisition.logei import qLogProbabilityOfFeasibility
    from botorch.acquisition.multi_objective.logei import qLogNoisyExpectedHypervolumeImprovement

    sampler = make_sampler(layout, has_known, cfg.mc_samples, seed)
    cons, eta = constraint_callables(layout, scales, cfg)
    if ref_point is None:
        return qLogProbabilityOfFeasibility(model, cons, sampler=sampler, X_pending=X_pending, eta=eta)
    return qLogNoisyExpectedHypervolumeImprovement(
        model, ref_point=ref_point, X_baseline=X_baseline, sampler=sampler, objective=mo_objective(layout),
        constraints=cons or None, eta=eta if cons else cfg.eta, X_pending=X_pending, prune_baseline=True,
        cache_root=True)


def optimize(acq, dim: int, q: int, cfg: MOBOConfig) -> tuple[Tensor, Tensor]:
    """``optimize_acqf`` over the unit cube: ``q x d`` points (greedy, sequential) and their values."""
    from botorch.optim import optimize_acqf

    bounds = torch.stack([torch.zeros(dim, dtype=torch.float64), torch.ones(dim, dtype=torch.float64)])
    options: dict = {"maxiter": cfg.acq_maxiter}
    if cfg.sample_around_front:
        options.update(sample_around_best=True, sample_around_best_sigma=cfg.around_front_sigma)
    with warnings.catch_warnings(record=True):  # BoTorch re-enables its warnings: record and drop them
        warnings.simplefilter("ignore")
        X, value = optimize_acqf(acq, bounds, q=q, num_restarts=cfg.num_restarts, raw_samples=cfg.raw_samples,
                                 sequential=True, options=options)
    return X.detach().reshape(q, dim), value.detach().reshape(-1)
