"""Strategies of bo beyond its core, one module each (``base`` holds the interface)."""

from wingbo.optim.bo.strategies.base import AskState, Strategy
from wingbo.optim.bo.strategies.local_search import LocalSearch, LocalSearchConfig
from wingbo.optim.bo.strategies.model_steps import (EndgameExploit, EndgameExploitConfig, FeasibilityStep,
                                                    FeasibilityStepConfig)
from wingbo.optim.bo.strategies.polish import Polish, PolishConfig

__all__ = ["AskState", "Strategy", "LocalSearch", "LocalSearchConfig", "EndgameExploit",
           "EndgameExploitConfig", "FeasibilityStep", "FeasibilityStepConfig", "Polish", "PolishConfig"]
