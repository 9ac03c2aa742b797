"""``BOConfig``: bo's core options in four frozen groups (evidence for each default: docs/bo.md), given
flat (``--option tr_length_min=0.01``) and mapped onto their groups by ``BOConfig.from_options``."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

__all__ = ["BOConfig", "DesignConfig", "ModelConfig", "AcquisitionConfig", "TrustRegionConfig", "INIT_DESIGNS",
           "FORMAT_VERSION", "OPTION_GROUPS"]

#: kinds of initial design (``wingbo.sampling.sample_unit`` and ``wingbo.optim.design.slhd``)
INIT_DESIGNS = ("sobol", "lhs", "slhd", "uniform")
#: bo's settings and state format: a run stored with another is refused on resume (``migrate_state``)
FORMAT_VERSION = 3


def require(ok: bool, message: str) -> None:
    """Raise ``ValueError(message)`` unless ``ok``: the configs' validation."""
    if not ok:
        raise ValueError(message)


def _positive(obj: Any, *names: str, allow_none: bool = False) -> None:
    for n in names:
        v = getattr(obj, n)
        require((v is None and allow_none) or (v is not None and v > 0),
                f"{n} must be > 0{' (or None)' if allow_none else ''}, got {v!r}")


@dataclass(frozen=True)
class DesignConfig:
    """The initial design."""

    n_init: int | None = None
    """Points of the initial design (None: 2 (d + 1), enough for a first GP of every output)."""
    init_design: str = "sobol"
    """'sobol' (scrambled, seeded), 'lhs', 'slhd' or 'uniform'; Sobol moves fewer seeds across basins."""

    def __post_init__(self) -> None:
        require(self.init_design in INIT_DESIGNS, f"init_design must be one of {INIT_DESIGNS}, got {self.init_design!r}")
        require(self.n_init is None or self.n_init >= 1, f"n_init must be >= 1 (or None), got {self.n_init}")


@dataclass(frozen=True)
class ModelConfig:
    """The GPs: one batched ``SingleTaskGP`` of the objective and the modelled slacks."""

    log_objective: bool = True
    """Model log(objective) while every feasible objective is > 0 (positive costs span decades)."""
    objective_tail: float | None = 2.0
    """Log-compress values this many robust stds below the best feasible one: infeasible outliers set no scale."""
    fixed_noise: float = 1e-6
    """The GPs' noise variance relative to each output's variance: nearly interpolating, stable fits."""
    warm_fit_maxiter: int = 30
    """L-BFGS-B iterations of a fit warm-started from the last hyperparameters (a cold fit takes 200)."""

    def __post_init__(self) -> None:
        _positive(self, "fixed_noise")
        require(self.warm_fit_maxiter >= 1, f"warm_fit_maxiter must be >= 1, got {self.warm_fit_maxiter}")
        require(self.objective_tail is None or self.objective_tail >= 0,
                f"objective_tail must be >= 0 (or None), got {self.objective_tail}")


@dataclass(frozen=True)
class AcquisitionConfig:
    """The acquisition (analytic LogEI x probability of feasibility; qLogEI for batches) and its
    optimisation (Sobol raw points, the best improved by L-BFGS-B)."""

    num_restarts: int = 4
    """Raw points improved by L-BFGS-B per proposal: four suffice in a trust region."""
    raw_samples: int = 256
    """Scrambled Sobol points scored to pick the starts."""
    mc_samples: int = 64
    """QMC samples of the MC acquisition used for batches (q > 1)."""
    eta: float = 1e-3
    """Sigmoid temperature of the modelled constraints' indicator (batches), in units of each slack's std."""
    known_eta: float = 1e-5
    """The same for the known (closed-form) constraints: their slack is exact, so the indicator is sharp."""

    def __post_init__(self) -> None:
        for n in ("num_restarts", "raw_samples", "mc_samples"):
            require(getattr(self, n) >= 1, f"{n} must be >= 1, got {getattr(self, n)}")
        _positive(self, "eta", "known_eta")


@dataclass(frozen=True)
class TrustRegionConfig:
    """The SCBO trust region (``wingbo.optim.bo.trust_region``)."""

    trust_region: bool = True
    """Maximise the acquisition in a box around the incumbent (SCBO); False: the whole cube."""
    tr_length_init: float = 0.8
    """Side of a new region (unit cube, before the lengthscale weights)."""
    tr_length_min: float = 0.5 ** 7
    """Below this side the region restarts at tr_length_init (the data kept)."""
    tr_length_max: float = 1.6
    """The largest side after successes."""
    tr_success_tol: int = 3
    """Successes in a row that double the side."""
    tr_failure_tol: int | None = None
    """Failures in a row that halve the side (None: ceil(max(4, d) / q), TuRBO's)."""
    tr_success_threshold: float = 1e-3
    """Relative improvement of the best that counts as a success."""
    tr_infeasible_length_min: float | None = 0.1
    """While nothing is feasible, restart below this side: the least-violating point is stuck (None: tr_length_min)."""
    tr_duplicate_tol: float | None = 1e-4
    """A non-improving proposal within this max-norm distance of a told point halves the side at once."""

    def __post_init__(self) -> None:
        require(0 < self.tr_length_min <= self.tr_length_init <= self.tr_length_max,
                "need 0 < tr_length_min <= tr_length_init <= tr_length_max")
        require(self.tr_success_tol >= 1 and (self.tr_failure_tol is None or self.tr_failure_tol >= 1),
                "tr_success_tol and tr_failure_tol must be >= 1")
        require(self.tr_success_threshold >= 0, f"tr_success_threshold must be >= 0, got {self.tr_success_threshold}")
        _positive(self, "tr_infeasible_length_min", "tr_duplicate_tol", allow_none=True)


@dataclass(frozen=True)
class BOConfig:
    """bo's core options: ``design``, ``model``, ``acquisition``, ``trust_region``."""

    design: DesignConfig = field(default_factory=DesignConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    acquisition: AcquisitionConfig = field(default_factory=AcquisitionConfig)
    trust_region: TrustRegionConfig = field(default_factory=TrustRegionConfig)

    @classmethod
    def from_options(cls, **options: Any) -> "BOConfig":
        """A config from flat options (each a field name of one group; ``OPTION_GROUPS``)."""
        groups: dict[str, dict[str, Any]] = {g: {} for g in GROUP_TYPES}
        for k, v in options.items():
            if k not in OPTION_GROUPS:
                raise TypeError(f"unexpected option {k!r}; bo's options are {sorted(OPTION_GROUPS)}")
            groups[OPTION_GROUPS[k]][k] = v
        return cls(**{g: tp(**groups[g]) for g, tp in GROUP_TYPES.items()})

    def options(self) -> dict[str, Any]:
        """The flat options (``from_options``' inverse), for the run's metadata."""
        return {k: v for g in GROUP_TYPES for k, v in asdict(getattr(self, g)).items()}


GROUP_TYPES: dict[str, type] = {"design": DesignConfig, "model": ModelConfig, "acquisition": AcquisitionConfig,
                                "trust_region": TrustRegionConfig}
#: flat option name -> its group
OPTION_GROUPS: dict[str, str] = {f.name: g for g, tp in GROUP_TYPES.items() for f in fields(tp)}
