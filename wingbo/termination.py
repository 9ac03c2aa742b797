"""When a run stops: termination criteria the runner asks after every tell (pymoo's ``Termination``).

The budget always applies (``run(..., budget)``); these criteria stop a run earlier::

    from wingbo.termination import Converged, Stall, Target, WallTime, parse_stop
    run(problem, optimizer, 200, "runs/x", stop=[Converged(), Stall(40)])
    run(problem, optimizer, 200, "runs/y", stop=parse_stop(["target=0.02326", "wall=60"]))

* ``Target(value)``: the best feasible objective is at or below ``value``;
* ``Stall(evaluations, rtol)``: the best feasible objective has not improved by more than
  ``rtol`` (relative) in the last ``evaluations`` evaluations (counted from the first
  feasible point; before it, no stall is declared);
* ``Converged()``: the optimiser declares convergence (``Optimizer.convergence``; bo-grad:
  its gradient polish ended at a point that satisfies the KKT conditions to tolerance and
  the trust region around it collapsed without finding better);
* ``WallTime(seconds)``: this call of ``run`` has run ``seconds`` of wall-clock time.

A criterion sees a ``RunState`` after each tell (and once at the start of a call, so a run
that already met its criterion stops at once). Every criterion except ``WallTime`` is a
function of the told data and the optimiser's state alone, so a resumed run stops exactly
where an uninterrupted one does. The reason is written to ``run.json`` (``stop_reason``)
and printed by ``wingbo optimize``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Sequence

from wingbo.errors import ConfigError

__all__ = ["RunState", "Termination", "Budget", "Target", "Stall", "Converged", "WallTime", "parse_stop",
           "STOP_HELP", "describe_all", "from_descriptions"]


@dataclass(frozen=True)
class RunState:
    """What a criterion sees. n_evaluations: told evaluations of the run (all calls);
    best_so_far: ``n_evaluations`` floats, the best feasible objective after each evaluation
    (inf before the first feasible one); convergence: the optimiser's declaration (or None);
    elapsed_seconds: wall time of this call of ``run`` [s]."""

    n_evaluations: int
    best_so_far: Sequence[float]
    convergence: str | None
    elapsed_seconds: float

    @property
    def best(self) -> float:
        return float(self.best_so_far[-1]) if len(self.best_so_far) else math.inf


class Termination(ABC):
    """A stop rule: ``reason(state)`` is None to go on, else one line saying why the run stops."""

    @abstractmethod
    def reason(self, state: RunState) -> str | None:
        ...

    @abstractmethod
    def describe(self) -> str:
        """The rule as ``--stop`` writes it (``stall=30:1e-06``)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.describe()!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Termination) and self.describe() == other.describe()

    def __hash__(self) -> int:
        return hash(self.describe())


class Budget(Termination):
    """``evaluations`` told evaluations (the run's budget; always in force)."""

    def __init__(self, evaluations: int) -> None:
        if isinstance(evaluations, bool) or not isinstance(evaluations, int) or evaluations < 1:
            raise ConfigError(f"budget must be a positive integer, got {evaluations!r}")
        self.evaluations = evaluations

    def reason(self, state: RunState) -> str | None:
        if state.n_evaluations >= self.evaluations:
            return f"budget: {self.evaluations} evaluations"
        return None

    def describe(self) -> str:
        return f"budget={self.evaluations}"


class Target(Termination):
    """The best feasible objective is at or below ``value``."""

    def __init__(self, value: float) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"target must be a finite number, got {value!r}")
        self.value = float(value)

    def reason(self, state: RunState) -> str | None:
        if state.best <= self.value:
            return f"target: best feasible objective {state.best:.8g} <= {self.value:.8g}"
        return None

    def describe(self) -> str:
        return f"target={self.value!r}"


