"""The interface every strategy of bo implements (``Strategy``) and what it sees (``AskState``).

bo's core (initial design, GP, acquisition, trust region) proposes every point that no strategy
takes. A strategy is one mechanism beyond it, with its own small frozen config (``cfg``), in one
of two kinds:

* ``needs_model = False`` (a *chain*: local descent, gradient polish): consulted in the optimizer's
  order before the GP is fitted, once the initial design is asked; ``propose`` returns up to ``k``
  points of the problem's unit cube with their ask infos (fewer, or none, to let the next
  strategy or the core go on).
* ``needs_model = True`` (a *model step*: the GP's own constrained optimum in the end-game, the
  feasibility step): consulted after the core's fit, with ``state.ctx`` set; ``propose`` returns
  the ask's first point in the core's search cube (one list entry) or nothing, and the
  acquisition proposes the rest.

``wants(state)`` says whether it takes over now (cheap: it runs on every ask); ``begin_ask``
runs before every ask, ``observe`` after every tell; ``state_dict`` / ``load_state_dict`` hold
everything it needs to resume bit for bit (with the told data, which the optimizer keeps);
``convergence`` may declare the run converged (``Optimizer.convergence``). Strategies are
deterministic functions of the told data and their state; randomness comes from the core's seeds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from torch import Tensor

from wingbo.optim.base import ObservedData
from wingbo.problems.base import Outcome

if TYPE_CHECKING:
    from wingbo.optim.bo.optimizer import BayesianOptimizer
    from wingbo.optim.bo.proposal import AskContext

__all__ = ["AskState", "Strategy"]


@dataclass
class AskState:
    """One ask as a strategy sees it: ``opt`` the composing optimizer (its ``data``, ``n_told``,
    ``trust_region``, ``grid`` and helpers, read-only), ``k`` the points still to propose,
    ``already`` this ask's earlier points (problem cube, ``d`` each), ``ctx`` the core's fitted
    model and search box (model steps only), ``notes``: entries added to every point's ask info."""

    opt: "BayesianOptimizer"
    k: int
    already: list[Tensor] = field(default_factory=list)
    ctx: "AskContext | None" = None
    notes: dict[str, Any] = field(default_factory=dict)

    @property
    def data(self) -> ObservedData:
        return self.opt.data


class Strategy:
    """Base class: a strategy that never takes over. Subclasses set ``name`` (the key of its state
    and of the ``without`` option), ``cfg`` and override what they need."""

    name: str = "strategy"
    needs_model: bool = False
    #: whether the runner must evaluate with gradients for it
    wants_gradients: bool = False
    cfg: Any = None

    def wants(self, state: AskState) -> bool:
        """Whether this strategy proposes (part of) this ask."""
        return False

    def propose(self, state: AskState) -> tuple[list[Tensor], list[dict[str, Any]]]:
        """Points and their ask infos (see the module docstring for the cube and the count)."""
        return [], []

    def begin_ask(self, state: AskState) -> None:
        """Before every ask (e.g. to reopen a collapsed trust region)."""

    def observe(self, opt: "BayesianOptimizer", u: Tensor, outcome: Outcome) -> None:
        """After every tell, ``opt.data`` already holding the told rows ``u`` (``n x d``)."""

    def convergence(self, opt: "BayesianOptimizer") -> str | None:
        """Why the run has converged (one line), or None."""
        return None

    def config(self) -> dict[str, Any]:
        """The strategy's settings, for the run's metadata."""
        return {} if self.cfg is None else asdict(self.cfg)

    def state_dict(self, data: ObservedData) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any], data: ObservedData) -> None:
        pass
