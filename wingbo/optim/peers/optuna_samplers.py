"""``optuna-tpe``, ``optuna-gp`` and ``optuna-nsga2``: Optuna's TPE, GP and NSGA-II samplers through
Optuna's ask/tell API, for one objective or several.

One in-memory ``optuna.Study`` per optimiser, its sampler seeded with ``seed``. ``ask(n)`` is
``n`` calls of ``study.ask(distributions)`` over ``u0 .. u{d-1}`` in [0, 1] (the unit cube;
pending trials stay RUNNING, which TPE's constant liar and the GP sampler take into
account); ``tell`` sets each trial's constraints with ``trial.set_constraint`` (Optuna 5's
mechanism, values ``-slack``: <= 0 feasible; ``wingbo.problems.optuna_objective.constraint_values``,
the one conversion to Optuna's sign) and calls ``study.tell(trial, objective)``, or
``study.tell(trial, state=FAIL)`` for a failed point. Resume: the history is replayed into a
fresh study (``LibraryPeer``): TPE's and NSGA-II's asks cost milliseconds, the GP sampler's a GP fit each.

Several objectives (a multi-objective problem, all minimised): the study has ``directions =
["minimize"] * k`` and ``tell`` gives the ``k`` values (a point with any non-finite objective is
FAIL). Each of the three samplers optimises several objectives in Optuna 5 (TPE: MOTPE; GP:
log expected hypervolume improvement, constrained; NSGA-II: non-dominated sorting with
Deb's constrained domination). Constraints go in with ``trial.set_constraint``, which Optuna 5
reads in place of the samplers' ``constraints_func`` (deprecated there).

Options (``OptunaConfig``): ``n_startup_trials`` (random points before the model; Optuna's
default 10), ``multivariate`` (TPE only; Optuna's default False), ``constant_liar`` (TPE only;
default True). ``optuna-nsga2`` (``NSGAIIConfig``): ``population_size`` (Optuna's default 50),
``mutation_prob`` (None: Optuna's 1/d), ``crossover_prob`` (0.9), ``swapping_prob`` (0.5).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import Tensor

from wingbo.optim.peers.base import LibraryPeer, require, rows_outcome
from wingbo.optim.slsqp import point_key
from wingbo.problems.base import Outcome, Problem
from wingbo.problems.optuna_objective import constraint_values

__all__ = ["OptunaConfig", "OptunaTPE", "OptunaGP", "NSGAIIConfig", "OptunaNSGAII"]


@dataclass(frozen=True)
class OptunaConfig:
    """Settings of the Optuna peers (see the module docstring)."""

    n_startup_trials: int = 10
    multivariate: bool = False
    constant_liar: bool = True

    def __post_init__(self) -> None:
        if self.n_startup_trials < 0:
            raise ValueError(f"n_startup_trials must be >= 0, got {self.n_startup_trials}")


@dataclass(frozen=True)
class NSGAIIConfig:
    """Settings of ``optuna-nsga2`` (Optuna's ``NSGAIISampler``; see the module docstring)."""

    population_size: int = 50
    mutation_prob: float | None = None
    crossover_prob: float = 0.9
    swapping_prob: float = 0.5

    def __post_init__(self) -> None:
        if self.population_size < 2:
            raise ValueError(f"population_size must be >= 2, got {self.population_size}")
        for k in ("mutation_prob", "crossover_prob", "swapping_prob"):
            v = getattr(self, k)
            if v is not None and not 0.0 <= v <= 1.0:
                raise ValueError(f"{k} must be in [0, 1], got {v}")


class _OptunaPeer(LibraryPeer):
    name = "optuna"
    options_source: type = OptunaConfig
    sampler_name = ""
    multi_objective = True

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0, known_constraints=(),
                 config: Any = None, n_objectives: int = 1, **options: Any) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints, n_objectives=n_objectives)
        self.cfg = config if config is not None else self.options_source(**options)
        self.optuna = require("optuna", self.name)
        self._pending: dict[bytes, Any] = {}

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "_OptunaPeer":
        return cls(problem.dim, problem.n_constraints, seed=seed, n_objectives=problem.n_objectives, **options)

    def config(self) -> dict[str, Any]:
        return {**super().config(), **asdict(self.cfg), "sampler": self.sampler_name,
                "optuna": self.optuna.__version__}

    def _sampler(self) -> Any:
        raise NotImplementedError

    def _new_library(self) -> Any:
        self.optuna.logging.set_verbosity(self.optuna.logging.WARNING)
        self._pending = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # experimental-feature notices
            return self.optuna.create_study(directions=["minimize"] * self.n_objectives, sampler=self._sampler())

    def _lib_ask(self, n: int) -> Tensor:
        dist = {f"u{j}": self.optuna.distributions.FloatDistribution(0.0, 1.0) for j in range(self.dim)}
        rows = []
        n_done = len(self.lib.get_trials(deepcopy=False))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for _ in range(n):
                trial = self.lib.ask(dist)
                x = [trial.params[f"u{j}"] for j in range(self.dim)]
                self._pending[point_key(torch.as_tensor(x, dtype=torch.float64).numpy())] = trial
                rows.append(x)
        self.last_ask_info = {"phase": self._phase(n_done), "trial": n_done}
        return torch.as_tensor(rows, dtype=torch.float64)

    def _phase(self, n_done: int) -> str:
        return "startup" if n_done < self.cfg.n_startup_trials else self.sampler_name

    def _lib_tell(self, u: Tensor, outcome: Outcome) -> None:
        for i in range(outcome.n):
            trial = self._pending.pop(point_key(u[i].numpy()), None)
            if trial is None:
                self._observe(u[i:i + 1], rows_outcome(outcome, [i]))
                continue
            self._finish(trial, outcome, i)

    def _finish(self, trial: Any, outcome: Outcome, i: int) -> None:
        values = [float(v) for v in outcome.objective_values[i]]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if bool(outcome.failed[i]) or not all(math.isfinite(v) for v in values):
                self.lib.tell(trial, state=self.optuna.trial.TrialState.FAIL)
                return
            for j, v in enumerate(constraint_values(outcome.slacks[i])):
                trial.set_constraint(f"c{j}", v)
            self.lib.tell(trial, values if self.n_objectives > 1 else values[0])

    def _observe(self, u: Tensor, outcome: Outcome) -> None:
        """A told point the study did not propose: enqueued and asked, so that it becomes a trial."""
        self.lib.enqueue_trial({f"u{j}": float(u[0, j]) for j in range(self.dim)})
        dist = {f"u{j}": self.optuna.distributions.FloatDistribution(0.0, 1.0) for j in range(self.dim)}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            trial = self.lib.ask(dist)
        self._finish(trial, outcome, 0)


