"""``optuna-tpe`` and ``optuna-gp``: Optuna's TPE and GP samplers through Optuna's ask/tell API.

One in-memory ``optuna.Study`` per optimiser, its sampler seeded with ``seed``. ``ask(n)`` is
``n`` calls of ``study.ask(distributions)`` over ``u0 .. u{d-1}`` in [0, 1] (the unit cube;
pending trials stay RUNNING, which TPE's constant liar and the GP sampler take into
account); ``tell`` sets each trial's constraints with ``trial.set_constraint`` (Optuna 5's
mechanism, values ``-slack``: <= 0 feasible; ``wingbo.problems.optuna_objective.constraint_values``,
the one conversion to Optuna's sign) and calls ``study.tell(trial, objective)``, or
``study.tell(trial, state=FAIL)`` for a failed point. Resume: the history is replayed into a
fresh study (``LibraryPeer``): TPE's asks cost milliseconds, the GP sampler's a GP fit each.

Options (``OptunaConfig``): ``n_startup_trials`` (random points before the model; Optuna's
default 10), ``multivariate`` (TPE only; Optuna's default False), ``constant_liar`` (TPE only;
default True).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import Tensor

from wingbo.optim.peers.base import LibraryPeer, require
from wingbo.optim.slsqp import point_key
from wingbo.problems.base import Outcome, Problem
from wingbo.problems.optuna_objective import constraint_values

__all__ = ["OptunaConfig", "OptunaTPE", "OptunaGP"]


@dataclass(frozen=True)
class OptunaConfig:
    """Settings of the Optuna peers (see the module docstring)."""

    n_startup_trials: int = 10
    multivariate: bool = False
    constant_liar: bool = True

    def __post_init__(self) -> None:
        if self.n_startup_trials < 0:
            raise ValueError(f"n_startup_trials must be >= 0, got {self.n_startup_trials}")


class _OptunaPeer(LibraryPeer):
    name = "optuna"
    options_source = OptunaConfig
    sampler_name = ""

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0, known_constraints=(),
                 config: OptunaConfig | None = None, **options: Any) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints)
        self.cfg = config if config is not None else OptunaConfig(**options)
        self.optuna = require("optuna", self.name)
        self._pending: dict[bytes, Any] = {}

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "_OptunaPeer":
        return cls(problem.dim, problem.n_constraints, seed=seed, **options)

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
            return self.optuna.create_study(direction="minimize", sampler=self._sampler())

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
        phase = "startup" if n_done < self.cfg.n_startup_trials else self.sampler_name
        self.last_ask_info = {"phase": phase, "trial": n_done}
        return torch.as_tensor(rows, dtype=torch.float64)

    def _lib_tell(self, u: Tensor, outcome: Outcome) -> None:
        for i in range(outcome.n):
            trial = self._pending.pop(point_key(u[i].numpy()), None)
            if trial is None:
                self._observe(u[i:i + 1], Outcome(outcome.objective[i:i + 1], outcome.slacks[i:i + 1],
                                                  outcome.failed[i:i + 1]))
                continue
            self._finish(trial, outcome, i)

    def _finish(self, trial: Any, outcome: Outcome, i: int) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if bool(outcome.failed[i]) or not math.isfinite(float(outcome.objective[i])):
                self.lib.tell(trial, state=self.optuna.trial.TrialState.FAIL)
                return
            for j, v in enumerate(constraint_values(outcome.slacks[i])):
                trial.set_constraint(f"c{j}", v)
            self.lib.tell(trial, float(outcome.objective[i]))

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
