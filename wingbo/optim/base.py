"""The ask/tell interface that every optimiser implements.

Contract (see docs/optimizers.md):

* ``ask(n)`` returns ``n x d`` float64 points in the unit cube; the first asks return the
  initial design. ``ask`` never evaluates anything.
* ``tell(points, outcome)`` gives the outcomes of asked points (failed rows allowed: they
  carry ``outcome.failed`` and NaN values).
* ``state_dict()`` / ``load_state_dict()`` capture everything needed to continue
  bit-for-bit: the told data, counters and the optimiser's own random generator.
* Each optimiser owns a ``torch.Generator`` seeded from ``seed``; the same seed and the same
  outcomes give the same points.
* ``last_ask_info`` describes the last proposal for the records (e.g. ``{"phase": "init"}``,
  ``{"fallback": "sobol", "reason": ...}``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from types import MappingProxyType
from typing import Any, Mapping

import torch
from torch import Tensor

from wingbo._util.seeds import as_seed
from wingbo.errors import RunConfigError
from wingbo.problems.base import KnownConstraint, KnownObjective, Outcome

__all__ = ["Optimizer", "ObservedData", "check_format_version"]



def check_format_version(stored: Mapping[str, Any], method: str, version: int, what: str = "run") -> dict[str, Any]:
    """A copy of ``stored`` (an optimiser's state or a run's settings) when its ``format_version``
    (1 where absent) is ``version``; otherwise ``RunConfigError`` in one line naming both versions."""
    found = stored.get("format_version", 1)
    if found != version:
        raise RunConfigError(f"this {what} was written by {method}'s format version {found}; this wingbo reads "
                             f"version {version} only: start a new run")
    return dict(stored)

class ObservedData:
    """All points told so far and their outcomes (float64, CPU).

    ``u``: ``n x d``; ``objective``: ``n`` (the first objective); ``objectives``: ``n x k``
    (every objective); ``slacks``: ``n x m``; ``failed``: ``n`` bool; ``penalized``: ``n`` (NaN
    where the problem defines no penalty).
    """

    def __init__(self, dim: int, n_constraints: int, n_objectives: int = 1) -> None:
        self.dim, self.m, self.k = dim, n_constraints, n_objectives
        self.u = torch.empty(0, dim, dtype=torch.float64)
        self.objective = torch.empty(0, dtype=torch.float64)
        self.objectives = torch.empty(0, n_objectives, dtype=torch.float64)
        self.slacks = torch.empty(0, n_constraints, dtype=torch.float64)
        self.failed = torch.empty(0, dtype=torch.bool)
        self.penalized = torch.empty(0, dtype=torch.float64)

    def __len__(self) -> int:
        return self.u.shape[0]

    def add(self, u: Tensor, outcome: Outcome) -> None:
        u = torch.as_tensor(u, dtype=torch.float64).reshape(-1, self.dim)
        if u.shape[0] != outcome.n:
            raise ValueError(f"tell: {u.shape[0]} points but {outcome.n} outcomes")
        if outcome.n_objectives != self.k:
            raise ValueError(f"tell: the optimiser has {self.k} objective(s), the outcomes {outcome.n_objectives}")
        pen = outcome.penalized if outcome.penalized is not None else torch.full((outcome.n,), float("nan"))
        self.u = torch.cat([self.u, u])
        self.objective = torch.cat([self.objective, outcome.objective.double()])
        self.objectives = torch.cat([self.objectives, outcome.objective_values.double()])
        self.slacks = torch.cat([self.slacks, outcome.slacks.double().reshape(u.shape[0], self.m)])
        self.failed = torch.cat([self.failed, outcome.failed.bool()])
        self.penalized = torch.cat([self.penalized, pen.double()])

    @property
    def feasible(self) -> Tensor:
        ok = ~self.failed & torch.isfinite(self.objective)
        if self.m:
            ok = ok & (self.slacks >= 0).all(-1)
        return ok

    def best_feasible(self) -> tuple[int, float] | None:
        """(index, objective) of the best feasible point, or None."""
        feas = self.feasible
        if not feas.any():
            return None
        obj = torch.where(feas, self.objective, torch.full_like(self.objective, float("inf")))
        i = int(torch.argmin(obj))
        return i, float(obj[i])

    def state_dict(self) -> dict[str, Tensor]:
        out = {"u": self.u, "objective": self.objective, "slacks": self.slacks, "failed": self.failed,
               "penalized": self.penalized}
        if self.k > 1:
            out["objectives"] = self.objectives
        return out

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        for k in ("u", "objective", "slacks", "failed", "penalized"):
            setattr(self, k, state[k].clone())
        self.objectives = state["objectives"].clone() if self.k > 1 else self.objective.unsqueeze(-1).clone()


class Optimizer(ABC):
    """Base class: owns the observed data, the generator and the ask counter.

    Args:
        dim: number of variables (unit cube ``[0, 1]^dim``).
        n_constraints: number of constraint slacks.
        seed: seed of this optimiser's own ``torch.Generator``.
        known_constraints: closed-form constraints the optimiser may use directly.
        n_objectives: number of objectives (``> 1`` only for ``multi_objective`` optimisers).
        known_objectives: closed-form objectives the optimiser may use directly.
    """

    name: str = "optimizer"
    #: whether the runner should evaluate with ``with_gradients=True`` for this optimiser
    wants_gradients: bool = False
    #: whether it optimises problems of several objectives (``Problem.n_objectives > 1``)
    multi_objective: bool = False
    #: ``config()`` entries added since this optimiser's runs were first recorded, each with the
    #: value under which it behaves as before the entry existed: a resumed run whose stored
    #: settings (``run.json``'s ``optimizer``) lack one is pinned to it
    #: (``wingbo.optim.registry.make_resumed_optimizer``), and the runner's resume check accepts
    #: the missing key when the value now equals it. An entry with no such value is left out, so
    #: that such a run is refused. Empty: every missing entry is a difference.
    options_before_added: Mapping[str, Any] = MappingProxyType({})

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0,
                 known_constraints: tuple[KnownConstraint, ...] = (), n_objectives: int = 1,
                 known_objectives: tuple[KnownObjective, ...] = ()) -> None:
        if dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        if n_objectives < 1 or (n_objectives > 1 and not self.multi_objective):
            raise ValueError(f"{self.name} optimises one objective, got n_objectives = {n_objectives}")
        self.dim, self.n_constraints, self.seed = dim, n_constraints, as_seed(seed)
        self.n_objectives = n_objectives
        self.known_constraints = tuple(known_constraints)
        self.known_objectives = tuple(known_objectives)
        self.generator = torch.Generator().manual_seed(self.seed)
        self.data = ObservedData(dim, n_constraints, n_objectives)
        self.n_asked = 0
        self.n_told = 0
        self.last_ask_info: dict[str, Any] = {}

    # ------------------------------------------------------------------ interface
    def ask(self, n: int = 1) -> Tensor:
        """``n x dim`` points in the unit cube to evaluate next."""
        if n < 1:
            raise ValueError(f"ask needs n >= 1, got {n}")
        self.last_ask_info = {}
        u = self._ask(n)
        u = torch.as_tensor(u, dtype=torch.float64).reshape(n, self.dim).clamp(0.0, 1.0)
        self.n_asked += n
        return u

    def tell(self, u: Tensor, outcome: Outcome) -> None:
        """Record the outcomes of evaluated points (failed rows allowed)."""
        self.data.add(u, outcome)
        self.n_told += outcome.n
        self._tell(torch.as_tensor(u, dtype=torch.float64).reshape(-1, self.dim), outcome)

    @abstractmethod
    def _ask(self, n: int) -> Tensor:
        ...

    def _tell(self, u: Tensor, outcome: Outcome) -> None:
        """Hook for optimiser-specific updates after ``self.data`` has the new rows."""

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly (data, counters, generator, extras)."""
        return {"name": self.name, "seed": self.seed, "n_asked": self.n_asked, "n_told": self.n_told,
                "generator": self.generator.get_state(), "data": self.data.state_dict(),
                "extra": self._extra_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("name") != self.name:
            raise ValueError(f"state is for optimiser {state.get('name')!r}, not {self.name!r}")
        self.seed = int(state["seed"])
        self.n_asked, self.n_told = int(state["n_asked"]), int(state["n_told"])
        self.generator.set_state(state["generator"])
        self.data.load_state_dict(state["data"])
        self._load_extra_state(state.get("extra", {}))

    def _extra_state(self) -> dict[str, Any]:
        return {}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        pass

    @property
    def convergence(self) -> str | None:
        """Why the optimiser considers itself converged (one line), or None (the default: never).

        The runner's ``Converged`` criterion (``wingbo.termination``) stops a run on it. It must
        be a function of the optimiser's state (told data and counters), so that a resumed run
        stops where an uninterrupted one does."""
        return None

    def config(self) -> dict[str, Any]:
        """JSON-serialisable settings for run metadata."""
        return {"name": self.name, "seed": self.seed}
