"""``BayesianOptimizer``: bo's core composed with its strategies, in ask/tell form. An ask: the initial
design, then each chain strategy in order may take part of it, the core proposes the rest
(``proposal.bo_points``); seeds come from ``self.generator``, so the state resumes bit for bit."""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Mapping, Sequence

import torch
from threadpoolctl import threadpool_limits
from torch import Tensor

from wingbo.optim.base import Optimizer, check_format_version
from wingbo.optim.bo.config import FORMAT_VERSION, GROUP_TYPES, BOConfig
from wingbo.optim.bo.discrete import StepGrid
from wingbo.optim.bo.elimination import KnownElimination
from wingbo.optim.bo.model import total_violation
from wingbo.optim.bo.proposal import bo_points, region_center
from wingbo.optim.bo.strategies.base import AskState, Strategy
from wingbo.optim.bo.trust_region import TrustRegion
from wingbo.optim.design import slhd
from wingbo.optim.options import option_types
from wingbo.optim.slsqp import point_key
from wingbo.problems.base import KnownConstraint, Outcome, Problem
from wingbo.sampling import sample_unit, sobol

__all__ = ["BayesianOptimizer", "migrate_state"]


def migrate_state(stored: Mapping[str, Any], what: str = "run") -> dict[str, Any]:
    """``stored`` (a state or a run's settings) in this version's format: another version is refused
    (``RunConfigError``, one line)."""
    return check_format_version(stored, "bo", FORMAT_VERSION, what)


