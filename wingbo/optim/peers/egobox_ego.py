"""``egobox``: egobox's constrained EGO (``egobox.Egor``) through its ask/tell call ``suggest``.

``Egor(xspecs = [[0, 1]] * d, cstr_specs = [CstrSpec.geq(0, tol)] * m, seed)``: the unit cube,
and each slack as egobox's ">= 0" constraint (egobox accepts the bound form, so our slacks go
in unchanged: no sign conversion). The initial design is egobox's own optimised LHS
(``egobox.lhs(xspecs, n_doe, seed)``); every later ask is ``egor.suggest(x_told, y_told)``
with ``y = [objective, slack_1, ...]`` (egobox's constrained log-EI infill with its GP
mixture; for ``ask(n > 1)`` egobox's qEI with the Kriging believer). ``suggest`` is a function of the data and the seed alone, so the state is the told
data and resume is exact without a replay; each call's seed is ``seed + ask index``.
Failed points are left out of the data (egobox's ``FailsafeStrategy.REJECTION``: NaN would
break its GP training). When egobox cannot fit (too few distinct feasible/finite points, a
Rust panic) the ask falls back to the next LHS point and ``last_ask_info`` says why.

Options (``EgoboxConfig``): ``n_doe`` (initial LHS points; None: d + 1, at least 3),
``cstr_tol`` (egobox's constraint tolerance; default 1e-6, egobox's 1e-4 would call slightly
infeasible points feasible), and two of egobox's own settings at egobox's defaults, to take its
method apart: ``infill_optimizer`` ("cobyla" or "slsqp": what maximises the infill criterion,
egobox's ``InfillOptimizer``) and ``cstr_infill`` (True: the infill criterion times the
constraints' probability of feasibility, as bo's LogCEI, on top of egobox's constraint strategy,
the constraints' GP means >= 0 in the infill's optimisation).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
import torch
from torch import Tensor

from wingbo.optim.base import Optimizer
from wingbo.optim.peers.base import require
from wingbo.problems.base import Problem

__all__ = ["EgoboxConfig", "EgoboxOptimizer"]

#: egobox's ``InfillOptimizer`` members, by our option's value
INFILL_OPTIMIZERS = ("cobyla", "slsqp")


@dataclass(frozen=True)
class EgoboxConfig:
    """Settings of the ``egobox`` peer (see the module docstring)."""

    n_doe: int | None = None
    cstr_tol: float = 1e-6
    infill_optimizer: str = "cobyla"
    cstr_infill: bool = False

    def __post_init__(self) -> None:
        if self.n_doe is not None and self.n_doe < 2:
            raise ValueError(f"n_doe must be >= 2, got {self.n_doe}")
        if not self.cstr_tol > 0:
            raise ValueError(f"cstr_tol must be > 0, got {self.cstr_tol}")
        if self.infill_optimizer not in INFILL_OPTIMIZERS:
            raise ValueError(f"infill_optimizer must be one of {INFILL_OPTIMIZERS}, got {self.infill_optimizer!r}")
        if not isinstance(self.cstr_infill, bool):
            raise ValueError(f"cstr_infill must be true or false, got {self.cstr_infill!r}")


class EgoboxOptimizer(Optimizer):
    """egobox's constrained EGO; see the module docstring."""

    name = "egobox"
    options_source = EgoboxConfig
    #: runs recorded before these options existed ran on egobox's defaults
    options_before_added = MappingProxyType({"infill_optimizer": "cobyla", "cstr_infill": False})

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0, known_constraints=(),
                 config: EgoboxConfig | None = None, **options: Any) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints)
        self.cfg = config if config is not None else EgoboxConfig(**options)
        self.egobox = require("egobox", self.name)
        self._xspecs = [[0.0, 1.0]] * dim
        self._lhs_cache: np.ndarray | None = None
        self._fallbacks = 0

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "EgoboxOptimizer":
        return cls(problem.dim, problem.n_constraints, seed=seed, **options)

    def config(self) -> dict[str, Any]:
        return {**super().config(), **asdict(self.cfg), "egobox": getattr(self.egobox, "__version__", "")}

    @property
    def n_doe(self) -> int:
        return self.cfg.n_doe if self.cfg.n_doe is not None else max(3, self.dim + 1)

    def _lhs(self, k: int) -> np.ndarray:
        """Point ``k`` of egobox's LHS designs (the initial design, then further designs as fallbacks)."""
        block, i = divmod(k, self.n_doe)
        if block == 0:
            if self._lhs_cache is None:
                self._lhs_cache = np.asarray(self.egobox.lhs(self._xspecs, self.n_doe, seed=self.seed), dtype=float)
            return self._lhs_cache[i]
        return np.asarray(self.egobox.lhs(self._xspecs, self.n_doe, seed=self.seed + 1000 * block), dtype=float)[i]

    def _ask(self, n: int) -> Tensor:
        out: list[np.ndarray] = []
        info: dict[str, Any] = {}
        while len(out) < n:
            k = self.n_asked + len(out)
            if k < self.n_doe:
                out.append(self._lhs(k))
                info = info or {"phase": "doe"}
                continue
            x, why = self._suggest(n - len(out), k)
            if x is None:
                out.append(self._lhs(self.n_doe + self._n_fallback()))
                self._fallbacks += 1
                info = {"phase": "fallback", "fallback": "lhs", "reason": why}
            else:
                out += list(x[: n - len(out)])
                info = info or {"phase": "ego"}
        self.last_ask_info = info
        return torch.as_tensor(np.clip(np.stack(out[:n]), 0.0, 1.0), dtype=torch.float64)

    def _n_fallback(self) -> int:
        return self._fallbacks

    def _suggest(self, q: int, k: int) -> tuple[np.ndarray | None, str]:
        """``q`` points from ``Egor.suggest`` on the told data (egobox's qEI, Kriging believer, for
        q > 1), or (None, why)."""
        d = self.data
        ok = ~d.failed & torch.isfinite(d.objective) & torch.isfinite(d.slacks).all(-1)
        if int(ok.sum()) < 3:
            return None, f"only {int(ok.sum())} finite points"
        X = d.u[ok].numpy()
        Y = torch.cat([d.objective[ok].unsqueeze(-1), d.slacks[ok]], dim=-1).numpy()
        specs = [self.egobox.CstrSpec.geq(0.0, tol=self.cfg.cstr_tol) for _ in range(self.n_constraints)]
        kw: dict[str, Any] = {"seed": self.seed, "cstr_infill": self.cfg.cstr_infill,
                              "infill_optimizer": getattr(self.egobox.InfillOptimizer,
                                                          self.cfg.infill_optimizer.upper())}
        if specs:
            kw["cstr_specs"] = specs
        if q > 1:
            kw["qei_config"] = self.egobox.QEiConfig(batch=q)
        try:
            egor = self.egobox.Egor(self._xspecs, **kw)
            x = np.asarray(egor.suggest(np.ascontiguousarray(X), np.ascontiguousarray(Y), seed=self.seed + k),
                           dtype=float).reshape(-1, self.dim)
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # egobox raises Rust panics as pyo3's PanicException (a BaseException)
            return None, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"[:200]
        if not np.isfinite(x).all():
            return None, "egobox suggested a non-finite point"
        return x, ""

    def _extra_state(self) -> dict[str, Any]:
        return {"fallbacks": self._fallbacks}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        self._fallbacks = int(state.get("fallbacks", 0))