class Stall(Termination):
    """No improvement of the best feasible objective by more than ``rtol`` (relative to
    ``|best|``) in the last ``evaluations`` evaluations."""

    def __init__(self, evaluations: int = 30, rtol: float = 1e-6) -> None:
        if isinstance(evaluations, bool) or not isinstance(evaluations, int) or evaluations < 1:
            raise ConfigError(f"stall: evaluations must be a positive integer, got {evaluations!r}")
        if isinstance(rtol, bool) or not isinstance(rtol, (int, float)) or not (math.isfinite(rtol) and rtol >= 0):
            raise ConfigError(f"stall: rtol must be a finite number >= 0, got {rtol!r}")
        self.evaluations, self.rtol = evaluations, float(rtol)

    def last_improvement(self, best_so_far: Sequence[float]) -> int | None:
        """Index of the last evaluation that improved the best by more than ``rtol`` (the first
        feasible one counts), or None before any feasible evaluation."""
        last, ref = None, math.inf
        for i, b in enumerate(best_so_far):
            if b < ref and (not math.isfinite(ref) or ref - b > self.rtol * abs(ref)):
                last, ref = i, b
        return last

    def reason(self, state: RunState) -> str | None:
        last = self.last_improvement(state.best_so_far)
        if last is None:
            return None
        since = state.n_evaluations - 1 - last
        if since >= self.evaluations:
            return (f"stall: no improvement of the best feasible objective by more than {self.rtol:g} (relative) "
                    f"in {since} evaluations (best {state.best:.8g} since evaluation {last})")
        return None

    def describe(self) -> str:
        return f"stall={self.evaluations}:{self.rtol!r}"


class Converged(Termination):
    """The optimiser declares convergence (``Optimizer.convergence`` is not None)."""

    def reason(self, state: RunState) -> str | None:
        return None if state.convergence is None else f"converged: {state.convergence}"

    def describe(self) -> str:
        return "converged"


class WallTime(Termination):
    """``seconds`` of wall-clock time in this call of ``run`` (not reproducible by nature)."""

    def __init__(self, seconds: float) -> None:
        if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not (
                math.isfinite(seconds) and seconds > 0):
            raise ConfigError(f"wall time must be a number of seconds > 0, got {seconds!r}")
        self.seconds = float(seconds)

    def reason(self, state: RunState) -> str | None:
        if state.elapsed_seconds >= self.seconds:
            return f"wall time: {state.elapsed_seconds:.1f} s >= {self.seconds:g} s"
        return None

    def describe(self) -> str:
        return f"wall={self.seconds:g}"


STOP_HELP = ("converged (the optimiser declares convergence), budget (only the budget), target=VALUE, "
             "stall=N[:RTOL] (no relative improvement > RTOL, default 1e-6, in N evaluations), "
             "wall=SECONDS")


def parse_stop(items: Sequence[str]) -> list[Termination]:
    """``["converged", "stall=30:1e-6", ...]`` -> criteria; ``"budget"`` adds none (the budget
    always applies). Raises ``ConfigError`` naming the bad item."""
    out: list[Termination] = []
    for item in items:
        name, sep, arg = str(item).strip().partition("=")
        name = name.strip().lower()
        try:
            if name == "budget" and not sep:
                continue
            if name == "converged" and not sep:
                out.append(Converged())
            elif name == "target" and sep:
                out.append(Target(_float(arg)))
            elif name == "stall" and sep:
                n, _, rtol = arg.partition(":")
                out.append(Stall(_int(n), _float(rtol) if rtol else 1e-6))
            elif name in ("wall", "wall_time", "time") and sep:
                out.append(WallTime(_float(arg.rstrip("s"))))
            else:
                raise ConfigError(f"unknown stop rule; use {STOP_HELP}")
        except ConfigError as exc:
            raise ConfigError(f"--stop {item!r}: {exc}") from None
    unique: list[Termination] = []
    for t in out:
        if t not in unique:
            unique.append(t)
    return unique


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ConfigError(f"{text!r} is not a number") from None


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ConfigError(f"{text!r} is not an integer") from None


def describe_all(criteria: Sequence[Termination]) -> list[str]:
    """JSON for run metadata."""
    return [t.describe() for t in criteria]


def from_descriptions(items: Sequence[Any]) -> list[Termination]:
    """The inverse of ``describe_all`` (``budget=N`` entries are dropped: the budget is the run's)."""
    return parse_stop([str(i) for i in items if not str(i).startswith("budget=")])
