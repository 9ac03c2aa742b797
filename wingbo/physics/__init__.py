"""UBET physics: geometry -> kinematics -> aerodynamic terms -> inertia -> power -> evaluator."""

from wingbo.physics.components import Components
from wingbo.physics.evaluator import Resolution, UBETEvaluator, UBETHistoryResult, UBETResult, evaluate

__all__ = ["Components", "Resolution", "UBETEvaluator", "UBETHistoryResult", "UBETResult", "evaluate"]
