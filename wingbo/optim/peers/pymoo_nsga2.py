"""``pymoo-nsga2``: pymoo's NSGA-II through pymoo's ask/tell interface, for one objective or several.

One ``pymoo.algorithms.moo.nsga2.NSGA2(pop_size)`` per optimiser, set up (``algorithm.setup``) on a
pymoo ``Problem`` that only declares the unit cube (``xl = 0``, ``xu = 1``), ``k`` objectives and
``m`` inequality constraints, with ``seed`` (pymoo draws every random number from the
algorithm's own ``numpy.random.Generator``, seeded there) and no termination (the runner stops).
The first generation is pymoo's initial sampling (``pop_size`` random points), each further one
``n_offsprings`` (= ``pop_size``, pymoo's default) children of binary tournament, SBX crossover
and polynomial mutation; survival is rank and crowding with Deb's constrained domination.

Batches: ``ask(n)`` hands out the next ``n`` points of the current generation (``algorithm.ask()``);
once a generation is told completely, ``tell`` gives it to pymoo: the told values are set on the
population through pymoo's ``StaticProblem`` and ``Evaluator`` (``F``: the objectives; ``G =
-slack``, pymoo's "<= 0 feasible": the one conversion to its sign) and ``algorithm.tell(infills=
...)``. When a batch needs more points than the generation has left while some of it is still
untold, the generation grows by a further ``algorithm.ask()`` (pymoo then takes the union as one
generation). A failed point gets objectives worse than every told value of its generation (and,
constrained, a violation larger than any), so it ranks last. Resume: the history is replayed
into a fresh algorithm (``LibraryPeer``; milliseconds per generation).

Options (``PymooNSGA2Config``): ``pop_size`` (pymoo's default 100), ``eliminate_duplicates``
(pymoo's default True).
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.peers.base import LibraryPeer, require
from wingbo.optim.slsqp import point_key
from wingbo.problems.base import Outcome, Problem

__all__ = ["PymooNSGA2Config", "PymooNSGA2"]


@dataclass(frozen=True)
class PymooNSGA2Config:
    """Settings of ``pymoo-nsga2`` (see the module docstring)."""

    pop_size: int = 100
    eliminate_duplicates: bool = True

    def __post_init__(self) -> None:
        if self.pop_size < 2:
            raise ValueError(f"pop_size must be >= 2, got {self.pop_size}")


class PymooNSGA2(LibraryPeer):
    """pymoo's NSGA-II, ask/tell by generations; see the module docstring."""

    name = "pymoo-nsga2"
    options_source = PymooNSGA2Config
    multi_objective = True

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0, known_constraints=(),
                 config: PymooNSGA2Config | None = None, n_objectives: int = 1, **options: Any) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints, n_objectives=n_objectives)
        self.cfg = config if config is not None else PymooNSGA2Config(**options)
        self.pymoo = require("pymoo", self.name)
        self._reset()

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "PymooNSGA2":
        return cls(problem.dim, problem.n_constraints, seed=seed, n_objectives=problem.n_objectives, **options)

    def config(self) -> dict[str, Any]:
        return {**super().config(), **asdict(self.cfg), "pymoo": self.pymoo.__version__}

    def _reset(self) -> None:
        self._parts: list[Any] = []                 # the current generation: pymoo Populations
        self._generation: list[np.ndarray] = []     # its points (clamped to the cube), in order
        self._handed = 0                            # of which this many were asked
        self._values: dict[bytes, tuple[np.ndarray, np.ndarray, bool]] = {}  # told (F, G, failed) by point
        self._count = 0                             # generations told to pymoo

    def _new_library(self) -> Any:
        from pymoo.algorithms.moo.nsga2 import NSGA2
        from pymoo.core.problem import Problem as PymooProblem
        from pymoo.core.termination import NoTermination

        self._reset()
        self._problem = PymooProblem(n_var=self.dim, n_obj=self.n_objectives, n_ieq_constr=self.n_constraints,
                                     xl=0.0, xu=1.0)
        algo = NSGA2(pop_size=self.cfg.pop_size, eliminate_duplicates=self.cfg.eliminate_duplicates)
        algo.setup(self._problem, termination=NoTermination(), seed=self.seed, verbose=False)
        return algo

    def _sample(self) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pop = self.lib.ask()
        self._parts.append(pop)
        self._generation += [np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0) for x in pop.get("X")]

    def _lib_ask(self, n: int) -> Tensor:
        out: list[np.ndarray] = []
        while len(out) < n:
            if self._handed == len(self._generation):
                self._sample()  # the next generation, or (some of it untold) more of this one
            take = self._generation[self._handed:self._handed + n - len(out)]
            self._handed += len(take)
            out += take
        self.last_ask_info = {"phase": "initial" if self._count == 0 else "nsga2", "generation": self._count}
        return torch.as_tensor(np.stack(out), dtype=torch.float64)

    def _lib_tell(self, u: Tensor, outcome: Outcome) -> None:
        gen_keys = {point_key(x) for x in self._generation[:self._handed]}
        values = outcome.objective_values
        for i in range(outcome.n):
            k = point_key(u[i].numpy())
            if k not in gen_keys:
                self._observe(u[i:i + 1], outcome)
            F = values[i].numpy().astype(np.float64)
            G = -outcome.slacks[i].numpy().astype(np.float64)
            self._values[k] = (F, G, bool(outcome.failed[i]) or not (np.isfinite(F).all() and np.isfinite(G).all()))
        if self._generation and self._handed == len(self._generation) and all(
                point_key(x) in self._values for x in self._generation):
            self._tell_generation()

    def _tell_generation(self) -> None:
        from pymoo.core.evaluator import Evaluator
        from pymoo.core.population import Population
        from pymoo.problems.static import StaticProblem

        told = [self._values[point_key(x)] for x in self._generation]
        F = np.stack([t[0] for t in told])
        G = np.stack([t[1] for t in told]) if self.n_constraints else np.zeros((len(told), 0))
        bad = np.array([t[2] for t in told])
        if bad.any():  # failed points: worse than every told value, so that they rank last
            for M in (F, G):
                if M.shape[1]:
                    ok = M[~bad]
                    worst = (np.abs(ok).max(0) * 2.0 + 1.0) if ok.size else np.ones(M.shape[1])
                    M[bad] = worst
        pop = Population.merge(*self._parts) if len(self._parts) > 1 else self._parts[0]
        static = StaticProblem(self._problem, F=F, **({"G": G} if self.n_constraints else {}))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            Evaluator().eval(static, pop)
            self.lib.tell(infills=pop)
        for x in self._generation:
            self._values.pop(point_key(x), None)
        self._parts, self._generation, self._handed = [], [], 0
        self._count += 1

    def _observe(self, u: Tensor, outcome: Outcome) -> None:
        raise ValueError("pymoo-nsga2: tell got a point that is not part of the current generation")

