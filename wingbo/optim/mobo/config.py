"""The options of ``mobo`` (``MOBOConfig``) and of ``mobo-grad``'s polish (``PolishConfig``).

Every option is a flat field (``wingbo optimize -o mc_samples=64``); the polish's take the prefix
``polish.`` (``-o polish.every=3``). The defaults and why: docs/mobo.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

__all__ = ["MOBOConfig", "PolishConfig", "FORMAT_VERSION"]

#: the version of the optimiser's state and stored settings (a resume of another one is refused)
FORMAT_VERSION = 1


@dataclass(frozen=True)
class MOBOConfig:
    """The core: Sobol initial design, one batched GP, constrained qLogNEHVI."""

    n_init: int | None = None
    """Points of the scrambled Sobol initial design (None: 2 (d + 1))."""
    mc_samples: int = 64
    """QMC samples of the acquisition."""
    num_restarts: int = 2
    """Starts that L-BFGS-B improves per point (``optimize_acqf``), chosen from the raw points."""
    raw_samples: int = 256
    """Raw points scored to choose the starts."""
    acq_maxiter: int = 30
    """L-BFGS-B iterations per start; each costs the joint posterior of the baseline and the candidates
    (with 100 told points about 0.1 s of CPU per start, so BoTorch's 200 would take tens of seconds an ask)."""
    sample_around_front: bool = True
    """Add ``raw_samples`` raw points drawn around the front (BoTorch's ``sample_around_best``: truncated-normal
    perturbations of the baseline points whose posterior mean is feasible and non-dominated)."""
    around_front_sigma: float = 1e-2
    """Std of those perturbations, in unit-cube distance."""
    eta: float = 1e-3
    """Sigmoid temperature of the modelled constraints' feasibility indicator, in units of each slack's std."""
    known_eta: float = 1e-5
    """The same for the known (closed-form) constraints: their slack is exact, so the indicator is sharp."""
    log_objectives: bool = True
    """Model log(objective) where it is positive at every usable point (positive costs span decades)."""
    objective_tail: float | None = 2.0
    """Log-compress modelled objective values this many robust stds below the best feasible one (as bo)."""
    fixed_noise: float = 1e-6
    """The GP's noise variance relative to each output's variance (deterministic objectives)."""
    warm_fit_maxiter: int = 30
    """L-BFGS-B iterations of a fit warm-started from the last hyperparameters (a cold fit takes 200)."""

    def __post_init__(self) -> None:
        if self.n_init is not None and self.n_init < 1:
            raise ValueError(f"n_init must be >= 1 (or None), got {self.n_init}")
        for n in ("mc_samples", "num_restarts", "raw_samples", "acq_maxiter", "warm_fit_maxiter"):
            if getattr(self, n) < 1:
                raise ValueError(f"{n} must be >= 1, got {getattr(self, n)}")
        for n in ("eta", "known_eta", "fixed_noise", "around_front_sigma"):
            if not getattr(self, n) > 0:
                raise ValueError(f"{n} must be > 0, got {getattr(self, n)}")
        if self.objective_tail is not None and not self.objective_tail >= 0:
            raise ValueError(f"objective_tail must be >= 0 (or None), got {self.objective_tail}")

    def options(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class PolishConfig:
    """mobo-grad's epsilon-constraint polish (``wingbo.optim.mobo.polish``)."""

    every: int = 2
    """One model-phase point in ``every`` is a polish step while a chain can go on (the others qLogNEHVI's)."""
    objective: int | None = None
    """The objective each chain minimises, the others held at their start values (None: the first modelled one)."""
    max_evals: int = 30
    """Points per chain at most."""
    maxiter: int = 100
    """SLSQP iterations per chain."""
    ftol: float = 1e-7
    """SLSQP's relative tolerance on the (scaled) objective: below 1e-7 of P*, steps add no visible hypervolume."""
    margin: float = 1e-6
    """Chains ask every slack >= margin (scaled to unit-cube distance), so that their end points, where
    SLSQP stops at ``ftol``, are strictly feasible."""
    patience: int | None = 10
    """End a chain after this many points without a better feasible one (None: never)."""
    min_step: float | None = 1e-8
    """End a chain when SLSQP asks for a point this close (max-norm) to a visited one (a stalled line search)."""

    def __post_init__(self) -> None:
        if self.every < 1:
            raise ValueError(f"polish.every must be >= 1, got {self.every}")
        if self.objective is not None and self.objective < 0:
            raise ValueError(f"polish.objective must be >= 0 (or None), got {self.objective}")
        if self.max_evals < 1 or self.maxiter < 1:
            raise ValueError(f"polish.max_evals and polish.maxiter must be >= 1, got {self.max_evals}, {self.maxiter}")
        if not (self.ftol > 0 and self.margin >= 0):
            raise ValueError(f"need polish.ftol > 0 and polish.margin >= 0, got {self.ftol}, {self.margin}")
        if self.patience is not None and self.patience < 1:
            raise ValueError(f"polish.patience must be >= 1 (or None), got {self.patience}")
        if self.min_step is not None and not self.min_step > 0:
            raise ValueError(f"polish.min_step must be > 0 (or None), got {self.min_step}")