class OptunaTPE(_OptunaPeer):
    """Optuna's ``TPESampler`` (constraints from the trials), ask/tell; see the module docstring."""

    name = "optuna-tpe"
    sampler_name = "tpe"

    def _sampler(self) -> Any:
        return self.optuna.samplers.TPESampler(seed=self.seed, n_startup_trials=self.cfg.n_startup_trials,
                                               multivariate=self.cfg.multivariate,
                                               constant_liar=self.cfg.constant_liar)


class OptunaGP(_OptunaPeer):
    """Optuna's ``GPSampler`` (constraints from the trials), ask/tell; see the module docstring."""

    name = "optuna-gp"
    sampler_name = "gp"

    def _sampler(self) -> Any:
        return self.optuna.samplers.GPSampler(seed=self.seed, n_startup_trials=self.cfg.n_startup_trials)


class OptunaNSGAII(_OptunaPeer):
    """Optuna's ``NSGAIISampler`` (constraints from the trials), ask/tell; see the module docstring.

    A generation is ``population_size`` trials (the first generation is random); ``last_ask_info``
    names the generation the next trial falls in by count (Optuna assigns it when sampling)."""

    name = "optuna-nsga2"
    sampler_name = "nsga2"
    options_source = NSGAIIConfig

    def _sampler(self) -> Any:
        return self.optuna.samplers.NSGAIISampler(seed=self.seed, population_size=self.cfg.population_size,
                                                  mutation_prob=self.cfg.mutation_prob,
                                                  crossover_prob=self.cfg.crossover_prob,
                                                  swapping_prob=self.cfg.swapping_prob)

    def _phase(self, n_done: int) -> str:
        return "startup" if n_done < self.cfg.population_size else self.sampler_name
