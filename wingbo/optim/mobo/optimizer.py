"""``MultiObjectiveBO`` (``mobo``) and ``GradientMultiObjectiveBO`` (``mobo-grad``): ask/tell/state.

An ask: the scrambled Sobol initial design (its seed drawn from the optimiser's generator), then
for every point the model's proposal (``model.build_model``, ``acquisition``): qLogNEHVI of the
feasible front with the hypervolume reference point ``hypervolume_reference`` (the problem's, else
BoTorch's ``infer_reference_point`` of the front so far), or the log probability of feasibility
while no told point is feasible. Points asked and not told are the acquisition's ``X_pending``.
mobo-grad gives one model-phase point in ``polish.every`` to the polish (``polish.Polish``).

Determinism and resume: each model-phase ask draws one seed from ``self.generator``; the samplers
use it and every BoTorch call runs inside ``manual_seed`` of it. The state holds the told data, the
generator, the design seed, the last fit's hyperparameters (warm starts), the pending points and the
polish's state, so the next asks after a ``state_dict`` round trip are bit-identical.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import torch
from torch import Tensor

from wingbo.errors import ConfigError
from wingbo.optim.base import Optimizer, check_format_version
from wingbo.optim.bo.model import hyperparameters, with_jitter_retries
from wingbo.optim.mobo.acquisition import make_acquisition, optimize, reference_point
from wingbo.optim.mobo.config import FORMAT_VERSION, MOBOConfig, PolishConfig
from wingbo.optim.mobo.model import build_model, layout_for, usable_rows
from wingbo.optim.pareto import pareto_mask
from wingbo.optim.slsqp import point_key
from wingbo.problems.base import KnownConstraint, KnownObjective, Outcome, Problem

__all__ = ["MultiObjectiveBO", "GradientMultiObjectiveBO"]

#: Cholesky jitters of the retries after a failed fit or acquisition
JITTERS = (1e-6, 1e-4)


class MultiObjectiveBO(Optimizer):
    """Constrained multi-objective BO: qLogNEHVI on a GP of the modelled outputs, the known
    objectives and constraints used exactly.

    Args:
        dim, n_constraints, seed, known_constraints, n_objectives, known_objectives: as
            ``Optimizer`` (``n_objectives >= 2``).
        config: ``MOBOConfig`` (default: its defaults).
        hypervolume_reference: ``k`` values (the objectives' units) bounding the hypervolume that
            the acquisition improves; None: inferred from the front at every ask.

    ``last_ask_info``: ``{"phase": "init" | "feasibility" | "hvi" | "polish", "acq_value",
    "ref_point", "fit_attempts"}``, ``fallback``/``reason`` where a Sobol point replaced a failed proposal.
    """

    name = "mobo"
    multi_objective = True

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0,
                 known_constraints: tuple[KnownConstraint, ...] = (), n_objectives: int = 2,
                 known_objectives: tuple[KnownObjective, ...] = (), config: MOBOConfig | None = None,
                 hypervolume_reference: Sequence[float] | None = None) -> None:
        if n_objectives < 2:
            raise ValueError(f"{self.name} optimises several objectives, got n_objectives = {n_objectives}: "
                             f"use bo for one")
        super().__init__(dim, n_constraints, seed, known_constraints, n_objectives, known_objectives)
        self.cfg = config if config is not None else MOBOConfig()
        for kc in self.known_constraints:
            if not 0 <= kc.index < n_constraints:
                raise ValueError(f"known constraint index {kc.index} out of range for {n_constraints} constraints")
        for ko in self.known_objectives:
            if not 0 <= ko.index < n_objectives:
                raise ValueError(f"known objective index {ko.index} out of range for {n_objectives} objectives")
        if len({ko.index for ko in self.known_objectives}) == n_objectives:
            raise ValueError(f"{self.name} needs at least one objective that is not known in closed form")
        if hypervolume_reference is not None:
            hypervolume_reference = tuple(float(v) for v in hypervolume_reference)
            if len(hypervolume_reference) != n_objectives:
                raise ValueError(f"hypervolume_reference needs {n_objectives} values, got {len(hypervolume_reference)}")
        self.hypervolume_reference = hypervolume_reference
        self.layout = layout_for(n_objectives, n_constraints, self.known_objectives, self.known_constraints)
        self.n_init = self.cfg.n_init if self.cfg.n_init is not None else 2 * (dim + 1)
        self._design_seed = int(torch.randint(0, 2 ** 31 - 1, (1,), generator=self.generator))
        self._pending: dict[bytes, list[float]] = {}   # asked, not told: point_key -> point
        self._hypers: dict[str, Tensor] | None = None
        self._n_fallback = 0

    # ------------------------------------------------------------------ construction
    @classmethod
    def option_fields(cls) -> dict[str, Any]:
        import typing
        from dataclasses import fields

        hints = typing.get_type_hints(MOBOConfig)
        return {f.name: hints[f.name] for f in fields(MOBOConfig)}

    @classmethod
    def _split_options(cls, options: dict[str, Any]) -> tuple[MOBOConfig, dict[str, Any]]:
        core = {k: options.pop(k) for k in list(options) if "." not in k}
        return MOBOConfig(**core), options

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "MultiObjectiveBO":
        """An optimiser for ``problem``: its objectives, constraints, known ones and hypervolume reference."""
        if problem.n_objectives < 2:
            raise ConfigError(f"method {cls.name!r} optimises several objectives; problem {problem.name!r} has one: "
                              f"choose a single-objective method (e.g. bo)")
        cfg, rest = cls._split_options(dict(options))
        return cls(problem.dim, problem.n_constraints, seed=seed, known_constraints=tuple(problem.known_constraints),
                   n_objectives=problem.n_objectives, known_objectives=tuple(problem.known_objectives), config=cfg,
                   hypervolume_reference=problem.hypervolume_reference, **rest)

    @classmethod
    def migrate_settings(cls, stored: Mapping[str, Any]) -> dict[str, Any]:
        return check_format_version(stored, cls.name, FORMAT_VERSION, "run")

    def config(self) -> dict[str, Any]:
        return {**super().config(), "format_version": FORMAT_VERSION, **self.cfg.options(),
                "n_init_resolved": self.n_init,
                "hypervolume_reference": None if self.hypervolume_reference is None else list(self.hypervolume_reference),
                "known_objectives": [ko.index for ko in self.known_objectives],
                "known_constraints": [kc.index for kc in self.known_constraints]}

    # ------------------------------------------------------------------ ask
    def initial_design(self) -> Tensor:
        """The ``n_init x d`` scrambled Sobol design (its seed drawn from the generator at construction)."""
        engine = torch.quasirandom.SobolEngine(self.dim, scramble=True, seed=self._design_seed)
        return engine.draw(self.n_init, dtype=torch.float64)

    def _sobol_fallback(self) -> Tensor:
        engine = torch.quasirandom.SobolEngine(self.dim, scramble=True, seed=self._design_seed)
        engine.fast_forward(self.n_init + self._n_fallback)
        self._n_fallback += 1
        return engine.draw(1, dtype=torch.float64)[0]

    def _ask(self, n: int) -> Tensor:
        from threadpoolctl import threadpool_limits

        # tiny linear algebra: one BLAS thread (as bo) and one torch thread, restored after the ask
        # (with 100 told points an ask took 5-7 s of CPU on two torch threads, 1.1 s on one)
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            with threadpool_limits(limits=1, user_api="blas"):
                return self._ask_points(n)
        finally:
            torch.set_num_threads(threads)

    def _ask_points(self, n: int) -> Tensor:
        points, infos = [], []
        left = self.n_init - min(self.n_asked, self.n_init)
        if left > 0:
            k = min(n, left)
            points += list(self.initial_design()[self.n_asked:self.n_asked + k])
            infos += [{"phase": "init"}] * k
        while len(points) < n:
            p, i = self._model_points(n - len(points), points)
            points += p
            infos += i
        u = torch.stack(points).reshape(n, self.dim).clamp(0.0, 1.0)
        for row in u:
            self._pending[point_key(row.numpy())] = row.tolist()
        self.last_ask_info = infos[0] if n == 1 else {"phase": infos[0]["phase"], "points": infos}
        return u

    def _model_points(self, k: int, already: list[Tensor]) -> tuple[list[Tensor], list[dict[str, Any]]]:
        """Up to ``k`` model-phase points (at least one); ``already``: this ask's earlier points."""
        return self._acquisition_points(k, already)

    def front_mask(self) -> Tensor:
        """``n`` bool: the told points on the feasible front."""
        return pareto_mask(self.data.objectives, self.data.feasible & usable_rows(self.data))

    def reference_for(self, front: Tensor) -> tuple[float, ...]:
        """The hypervolume reference point (``k`` values, minimised): ``hypervolume_reference``,
        else BoTorch's ``infer_reference_point`` of ``front`` (``p x k``: its nadir + 10 % of its range)."""
        if self.hypervolume_reference is not None:
            return self.hypervolume_reference
        return tuple(-float(v) for v in reference_point(None, front))

    def _acquisition_points(self, k: int, already: list[Tensor]) -> tuple[list[Tensor], list[dict[str, Any]]]:
        seed = int(torch.randint(0, 2 ** 31 - 1, (1,), generator=self.generator))
        pending = list(self._pending.values()) + [p.tolist() for p in already]
        X_pending = torch.tensor(pending, dtype=torch.float64).reshape(-1, self.dim) if pending else None
        feasible = self.data.feasible & usable_rows(self.data)
        phase = "hvi" if feasible.any() else "feasibility"
        if phase == "feasibility" and not self.n_constraints:
            return self._fallback(k, "no usable point yet")
        ref = (-torch.as_tensor(self.reference_for(self.data.objectives[self.front_mask()]), dtype=torch.float64)
               if phase == "hvi" else None)
        ok = usable_rows(self.data, self.layout.modelled_slacks)
        has_known = bool(self.known_objectives or self.known_constraints)

        def attempt(i: int):
            model, gp, layout, Y = build_model(self.data, self.layout, self.cfg, self.known_objectives,
                                               self.known_constraints, self._hypers)
            acq = make_acquisition(model if has_known else gp, layout, has_known, self.cfg,
                                   self._slack_scales(layout, Y), seed, self.data.u[ok], X_pending, ref)
            X, value = optimize(acq, self.dim, k, self.cfg)
            if not bool(torch.isfinite(X).all()):
                raise ValueError("the acquisition's optimum is not finite")
            return X, value, gp

        result, errors = with_jitter_retries(attempt, JITTERS, seed)
        if result is None:
            return self._fallback(k, errors[-1] if errors else "the model failed")
        X, value, gp = result
        if gp is not None:
            self._hypers = hyperparameters(gp)
        info: dict[str, Any] = {"phase": phase, "fit_attempts": len(errors) + 1, "acq_value": float(value[-1])}
        if ref is not None:
            info["ref_point"] = [-float(r) for r in ref]
        return list(X), [dict(info)] * k

    def _slack_scales(self, layout, Y: Tensor) -> list[float]:
        """Each slack's spread over the usable told points: the std of its GP target (a modelled
        slack, ``Y``: the GP's targets) or of its exact values (a known slack); 1 where it is 0."""
        ok = usable_rows(self.data, layout.modelled_slacks)
        out = []
        for j in range(self.n_constraints):
            s = self.data.slacks[ok, j] if layout.is_known_slack(j) else Y[ok, layout.slack_cols[j]]
            sd = float(s.std()) if s.numel() > 1 else 1.0
            out.append(sd if math.isfinite(sd) and sd > 0 else 1.0)
        return out

    def _fallback(self, k: int, reason: str) -> tuple[list[Tensor], list[dict[str, Any]]]:
        pts = [self._sobol_fallback() for _ in range(k)]
        return pts, [{"phase": "sobol", "fallback": "sobol", "reason": reason}] * k

    # ------------------------------------------------------------------ tell
    def _tell(self, u: Tensor, outcome: Outcome) -> None:
        for row in u.numpy():
            self._pending.pop(point_key(row), None)

    # ------------------------------------------------------------------ state
    def _extra_state(self) -> dict[str, Any]:
        return {"format_version": FORMAT_VERSION, "design_seed": self._design_seed,
                "pending": [(k, v) for k, v in self._pending.items()], "hypers": self._hypers,
                "n_fallback": self._n_fallback}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        state = check_format_version(state, self.name, FORMAT_VERSION, "state")
        self._design_seed = int(state["design_seed"])
        self._pending = {k: list(v) for k, v in state["pending"]}
        self._hypers = state["hypers"]
        self._n_fallback = int(state["n_fallback"])


class GradientMultiObjectiveBO(MultiObjectiveBO):
    """mobo with the epsilon-constraint polish on the evaluator's gradients (``polish.Polish``):
    one model-phase point in ``polish.every`` is a polish step from a front point.

    Args: as ``MultiObjectiveBO``, and ``polish``: its ``PolishConfig``."""

    name = "mobo-grad"
    wants_gradients = True

    def __init__(self, *args: Any, polish: PolishConfig | None = None, **kwargs: Any) -> None:
        from wingbo.optim.mobo.polish import Polish

        super().__init__(*args, **kwargs)
        self.polish = Polish(polish if polish is not None else PolishConfig(), self)

    @classmethod
    def option_fields(cls) -> dict[str, Any]:
        import typing
        from dataclasses import fields

        hints = typing.get_type_hints(PolishConfig)
        return {**super().option_fields(), **{f"polish.{f.name}": hints[f.name] for f in fields(PolishConfig)}}

    @classmethod
    def _split_options(cls, options: dict[str, Any]) -> tuple[MOBOConfig, dict[str, Any]]:
        cfg, rest = super()._split_options(options)
        mine = {k.split(".", 1)[1]: rest.pop(k) for k in list(rest) if k.startswith("polish.")}
        return cfg, {**rest, "polish": PolishConfig(**mine)}

    def config(self) -> dict[str, Any]:
        from dataclasses import asdict

        return {**super().config(), "polish": asdict(self.polish.cfg)}

    def _model_points(self, k: int, already: list[Tensor]) -> tuple[list[Tensor], list[dict[str, Any]]]:
        p, i = self.polish.propose(already)
        if p:
            return p, i
        return self._acquisition_points(k, already)

    def _tell(self, u: Tensor, outcome: Outcome) -> None:
        super()._tell(u, outcome)
        self.polish.observe(u, outcome)

    def _extra_state(self) -> dict[str, Any]:
        return {**super()._extra_state(), "polish": self.polish.state_dict()}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        super()._load_extra_state(state)
        self.polish.load_state_dict(state["polish"])
