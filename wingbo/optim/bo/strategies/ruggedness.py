"""The ruggedness test of ``LocalSearch`` (``LocalSearchConfig.rugged_noise``): the share of the objective's
variance that a GP fitted with an inferred noise puts into that noise.

The objectives are deterministic, so any noise such a GP infers is structure it cannot resolve at
the data's density: ripples (Ackley's cosine term) or a misfit that more data remove (a smooth
objective's); from about 70 told points on the two separate (docs/bo.md). The fit is BoTorch's
own ``SingleTaskGP`` with its default priors and likelihood (noise inferred, at least 1e-4),
outputs standardised, at most ``FIT_MAXITER`` iterations, on every told point with a finite
objective (unit cube), from the default hyperparameters each time: a fixed recipe, a function
of the told data alone, so replay and resume see the same value.
"""

from __future__ import annotations

import warnings

import torch

from wingbo.optim.base import ObservedData

__all__ = ["objective_noise_share", "FIT_MAXITER"]

#: L-BFGS-B iterations of the fit: uncapped, a smooth objective's fit runs on for tens of seconds
#: pushing the noise down its floor, for a share that changes by less than 10 %
FIT_MAXITER = 100


def objective_noise_share(data: ObservedData) -> float | None:
    """The inferred noise variance of the objective's GP, a share of the objective's variance
    over the told points (standardised outputs); None when fewer than 3 told points have a
    finite objective, when the objective is constant, or when the fit fails."""
    from botorch.fit import fit_gpytorch_mll
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Standardize
    from gpytorch.mlls import ExactMarginalLogLikelihood

    from wingbo.optim.bo.model import fit_errors

    y = data.objective
    ok = ~data.failed & torch.isfinite(y)
    if int(ok.sum()) < 3 or float(y[ok].std()) == 0.0:
        return None
    X, Y = data.u[ok].to(torch.float64), y[ok].to(torch.float64).unsqueeze(-1)
    try:
        # fit_gpytorch_mll retries a failed fit from hyperparameters drawn from the priors: seeded
        # here, so the test stays a function of the data
        with warnings.catch_warnings(), torch.random.fork_rng():
            torch.manual_seed(0)
            warnings.simplefilter("ignore")  # BoTorch's fit warnings: a failed fit is None here
            model = SingleTaskGP(X, Y, outcome_transform=Standardize(1))
            fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model),
                             optimizer_kwargs={"options": {"maxiter": FIT_MAXITER}})
        share = float(model.likelihood.noise.detach().reshape(-1)[0])
    except fit_errors():
        return None
    return share if share == share else None  # NaN: the fit failed without raising