class BayesianOptimizer(Optimizer):
    """Constrained BO: one GP per output, LogEI x probability of feasibility in a trust region, plus
    ``strategies`` (in order; default: the preset's) and the step variables ``steps`` (``{coordinate:
    unit-cube step}``). ``last_ask_info["phase"]``: ``init``, a ``proposal`` phase or a strategy's."""

    name = "bo"
    preset = "bo"

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0,
                 known_constraints: tuple[KnownConstraint, ...] = (), config: BOConfig | None = None,
                 strategies: Sequence[Strategy] | None = None, steps: Mapping[int, float] | None = None) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints)
        from wingbo.optim.bo.presets import preset_strategies

        self.cfg = config if config is not None else BOConfig()
        self.strategies = list(preset_strategies(self.preset) if strategies is None else strategies)
        names = [s.name for s in self.strategies]
        if len(set(names)) != len(names):
            raise ValueError(f"strategy names must be unique, got {names}")
        for kc in self.known_constraints:
            if not 0 <= kc.index < n_constraints:
                raise ValueError(f"known constraint index {kc.index} out of range for {n_constraints} constraints")
        self.grid = StepGrid(dict(steps or {}), dim)
        known = self.known_constraints
        self._modelled = tuple(j for j in range(n_constraints) if j not in {kc.index for kc in known})
        self.n_init = self.cfg.design.n_init if self.cfg.design.n_init is not None else 2 * (dim + 1)
        self._init_design: Tensor | None = None
        self.trust_region = TrustRegion(self.cfg.trust_region.tr_length_init)
        self._pending: dict[bytes, str] = {}  # asked, not told: point_key -> phase
        self._n_fallback = 0  # Sobol fallback points drawn
        self._hypers: dict[str, Tensor] | None = None
        self._n_bo_asks = 0
        # BO's search cube (``elimination``): one known constraint by construction (not on a grid)
        self._elim = KnownElimination.detect(known, dim) if known and not self.grid else None
        self._search_known = tuple(kc for kc in known if self._elim is None or kc.index != self._elim.index)

    # ------------------------------------------------------------------ construction
    @classmethod
    def option_fields(cls) -> dict[str, Any]:
        """The user's options: ``BOConfig``'s (flat), ``without`` (preset strategies to leave out) and
        ``<strategy>.<field>``."""
        from wingbo.optim.bo.presets import preset_strategies

        out = {k: v for tp in GROUP_TYPES.values() for k, v in option_types(tp).items()}
        out["without"] = tuple[str, ...]
        for s in preset_strategies(cls.preset):
            if s.cfg is not None:
                out.update({f"{s.name}.{k}": v for k, v in option_types(type(s.cfg)).items()})
        return out

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "BayesianOptimizer":
        """An optimiser for ``problem`` with the preset's strategies less those in ``without``."""
        from wingbo.optim.bo.presets import preset_config, preset_strategies

        without = tuple(options.pop("without", ()))
        strategies = preset_strategies(cls.preset)
        unknown = sorted(set(without) - {s.name for s in strategies})
        if unknown:
            raise TypeError(f"{cls.name!r} got unexpected option without={list(without)}: {cls.preset!r} has no "
                            f"strategy {unknown}; its strategies are {[s.name for s in strategies]}")
        for s in strategies:  # "<strategy>.<field>" options
            mine = {k.split(".", 1)[1]: options.pop(k) for k in list(options) if k.startswith(s.name + ".")}
            if mine:
                s.cfg = replace(s.cfg, **mine)
        return cls(problem.dim, problem.n_constraints, seed=seed, known_constraints=tuple(problem.known_constraints),
                   config=preset_config(cls.preset, problem.dim, **options),
                   strategies=[s for s in strategies if s.name not in without],
                   steps=StepGrid.from_problem(problem).steps)

    @classmethod
    def migrate_settings(cls, stored: Mapping[str, Any]) -> dict[str, Any]:
        return migrate_state(stored, "run")

    @property
    def wants_gradients(self) -> bool:  # type: ignore[override]
        return any(s.wants_gradients for s in self.strategies)

    def config(self) -> dict[str, Any]:
        return {**super().config(), "format_version": FORMAT_VERSION, **self.cfg.options(),
                "n_init_resolved": self.n_init, "strategies": {s.name: s.config() for s in self.strategies},
                "steps": {str(j): s for j, s in self.grid.steps.items()},
                "known_eliminated": None if self._elim is None else {"constraint": self._elim.index,
                                                                     "coordinate": self._elim.j}}

    # ------------------------------------------------------------------ ask
    def initial_design(self) -> Tensor:
        """The ``n_init x d`` initial design (deterministic in ``seed``, on the grid)."""
        if self._init_design is None:
            kind, n, d = self.cfg.design.init_design, self.n_init, self.dim
            if kind == "slhd":
                # an SLHD of fewer than 2 (d + 1) points is rarely of full rank: draw that many, keep n
                design = slhd(max(n, 2 * (d + 1)), d, torch.Generator().manual_seed(self.seed))[:n]
            else:
                design = sample_unit(kind, n, d, seed=self.seed)
            self._init_design = self.grid.round(self._to_problem(design)) if self.grid else self._to_problem(design)
        return self._init_design

    @property
    def convergence(self) -> str | None:
        return next((c for c in (s.convergence(self) for s in self.strategies) if c is not None), None)

    def _ask(self, n: int) -> Tensor:
        # one BLAS thread: the problems are tiny, and OpenBLAS's threads on a busy machine slow L-BFGS-B 100x
        with threadpool_limits(limits=1, user_api="blas"):
            self.trust_region.last_q = n
            state = AskState(self, n)
            for s in self.strategies:
                s.begin_ask(state)
            points, infos = state.already, []
            k = min(n, max(self.n_init - self.n_asked, 0))
            if k > 0:
                points += list(self.initial_design()[self.n_asked:self.n_asked + k])
                infos += [{"phase": "init"}] * k
            for s in [s for s in self.strategies if not s.needs_model] + [None]:  # None: the core
                if len(points) < n:
                    state.k = n - len(points)
                    if s is None or s.wants(state):
                        p, i = bo_points(self, state.k, state) if s is None else s.propose(state)
                        points += p
                        infos += i
            if state.notes:
                infos = [{**info, **state.notes} for info in infos]
            u = torch.stack(points).reshape(n, self.dim).clamp(0.0, 1.0)
            for row, info in zip(u.numpy(), infos):
                self._pending[point_key(row)] = info["phase"]
            self.last_ask_info = infos[0] if n == 1 else {"phase": infos[0]["phase"], "points": infos}
            return u

    # ------------------------------------------------------------------ helpers (strategies use them too)
    def _sobol_point(self) -> Tensor:
        x = self._to_problem(sobol(1, self.dim, seed=self.seed, skip=self.n_init + self._n_fallback))[0]
        self._n_fallback += 1
        return self.grid.round(x) if self.grid else x

    def _to_search(self, u: Tensor) -> Tensor:
        """Problem-cube points ``... x d`` -> BO's search cube (``elimination``)."""
        return u if self._elim is None else self._elim.to_search(u)

    def _to_problem(self, v: Tensor) -> Tensor:
        return v if self._elim is None else self._elim.to_problem(v)

    def _search_fns(self) -> list:
        """The known constraints BO still handles, as functions of search-cube points."""
        return [(lambda v, fn=kc.fn: fn(self._to_problem(v))) for kc in self._search_known]

    def _violation(self) -> Tensor:
        """``n``: each told point's total violation, in the initial design's slack units."""
        return total_violation(self.data, self.n_init)

    _region_center = region_center  # (centre row, epoch's best, least violation)

    # ------------------------------------------------------------------ tell
    def _tell(self, u: Tensor, outcome: Outcome) -> None:
        phases = [self._pending.pop(point_key(row), None) for row in u.numpy()]
        for s in self.strategies:
            s.observe(self, u, outcome)
        _row, region_best, viol = self._region_center()
        self.trust_region.update(self.cfg.trust_region, self.dim, region_best, any(p in ("tr", "feasibility-tr")
                                 for p in phases), viol, self._near_duplicate(u, phases))

    def _near_duplicate(self, u: Tensor, phases: list[str | None]) -> bool:
        """Whether a told region point of ``u`` (the last rows of ``data``) lies within ``tr_duplicate_tol``
        (max-norm) of an earlier point."""
        tol = self.cfg.trust_region.tr_duplicate_tol
        earlier = self.data.u[: len(self.data) - u.shape[0]]
        if tol is None or len(earlier) == 0:
            return False
        return any(ph in ("tr", "feasibility-tr") and float((earlier - row).abs().max(-1).values.min()) < tol
                   for row, ph in zip(u, phases))

    # ------------------------------------------------------------------ state
    def _extra_state(self) -> dict[str, Any]:
        return {"format_version": FORMAT_VERSION, "tr": self.trust_region.state_dict(),
                "pending": list(self._pending.items()), "n_fallback": self._n_fallback,
                "hypers": self._hypers, "n_bo_asks": self._n_bo_asks,
                "strategies": {s.name: s.state_dict(self.data) for s in self.strategies}}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        state = migrate_state(state, "state")
        self.trust_region = TrustRegion.from_state_dict(state["tr"])
        self._pending, self._hypers = dict(state["pending"]), state["hypers"]
        self._n_fallback, self._n_bo_asks = int(state["n_fallback"]), int(state["n_bo_asks"])
        for s in self.strategies:
            s.load_state_dict(state["strategies"].get(s.name, {}), self.data)
