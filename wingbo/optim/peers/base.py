"""What the peer adapters share: the optional import, and resume by replay.

A peer is a thin adapter: it owns one object of the library (an Optuna study, an Ax client, a
CMA-ES instance, ...) and forwards ``ask``/``tell`` to it; it never re-implements the method.
The libraries have no exact state API (Ax's JSON snapshot restores the experiment but not the
model's warm start, so its next ask differs; Optuna's and pycma's objects would have to be
pickled, which ties a checkpoint to a library version), so ``LibraryPeer`` keeps the *history*
instead: the points it asked (``n x d``) and the sequence of asks and tells. The told
outcomes are the base class's ``ObservedData``. ``load_state_dict`` only stores the history;
the next ``ask``/``tell`` builds a fresh library object with the same seed and replays it:
every recorded ask is asked again (and checked against the recorded points, bit for bit)
and every tell told again. The libraries are deterministic given their seed and the
outcomes, so the replayed object is in the state of the uninterrupted one, and the next asks
are identical (the optimiser contract's round-trip and resume tests check it for every
peer). Replaying costs the library's own proposal time again (no evaluations).

If a replayed ask differs from the recorded one (a library that is not deterministic on
this machine, or a different library version), the adapter warns and continues from the
recorded points (``_observe`` tells them to the library as points it did not propose), so a
resume still uses every recorded sample, but is no longer identical to an uninterrupted run.
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any

import torch
from torch import Tensor

from wingbo.errors import MethodUnavailableError
from wingbo.optim.base import Optimizer
from wingbo.problems.base import Outcome

__all__ = ["INSTALL_HINT", "require", "LibraryPeer", "rows_outcome"]

INSTALL_HINT = "pip install 'wingbo[peers]' (from a checkout: pip install -e \".[peers]\")"


def require(module: str, method: str, package: str | None = None) -> Any:
    """``importlib.import_module(module)``, or ``MethodUnavailableError`` saying what to install."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MethodUnavailableError(
            f"method {method!r} needs the {package or module.split('.')[0]} package ({exc}); {INSTALL_HINT}"
        ) from None


def rows_outcome(outcome: Outcome, rows: Tensor | list[int]) -> Outcome:
    """The outcomes of some rows (values only: what the libraries are told; every objective of a
    multi-objective problem)."""
    idx = torch.as_tensor(rows, dtype=torch.long)
    return Outcome(outcome.objective[idx], outcome.slacks[idx], outcome.failed[idx],
                   objectives=None if outcome.objectives is None else outcome.objectives[idx])


class LibraryPeer(Optimizer):
    """Base of the adapters over a library object: ask/tell forwarded, resume by replay.

    Subclasses implement ``_new_library()`` (a fresh, seeded library object), ``_lib_ask(n)``
    (``n x d`` unit-cube points from ``self.lib``; sets ``self.last_ask_info``) and
    ``_lib_tell(u, outcome)`` (tell the library the outcomes of asked points), and may
    implement ``_observe(u, outcome)`` (tell points the library did not propose; default:
    refuse). An adapter whose library optimises several objectives sets ``multi_objective = True``
    and passes ``n_objectives``; the replay then tells every objective.
    """

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0, known_constraints=(),
                 n_objectives: int = 1) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints, n_objectives=n_objectives)
        self.lib: Any = None
        self._asked = torch.empty(0, dim, dtype=torch.float64)  # every asked point, in order
        self._events: list[int] = []  # +k: an ask of k points, -k: a tell of k points
        self._replaying = False

    # ------------------------------------------------------------------ to implement
    def _new_library(self) -> Any:
        raise NotImplementedError

    def _lib_ask(self, n: int) -> Tensor:
        raise NotImplementedError

    def _lib_tell(self, u: Tensor, outcome: Outcome) -> None:
        raise NotImplementedError

    def _observe(self, u: Tensor, outcome: Outcome) -> None:
        raise ValueError(f"{self.name}: tell got points this optimiser did not ask for")

    # ------------------------------------------------------------------ the interface
    def _library(self) -> Any:
        if self.lib is None:
            self.lib = self._new_library()
            self._replay()
        return self.lib

    def _ask(self, n: int) -> Tensor:
        self._library()
        u = torch.as_tensor(self._lib_ask(n), dtype=torch.float64).reshape(n, self.dim).clamp(0.0, 1.0)
        self._asked = torch.cat([self._asked, u])
        self._events.append(n)
        return u

    def _tell(self, u: Tensor, outcome: Outcome) -> None:
        # ``self.data`` already holds the new rows (the base class adds them first); the replay
        # tells only the rows of the recorded history, which does not include this tell yet
        self._library()
        self._lib_tell(u, outcome)
        self._events.append(-outcome.n)

    def _replay(self) -> None:
        """Ask and tell the recorded history again into ``self.lib``."""
        info, a, t = dict(self.last_ask_info), 0, 0
        self._replaying = True
        try:
            for e in self._events:
                if e > 0:
                    want = self._asked[a:a + e]
                    got = torch.as_tensor(self._lib_ask(e), dtype=torch.float64).reshape(e, self.dim).clamp(0, 1)
                    if not torch.equal(got, want):
                        warnings.warn(f"{self.name}: replaying the history, ask {a}..{a + e - 1} gave other points "
                                      "than recorded (the library is not deterministic here, or its version "
                                      "changed); continuing from the recorded points, so this run is no longer "
                                      "identical to an uninterrupted one", RuntimeWarning, stacklevel=2)
                    a += e
                else:
                    k = -e
                    rows = list(range(t, t + k))
                    u = self.data.u[rows]
                    out = Outcome(self.data.objective[rows], self.data.slacks[rows], self.data.failed[rows],
                                  objectives=self.data.objectives[rows] if self.n_objectives > 1 else None)
                    self._lib_tell(u, out)
                    t += k
        finally:
            self._replaying = False
            self.last_ask_info = info

    # ------------------------------------------------------------------ state
    def _extra_state(self) -> dict[str, Any]:
        return {"asked": self._asked.clone(), "events": list(self._events)}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        self._asked = state["asked"].clone()
        self._events = [int(e) for e in state["events"]]
        self.lib = None  # rebuilt and replayed at the next ask or tell
