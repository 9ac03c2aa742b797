"""The registry's bo methods in one place, each bo's core plus strategies (docs/bo.md): ``bo`` (local
search, step neighbours, end-game and feasibility model steps), ``bo-grad`` (d + 2 initial points, the
gradient polish). A variant: ``BayesianOptimizer(..., strategies=[...])`` or ``--option without=[...]``."""

from __future__ import annotations

from typing import Any, Callable

from wingbo.optim.bo.config import BOConfig
from wingbo.optim.bo.optimizer import BayesianOptimizer
from wingbo.optim.bo.strategies import EndgameExploit, FeasibilityStep, LocalSearch, Polish, Strategy
from wingbo.optim.bo.strategies.step_neighbours import StepNeighbours

__all__ = ["PRESETS", "preset_strategies", "preset_config", "GradientBayesianOptimizer"]

#: preset name -> (its strategies, its core options given the dimension)
PRESETS: dict[str, tuple[Callable[[], list[Strategy]], Callable[[int], dict[str, Any]]]] = {
    "bo": (lambda: [LocalSearch(), StepNeighbours(), EndgameExploit(), FeasibilityStep()], lambda d: {}),
    "bo-grad": (lambda: [Polish()], lambda d: {"n_init": d + 2}),
}


def preset_strategies(preset: str) -> list[Strategy]:
    """Fresh strategy objects of ``preset``, in the order the optimizer consults them."""
    return PRESETS[preset][0]()


def preset_config(preset: str, dim: int, **options: Any) -> BOConfig:
    """``BOConfig.from_options`` with ``preset``'s core options for ``dim`` under ``options``."""
    return BOConfig.from_options(**{**PRESETS[preset][1](dim), **options})


class GradientBayesianOptimizer(BayesianOptimizer):
    """The ``bo-grad`` preset (``wants_gradients``: its polish needs the evaluator's gradients)."""

    name = "bo-grad"
    preset = "bo-grad"
