"""UBET physics: geometry -> kinematics -> aerodynamic terms -> inertia -> power -> evaluator."""

from .components import Components
from .evaluator import Resolution, UBETEvaluator, UBETHistoryResult, UBETResult, evaluate

__all__ = ["Components", "Resolution", "UBETEvaluator", "UBETHistoryResult", "UBETResult", "evaluate"]
