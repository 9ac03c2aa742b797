"""Multi-objective Bayesian optimisation: constrained qLogNEHVI (``mobo``) and its gradient-aware
variant (``mobo-grad``), which polishes front points by epsilon-constraint steps on the
evaluator's gradients. See docs/mobo.md.

    config.py       the options (``MOBOConfig``, ``PolishConfig``)
    model.py        the GP of the modelled outputs, the known objectives and constraints beside it
    acquisition.py  qLogNEHVI / log probability of feasibility, their sampler and optimisation
    polish.py       mobo-grad's epsilon-constraint SLSQP chains on the evaluator's gradients
    optimizer.py    ``MultiObjectiveBO``, ``GradientMultiObjectiveBO``: ask/tell/state
"""

from wingbo.optim.mobo.config import MOBOConfig, PolishConfig
from wingbo.optim.mobo.optimizer import GradientMultiObjectiveBO, MultiObjectiveBO

__all__ = ["MOBOConfig", "PolishConfig", "MultiObjectiveBO", "GradientMultiObjectiveBO"]
