"""The interface of bo's strategies (``Strategy``) and what they see (``AskState``). The core proposes
every point no strategy takes. A strategy has its own frozen config (``cfg``) and is one of two kinds:

* ``needs_model = False`` (a *chain*: local descent, polish): consulted in order after the initial
  design, before the GP fit; ``propose`` returns up to ``k`` points of the problem's cube.
* ``needs_model = True`` (a *model step*): consulted after the fit, ``state.ctx`` set; ``propose``
  returns the ask's first point in the core's search cube, or nothing.

``wants`` (cheap, every ask) says whether it takes over now; ``begin_ask`` / ``observe`` run before every
ask / after every tell; ``state_dict`` / ``load_state_dict`` resume it bit for bit (with the told data);
``convergence`` may end the run. Strategies are deterministic."""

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
    """One ask: ``opt`` the optimizer (read-only), ``k`` the points still to propose, ``already``
    this ask's earlier points (problem cube), ``ctx`` the core's fit (model steps only),
    ``notes`` entries for every point's ask info."""

    opt: "BayesianOptimizer"
    k: int
    already: list[Tensor] = field(default_factory=list)
    ctx: "AskContext | None" = None
    notes: dict[str, Any] = field(default_factory=dict)

    @property
    def data(self) -> ObservedData:
        return self.opt.data


class Strategy:
    """A strategy that never takes over; subclasses set ``name`` (its state's key and the
    ``without`` option's), ``cfg`` and override what they need."""

    name: str = "strategy"
    needs_model: bool = False
    wants_gradients: bool = False  # the runner must evaluate with gradients for it
    cfg: Any = None

    def wants(self, state: AskState) -> bool:
        """Whether this strategy proposes (part of) this ask."""
        return False

    def propose(self, state: AskState) -> tuple[list[Tensor], list[dict[str, Any]]]:
        """Points and their ask infos (the module docstring says which cube, how many)."""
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
