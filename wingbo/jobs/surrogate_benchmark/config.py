"""``SurrogateBenchmarkConfig``: which models, training-set sizes and seeds, on which data."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

from wingbo.errors import ConfigError
from wingbo.surrogates.registry import SURROGATES

__all__ = ["SurrogateBenchmarkConfig", "SIZES", "DEFAULT_MODELS", "BENCHMARK_OPTIONS"]

#: the training-set sizes of the learning curves
SIZES = (100, 300, 1_000, 3_000, 10_000, 100_000, 1_000_000)
DEFAULT_MODELS = ("mlp", "mlp-sobolev", "gp", "gp-grad", "kriging", "rbf", "mars", "mixture", "smt-krg",
                  "smt-kpls", "smt-genn")
#: the benchmark's settings per model on top of each model's defaults. The neural models and the
#: exact GP run on their defaults, so that a cell is what ``wingbo surrogates fit`` gives (their
#: own time budgets by n keep a cell within minutes); the others' iteration caps keep the slow
#: cells within minutes on a 2-core machine
BENCHMARK_OPTIONS: dict[str, dict[str, Any]] = {
    "gp-grad": {"fit_maxiter": 50},
    "smt-genn": {"num_iterations": 1000},
    # SMT's default is 10 likelihood restarts; 3 keeps n = 1,000 within minutes here (documented)
    "smt-krg": {"n_start": 3},
    "smt-kpls": {"n_start": 3},
}


@dataclass(frozen=True)
class SurrogateBenchmarkConfig:
    """Settings of a surrogate benchmark (frozen, validated: ``ConfigError``).

    train: dataset folder of the training designs (the first ``n`` rows are the training set
    of size ``n``: a Sobol dataset's prefix is a balanced design; with ``--gradients`` for the
    gradient-enhanced models); test: dataset of the box test set (its first ``test_n`` rows);
    boundary: dataset whose designs with ``|slack_lift| <= band`` (the first
    ``boundary_n``) form the near-boundary test set (None: none); models, sizes, seeds: the
    cells; max_n: per-model size limits overriding each model's ``max_n``; options: per-model
    settings on top of ``BENCHMARK_OPTIONS``; threads: torch threads; device: where models
    train and predict; save_models: also write each fitted model (``out/models/``).
    """

    train: str
    test: str
    boundary: str | None = None
    band: float = 0.05
    test_n: int = 20_000
    boundary_n: int = 20_000
    models: tuple[str, ...] = DEFAULT_MODELS
    sizes: tuple[int, ...] = SIZES
    seeds: tuple[int, ...] = (0,)
    max_n: Mapping[str, int] = field(default_factory=dict)
    options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    threads: int | None = None
    device: str = "cpu"
    save_models: bool = False

    def __post_init__(self) -> None:
        unknown = [m for m in self.models if m not in SURROGATES]
        if unknown:
            raise ConfigError(f"unknown model(s) {unknown}; registered: {', '.join(SURROGATES)}")
        if not self.models or not self.sizes or not self.seeds:
            raise ConfigError("models, sizes and seeds must each name at least one")
        if any(isinstance(n, bool) or not isinstance(n, int) or n < 2 for n in self.sizes):
            raise ConfigError(f"sizes must be integers >= 2, got {self.sizes}")
        if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in self.seeds):
            raise ConfigError(f"seeds must be integers >= 0, got {self.seeds}")
        if not (self.band > 0):
            raise ConfigError(f"band must be > 0, got {self.band}")
        for name in list(self.options) + list(self.max_n):
            if name not in SURROGATES:
                raise ConfigError(f"options / max_n for unknown model {name!r}")

    def limit(self, model: str) -> int | None:
        """The largest training set ``model`` is run on."""
        return self.max_n.get(model, SURROGATES[model].max_n)

    def model_options(self, model: str) -> dict[str, Any]:
        return {**BENCHMARK_OPTIONS.get(model, {}), **dict(self.options.get(model, {})), "device": self.device}

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["max_n"], d["options"] = dict(self.max_n), {k: dict(v) for k, v in self.options.items()}
        return d
