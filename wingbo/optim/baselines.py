"""Baselines: scrambled Sobol search and uniform random search.

Neither looks at the outcomes, so both take any number of objectives (``multi_objective``)
and ask the same points whatever the problem returns. Both are exact under resume because
their whole state is the ask counter (Sobol: the position in the seeded scrambled sequence)
or the optimiser's own ``torch.Generator`` (random), which the base class's ``state_dict``
captures.
"""

from __future__ import annotations

import inspect
from typing import Any

import torch
from torch import Tensor

from wingbo.problems.base import KnownConstraint, KnownObjective, Problem
from wingbo.sampling import sobol
from wingbo.optim.base import Optimizer

__all__ = ["SobolSearch", "RandomSearch"]


class _Baseline(Optimizer):
    multi_objective = True

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "_Baseline":
        """An optimiser for ``problem`` (dimension, constraints) with ``seed`` and options."""
        allowed = [p for p in inspect.signature(cls.__init__).parameters
                   if p not in ("self", "dim", "n_constraints", "seed", "known_constraints", "n_objectives",
                                "known_objectives")]
        unknown = sorted(set(options) - set(allowed))
        if unknown:
            raise TypeError(f"{cls.__name__} ({cls.name!r}) got unexpected option(s) {unknown}; "
                            f"its options are {allowed or 'none'}")
        return cls(problem.dim, problem.n_constraints, seed=seed,
                   known_constraints=tuple(problem.known_constraints), n_objectives=problem.n_objectives,
                   known_objectives=tuple(problem.known_objectives), **options)


class SobolSearch(_Baseline):
    """Points of a scrambled (Owen) Sobol sequence seeded by ``seed``, in order.

    ``ask(n)`` returns the next ``n`` points of the sequence (so batches of any size give
    the same samples as one long draw). ``scramble=False`` gives the plain sequence
    (starting at the origin; then ``seed`` has no effect).
    """

    name = "sobol"

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0,
                 known_constraints: tuple[KnownConstraint, ...] = (), n_objectives: int = 1,
                 known_objectives: tuple[KnownObjective, ...] = (), scramble: bool = True) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints, n_objectives, known_objectives)
        self.scramble = bool(scramble)

    def _ask(self, n: int) -> Tensor:
        self.last_ask_info = {"phase": "sobol", "first_index": self.n_asked}
        if self.scramble:
            return sobol(n, self.dim, seed=self.seed, skip=self.n_asked)
        from scipy.stats import qmc
        import warnings

        engine = qmc.Sobol(self.dim, scramble=False)
        if self.n_asked:
            engine.fast_forward(self.n_asked)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            return torch.as_tensor(engine.random(n), dtype=torch.float64)

    def config(self) -> dict[str, Any]:
        return {**super().config(), "scramble": self.scramble}


class RandomSearch(_Baseline):
    """Independent uniform points in the unit cube from the optimiser's own generator."""

    name = "random"

    def _ask(self, n: int) -> Tensor:
        self.last_ask_info = {"phase": "random"}
        return torch.rand(n, self.dim, generator=self.generator, dtype=torch.float64)
