"""How the runner evaluates a batch: small replaceable strategy objects.

``LocalEvaluator`` (default: in this process, one point per call, so every point is recorded
the moment it is evaluated), ``FunctionEvaluator`` (wrap a plain callable), and the base
class ``Evaluator`` whose ``completions`` yields points as they finish (in any order), which
is what a distributed evaluator needs (``wingbo.parallel.RayEvaluator``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator

from torch import Tensor

from wingbo.problems.base import Outcome, Problem

__all__ = ["Completion", "Evaluator", "LocalEvaluator", "FunctionEvaluator", "as_evaluator"]


@dataclass(frozen=True)
class Completion:
    """Points of a submitted batch that finished evaluating.

    index: positions (into the submitted ``n x d`` points) of the ``k`` finished points;
    outcome: their ``k`` outcomes; seconds: wall time of the call that produced them [s].
    """

    index: tuple[int, ...]
    outcome: Outcome
    seconds: float


class Evaluator:
    """How the runner evaluates a batch: a small replaceable strategy object.

    ``__call__(problem, u, with_gradients)`` returns the ``Outcome`` of ``n x d`` unit-cube
    points; ``completions(...)`` yields ``Completion`` objects as points finish (in any
    order), so the runner records each point as it completes. Subclasses override one or
    both (a distributed evaluator, e.g. on Ray workers, yields completions as they arrive).
    """

    name = "evaluator"

    def __call__(self, problem: Problem, u: Tensor, with_gradients: bool = False) -> Outcome:
        return problem.evaluate(u, with_gradients=with_gradients)

    def completions(self, problem: Problem, u: Tensor, with_gradients: bool = False) -> Iterator[Completion]:
        t0 = time.perf_counter()
        out = self(problem, u, with_gradients)
        yield Completion(tuple(range(u.shape[0])), out, time.perf_counter() - t0)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name}


class LocalEvaluator(Evaluator):
    """Evaluate in this process, ``chunk_size`` points per ``problem.evaluate`` call.

    chunk_size: points per call; 1 (default) records every point as soon as it is
    evaluated, so a killed process loses at most one evaluation; ``None`` evaluates the
    whole batch in one vectorised call (faster for batched GPU evaluation).
    """

    name = "local"

    def __init__(self, chunk_size: int | None = 1) -> None:
        if chunk_size is not None and chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1 or None, got {chunk_size}")
        self.chunk_size = chunk_size

    def completions(self, problem: Problem, u: Tensor, with_gradients: bool = False) -> Iterator[Completion]:
        n = u.shape[0]
        step = n if self.chunk_size is None else self.chunk_size
        for start in range(0, n, step):
            idx = tuple(range(start, min(start + step, n)))
            t0 = time.perf_counter()
            out = problem.evaluate(u[start:start + len(idx)], with_gradients=with_gradients)
            yield Completion(idx, out, time.perf_counter() - t0)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "chunk_size": self.chunk_size}


class FunctionEvaluator(Evaluator):
    """Wrap a plain callable ``fn(problem, u, with_gradients) -> Outcome`` (one completion per batch)."""

    name = "function"

    def __init__(self, fn: Callable[[Problem, Tensor, bool], Outcome]) -> None:
        self.fn = fn

    def __call__(self, problem: Problem, u: Tensor, with_gradients: bool = False) -> Outcome:
        return self.fn(problem, u, with_gradients)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "fn": getattr(self.fn, "__qualname__", repr(self.fn))}


def as_evaluator(evaluator: Evaluator | Callable | None) -> Evaluator:
    if evaluator is None:
        return LocalEvaluator()
    if isinstance(evaluator, Evaluator):
        return evaluator
    if callable(evaluator):
        return FunctionEvaluator(evaluator)
    raise TypeError(f"evaluator must be an Evaluator or a callable, got {type(evaluator).__name__}")
