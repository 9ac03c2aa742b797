"""The registry's bo methods, in one place: each is bo's core plus a list of strategies.

* ``bo``: the core, the COBYLA local search, its chains from the neighbouring grid values of
  declared step variables, the end-game model step and the feasibility step.
* ``bo-grad``: the core from d + 2 initial points (the polish needs a start, not a global model)
  and the gradient polish with its convergence check; no model steps (its chains do the local
  work) and no derivative-free local search.

docs/bo.md gives each default's evidence. Build a variant in code with
``BayesianOptimizer(..., strategies=[...])`` (a preset's list, less one, plus your own), or from
the command line with ``--option without=["local-search"]``.
"""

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
