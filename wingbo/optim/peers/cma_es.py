"""``cma``: pycma's CMA-ES with its own constraint handling (``cma.ConstrainedFitnessAL``).

One ``cma.CMAEvolutionStrategy(x0 = centre of the cube, sigma0)`` per optimiser, with pycma's
box handling (``bounds=[0, 1]``) and a normal generator of our own (``randn`` from a numpy
``Generator`` seeded with ``seed``, so pycma never touches numpy's global RNG), wrapped in
``cma.ConstrainedFitnessAL``: pycma's augmented-Lagrangian fitness ``f + sum(lam g + mu g^2/2)``
with ``g = -slack`` (pycma: ``g <= 0`` feasible; the one conversion to its sign) and its
multipliers updated after each generation (``update(es)``). The fitness calls its ``fun`` and
``constraints`` on a point; the adapter hands it the told values of that point.

Batches: a generation is pycma's population (``popsize``; pycma's default 4 + 3 ln d). ``ask(n)``
hands out the next ``n`` points of the current generation and, once a generation is told
completely, ``tell`` passes it to pycma (``es.tell`` with the AL fitness, ``update``) and the
next ``ask`` samples the next one. When a batch needs more points than the generation has
left while some of it is still untold, the generation grows by further samples from the same
distribution (``es.ask(k)``). A failed point is ranked last of its generation (the AL is not
called on it). Resume: the history is replayed into a fresh instance (``LibraryPeer``; cheap).

Options (``CMAConfig``): ``sigma0`` (default 0.3 of the cube's side), ``popsize`` (None:
pycma's default).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.peers.base import LibraryPeer, require
from wingbo.optim.slsqp import point_key
from wingbo.problems.base import Outcome, Problem

__all__ = ["CMAConfig", "CMAOptimizer"]


@dataclass(frozen=True)
class CMAConfig:
    """Settings of the ``cma`` peer (see the module docstring)."""

    sigma0: float = 0.3
    popsize: int | None = None

    def __post_init__(self) -> None:
        if not self.sigma0 > 0:
            raise ValueError(f"sigma0 must be > 0, got {self.sigma0}")
        if self.popsize is not None and self.popsize < 2:
            raise ValueError(f"popsize must be >= 2, got {self.popsize}")


class CMAOptimizer(LibraryPeer):
    """CMA-ES with pycma's augmented-Lagrangian constraint handling; see the module docstring."""

    name = "cma"
    options_source = CMAConfig

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0, known_constraints=(),
                 config: CMAConfig | None = None, **options: Any) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints)
        if dim < 2:
            raise ValueError("cma needs at least 2 variables (pycma's restriction)")
        self.cfg = config if config is not None else CMAConfig(**options)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pycma's notice that the optional moarchiving is missing
            self.cma = require("cma", self.name)
        self._reset()

    def _reset(self) -> None:
        self.es: Any = None
        self.fitness: Any = None
        self._generation: list[np.ndarray] = []     # the current generation's points
        self._handed = 0                            # of which this many were asked
        self._values: dict[bytes, tuple[float, np.ndarray, bool]] = {}  # told (f, g, failed) by point
        self._count = 0                             # generations told to pycma

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "CMAOptimizer":
        return cls(problem.dim, problem.n_constraints, seed=seed, **options)

    def config(self) -> dict[str, Any]:
        return {**super().config(), **asdict(self.cfg), "cma": self.cma.__version__}

    def _new_library(self) -> Any:
        self._reset()
        rng = np.random.default_rng(self.seed)
        opts = {"bounds": [0.0, 1.0], "randn": lambda *shape: rng.standard_normal(shape), "seed": math.nan,
                "verbose": -9, "verb_log": 0, "verb_disp": 0, "tolstagnation": 0}
        if self.cfg.popsize is not None:
            opts["popsize"] = self.cfg.popsize
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.es = self.cma.CMAEvolutionStrategy([0.5] * self.dim, self.cfg.sigma0, opts)
            self.fitness = self.cma.ConstrainedFitnessAL(self._f, self._g, dimension=self.dim, archives=False,
                                                         logging=0)
            # pycma's AugmentedLagrangian makes its file loggers (an ``outcmaes/`` folder in the working
            # directory) before ``logging=0`` reaches it; its module says "we can assign _Logger =
            # cma.logger.LoggerDummy to turn off logging": done while the AL is built, then restored
            handler = self.cma.constraints_handler
            original = handler._Logger
            handler._Logger = self.cma.logger.LoggerDummy
            try:
                self.fitness.al  # builds the AugmentedLagrangian now
            finally:
                handler._Logger = original
        return self.es

    # the AL fitness asks for f and g of a point: the told values (g = -slack: pycma's g <= 0 is feasible)
    def _f(self, x: np.ndarray) -> float:
        return self._values[point_key(np.asarray(x, dtype=np.float64))][0]

    def _g(self, x: np.ndarray) -> list[float]:
        return list(self._values[point_key(np.asarray(x, dtype=np.float64))][1])

    def _sample(self, k: int | None = None) -> list[np.ndarray]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            xs = self.es.ask() if k is None else self.es.ask(k)
        return [np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0) for x in xs]

    def _lib_ask(self, n: int) -> Tensor:
        out: list[np.ndarray] = []
        while len(out) < n:
            if self._handed == len(self._generation):
                if self._generation:  # the generation is handed out but not all told: grow it
                    extra = self._sample(n - len(out))
                    self._generation += extra
                else:
                    self._generation = self._sample()
                    self._handed = 0
            take = self._generation[self._handed:self._handed + n - len(out)]
            self._handed += len(take)
            out += take
        self.last_ask_info = {"phase": "cma", "generation": self._count, "sigma": float(self.es.sigma),
                              "popsize": int(self.es.popsize)}
        return torch.as_tensor(np.stack(out), dtype=torch.float64)

    def _lib_tell(self, u: Tensor, outcome: Outcome) -> None:
        gen_keys = {point_key(x) for x in self._generation[:self._handed]}
        for i in range(outcome.n):
            k = point_key(u[i].numpy())
            if k not in gen_keys:
                self._observe(u[i:i + 1], outcome)
            g = -outcome.slacks[i].numpy().astype(np.float64)
            self._values[k] = (float(outcome.objective[i]), g, bool(outcome.failed[i])
                               or not math.isfinite(float(outcome.objective[i])) or not np.isfinite(g).all())
        if self._generation and self._handed == len(self._generation) and all(
                point_key(x) in self._values for x in self._generation):
            self._tell_generation()

    def _tell_generation(self) -> None:
        xs = self._generation
        fit: list[float | None] = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for x in xs:
                f, g, bad = self._values[point_key(x)]
                fit.append(None if bad else float(self.fitness(x)))
            finite = [v for v in fit if v is not None and math.isfinite(v)]
            worst = (max(finite) + abs(max(finite)) + 1.0) if finite else 1.0
            self.es.tell(xs, [worst if v is None or not math.isfinite(v) else v for v in fit])
            self.fitness.update(self.es)
        for x in xs:
            self._values.pop(point_key(x), None)
        self._generation, self._handed = [], 0
        self._count += 1

    def _observe(self, u: Tensor, outcome: Outcome) -> None:
        raise ValueError("cma: tell got a point that is not part of the current generation")
