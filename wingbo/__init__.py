"""wingbo: design hovering flapping wings with a torch UBET model, surrogates and Bayesian optimisation."""

from wingbo.constants import DEFAULT_CONSTANTS, PhysicalConstants
from wingbo.physics import Resolution, UBETEvaluator, UBETResult, evaluate
from wingbo.records.core import read_run
from wingbo.space import COLUMNS, PAPER_OPTIMUM, TABLE1_SPACE, DesignError, ParameterSpace

__version__ = "0.1.0"

__all__ = [
    "COLUMNS", "DEFAULT_CONSTANTS", "DesignError", "PAPER_OPTIMUM", "ParameterSpace", "PhysicalConstants",
    "Resolution", "TABLE1_SPACE", "read_run", "UBETEvaluator", "UBETResult", "evaluate", "__version__",
]
