"""The generic problem protocol: a box-bounded problem, one objective to minimise and
inequality constraints given as slacks (slack >= 0 is feasible).

Optimisers see only this protocol and the unit cube; they know nothing about wings.
A user optimises their own function with ``FunctionProblem`` (see docs/problems.md):

    >>> import torch
    >>> from wingbo.problems.base import FunctionProblem
    >>> def branin_like(x):                      # x: n x 2 in the box, float64
    ...     f = (x[:, 1] - x[:, 0] ** 2) ** 2 + 0.1 * x[:, 0] ** 2
    ...     slack = 1.0 - x.pow(2).sum(-1)       # feasible inside the unit disc
    ...     return f, slack.unsqueeze(-1)
    >>> problem = FunctionProblem(branin_like, lower=[-2, -2], upper=[2, 2], constraint_names=["disc"])
    >>> problem.evaluate(torch.full((1, 2), 0.5)).feasible
    tensor([True])
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np
import torch
from torch import Tensor

from wingbo.errors import EvaluationError

__all__ = ["Outcome", "Problem", "FunctionProblem", "KnownConstraint", "KnownObjective"]


@dataclass(frozen=True)
class Outcome:
    """Outcomes of ``n`` evaluated points (all tensors float64, CPU).

    objective: ``n`` (NaN where failed); slacks: ``n x m`` (>= 0 feasible; NaN where failed);
    failed: ``n`` bool; messages: ``n`` strings ('' when fine);
    penalized: optional ``n`` exterior-penalty objective (problems that define one);
    extras: named per-point outputs to record (``{name: n tensor}``), e.g. ``lift_g``;
    objective_grad / slack_grad: optional ``n x d`` / ``n x m x d`` gradients w.r.t. the unit
    cube (only when asked for with ``with_gradients=True``);
    objectives: ``n x k`` every objective of a multi-objective problem (``k >= 2``, all
    minimised; ``objective`` is then its first column), None for one objective;
    objectives_grad: optional ``n x k x d`` gradients of ``objectives``.
    """

    objective: Tensor
    slacks: Tensor
    failed: Tensor
    messages: tuple[str, ...] = ()
    penalized: Tensor | None = None
    extras: Mapping[str, Tensor] = field(default_factory=dict)
    objective_grad: Tensor | None = None
    slack_grad: Tensor | None = None
    objectives: Tensor | None = None
    objectives_grad: Tensor | None = None

    def __post_init__(self) -> None:
        n = self.objective.shape[0]
        if self.objective.ndim != 1:
            raise ValueError(f"objective must have shape (n,), got {tuple(self.objective.shape)}")
        if self.slacks.ndim != 2 or self.slacks.shape[0] != n:
            raise ValueError(f"slacks must have shape ({n}, m), got {tuple(self.slacks.shape)}")
        if self.failed.shape != (n,):
            raise ValueError(f"failed must have shape ({n},), got {tuple(self.failed.shape)}")
        if self.messages and len(self.messages) != n:
            raise ValueError(f"messages must have {n} entries, got {len(self.messages)}")
        if self.objectives is not None:
            if self.objectives.ndim != 2 or self.objectives.shape[0] != n or self.objectives.shape[1] < 2:
                raise ValueError(f"objectives must have shape ({n}, k) with k >= 2, got {tuple(self.objectives.shape)}")
            same = (self.objectives[:, 0] == self.objective) | (self.objectives[:, 0].isnan() & self.objective.isnan())
            if not bool(same.all()):
                raise ValueError("objective must equal the first column of objectives")
        if self.objectives_grad is not None and (
                self.objectives is None or self.objectives_grad.shape[:2] != self.objectives.shape):
            raise ValueError(f"objectives_grad must have shape (n, k, d) matching objectives, got "
                             f"{tuple(self.objectives_grad.shape)}")

    @property
    def n_objectives(self) -> int:
        return 1 if self.objectives is None else self.objectives.shape[1]

    @property
    def objective_values(self) -> Tensor:
        """``n x k`` every objective (``objective`` as one column for a single-objective problem)."""
        return self.objective.unsqueeze(-1) if self.objectives is None else self.objectives

    @property
    def n(self) -> int:
        return self.objective.shape[0]

    @property
    def feasible(self) -> Tensor:
        """``n`` bool: not failed, finite, and every slack >= 0."""
        ok = ~self.failed & torch.isfinite(self.objective)
        if self.slacks.shape[-1]:
            ok = ok & (self.slacks >= 0).all(-1)
        return ok

    def message(self, i: int) -> str:
        return self.messages[i] if self.messages else ""

    def select(self, index: Tensor | Sequence[int] | slice) -> "Outcome":
        """The outcomes of a subset of the points."""
        if not isinstance(index, slice):
            index = torch.as_tensor(index, dtype=torch.long)
            msgs = tuple(self.message(int(i)) for i in index) if self.messages else ()
        else:
            msgs = self.messages[index] if self.messages else ()
        sel = lambda x: None if x is None else x[index]  # noqa: E731
        return Outcome(self.objective[index], self.slacks[index], self.failed[index], msgs,
                       sel(self.penalized), {k: v[index] for k, v in self.extras.items()},
                       sel(self.objective_grad), sel(self.slack_grad), sel(self.objectives),
                       sel(self.objectives_grad))

    @staticmethod
    def concat(parts: Sequence["Outcome"]) -> "Outcome":
        """Concatenate outcomes of several batches (same problem)."""
        if not parts:
            raise ValueError("nothing to concatenate")
        cat = lambda xs: None if any(x is None for x in xs) else torch.cat(xs)  # noqa: E731
        msgs: tuple[str, ...] = ()
        if any(p.messages for p in parts):
            msgs = tuple(p.message(i) for p in parts for i in range(p.n))
        keys = parts[0].extras.keys()
        return Outcome(torch.cat([p.objective for p in parts]), torch.cat([p.slacks for p in parts]),
                       torch.cat([p.failed for p in parts]), msgs, cat([p.penalized for p in parts]),
                       {k: torch.cat([p.extras[k] for p in parts]) for k in keys},
                       cat([p.objective_grad for p in parts]), cat([p.slack_grad for p in parts]),
                       cat([p.objectives for p in parts]), cat([p.objectives_grad for p in parts]))

    @staticmethod
    def failure(n: int, m: int, message: str, k: int = 1) -> "Outcome":
        """``n`` failed points (NaN outcomes) with one message (``k`` objectives)."""
        nan = torch.full((n,), float("nan"), dtype=torch.float64)
        return Outcome(nan, torch.full((n, m), float("nan"), dtype=torch.float64),
                       torch.ones(n, dtype=torch.bool), (message,) * n,
                       objectives=torch.full((n, k), float("nan"), dtype=torch.float64) if k > 1 else None)


@dataclass(frozen=True)
class KnownConstraint:
    """A constraint whose slack is a cheap, closed-form, differentiable function of the
    unit-cube point; optimisers may use it directly instead of modelling it.

    index: which of the problem's constraints it is; fn: ``... x d`` -> ``...`` slack.
    """

    index: int
    fn: Callable[[Tensor], Tensor]


@dataclass(frozen=True)
class KnownObjective:
    """An objective that is a cheap, closed-form, differentiable function of the unit-cube
    point (the hover wing's tip radius, its frequency); multi-objective optimisers use it
    directly instead of modelling it.

    index: which of the problem's objectives it is; fn: ``... x d`` -> ``...`` value (the
    objective's units).
    """

    index: int
    fn: Callable[[Tensor], Tensor]


class Problem(ABC):
    """A box-bounded problem. Subclasses define ``dim``, ``constraint_names``,
    ``variable_names`` and ``_evaluate`` on unit-cube points.

    A multi-objective problem names its ``k >= 2`` objectives in ``objective_names`` (all
    minimised) and returns them as ``Outcome.objectives``; ``hypervolume_reference`` is the
    point (``k`` values) that bounds the hypervolume its fronts are measured by."""

    name: str = "problem"
    dim: int
    constraint_names: tuple[str, ...] = ()
    variable_names: tuple[str, ...] = ()
    objective_names: tuple[str, ...] = ("objective",)
    #: ``k`` values, each worse than any objective value of interest (multi-objective problems)
    hypervolume_reference: tuple[float, ...] | None = None
    #: the largest hypervolume (w.r.t. ``hypervolume_reference``) a feasible front reaches, where known
    max_hypervolume: float | None = None
    #: one line per extra output name (``Outcome.extras``), for the record schema
    column_descriptions: Mapping[str, str] = {}

    @property
    def n_constraints(self) -> int:
        return len(self.constraint_names)

    @property
    def n_objectives(self) -> int:
        return len(self.objective_names)

    @property
    def known_constraints(self) -> tuple[KnownConstraint, ...]:
        """Constraints with a closed-form slack (default: none)."""
        return ()

    @property
    def known_objectives(self) -> tuple[KnownObjective, ...]:
        """Objectives with a closed-form value (default: none)."""
        return ()

    @property
    def variable_steps(self) -> Mapping[int, float]:
        """The declared step variables: ``{variable index: step}``, the variable taking only the
        values ``lower + k step`` of its box (raw units; an integer variable: step 1 from an
        integer lower bound), as Ax's integer parameters and Optuna's ``step`` declare them.
        ``evaluate`` rounds such a variable onto its grid; optimisers that read the declaration
        (bo) propose grid points only. Default: none."""
        return {}

    @property
    def raw_bounds(self) -> Tensor:
        """``2 x d`` box in the problem's own (display) units; the unit cube maps affinely onto
        it. Optimisers that work in raw units (the paper's CAND) use it; default the unit cube."""
        return torch.stack([torch.zeros(self.dim, dtype=torch.float64), torch.ones(self.dim, dtype=torch.float64)])

    def evaluate(self, u: Tensor, with_gradients: bool = False) -> Outcome:
        """Evaluate ``n x d`` unit-cube points. Never raises for a bad point: failures come
        back as rows with ``failed`` set and a message."""
        u = torch.as_tensor(u, dtype=torch.float64)
        if u.ndim != 2 or u.shape[-1] != self.dim:
            raise ValueError(f"{self.name}: points must have shape (n, {self.dim}), got {tuple(u.shape)}")
        if not torch.isfinite(u).all():
            raise ValueError(f"{self.name}: points must be finite")
        outcome = self._evaluate(u, with_gradients)
        if outcome.n_objectives != self.n_objectives:
            raise EvaluationError(f"{self.name}: declares {self.n_objectives} objective(s) "
                                  f"({', '.join(self.objective_names)}) but returned {outcome.n_objectives}")
        return outcome

    @abstractmethod
    def _evaluate(self, u: Tensor, with_gradients: bool) -> Outcome:
        """Evaluate validated ``n x d`` float64 unit-cube points."""

    def design_columns(self, u: Tensor) -> dict[str, np.ndarray]:
        """Columns that describe the points for records (default: ``x0..`` in the box)."""
        arr = u.detach().cpu().double().numpy()
        names = self.variable_names or tuple(f"x{j}" for j in range(self.dim))
        return {n: arr[:, j] for j, n in enumerate(names)}

    def describe(self) -> dict:
        """JSON-serialisable description for run metadata."""
        out = {"name": self.name, "dim": self.dim, "constraints": list(self.constraint_names)}
        if self.n_objectives > 1:
            out["objectives"] = list(self.objective_names)
        return out


class FunctionProblem(Problem):
    """Wrap a plain function ``f(x) -> (objective n, slacks n x m)`` on box coordinates
    (with ``objective_names`` of ``k >= 2`` objectives: ``(objectives n x k, slacks n x m)``).

    Args:
        fn: maps ``n x d`` float64 points in the box to ``(objective, slacks)``; may raise,
            which marks the whole batch failed with the error's message.
        lower: the box's lower bounds (``d`` values).
        upper: the box's upper bounds (``d`` values).
        constraint_names: one name per slack column (none for an unconstrained problem).
        variable_names: optional names of the ``d`` variables (record columns).
        objective_names: the names of ``k >= 2`` objectives (all minimised) for a
            multi-objective problem; default one objective.
        hypervolume_reference: ``k`` values bounding the hypervolume (multi-objective only).

    Gradients: asked for ``with_gradients=True`` (by gradient-aware optimisers such as
    ``bo-grad`` and ``reference``), they are taken by autograd through ``fn`` with respect to
    the unit cube, row by row (``fn`` must treat rows independently, as a vectorised function
    does); a function that is not differentiable in torch gives NaN gradients, on which the
    gradient polish stops.
    """

    def __init__(self, fn: Callable[[Tensor], tuple[Tensor, Tensor]], lower: Sequence[float],
                 upper: Sequence[float], constraint_names: Sequence[str] = (),
                 variable_names: Sequence[str] = (), name: str = "function",
                 objective_names: Sequence[str] = ("objective",),
                 hypervolume_reference: Sequence[float] | None = None) -> None:
        self.fn = fn
        self.objective_names = tuple(objective_names)
        if not self.objective_names or len(set(self.objective_names)) != len(self.objective_names):
            raise ValueError(f"objective_names must be distinct and not empty, got {list(objective_names)}")
        if hypervolume_reference is not None:
            if len(hypervolume_reference) != self.n_objectives:
                raise ValueError(f"hypervolume_reference needs {self.n_objectives} values, "
                                 f"got {len(hypervolume_reference)}")
            self.hypervolume_reference = tuple(float(v) for v in hypervolume_reference)
        self.lower = torch.as_tensor(lower, dtype=torch.float64)
        self.upper = torch.as_tensor(upper, dtype=torch.float64)
        if self.lower.shape != self.upper.shape or self.lower.ndim != 1:
            raise ValueError("lower and upper must be 1-D sequences of the same length")
        if not (self.upper > self.lower).all():
            raise ValueError("need lower < upper in every dimension")
        self.dim = self.lower.shape[0]
        self.constraint_names = tuple(constraint_names)
        self.variable_names = tuple(variable_names) or tuple(f"x{j}" for j in range(self.dim))
        if len(self.variable_names) != self.dim:
            raise ValueError(f"need {self.dim} variable names, got {len(self.variable_names)}")
        self.name = name

    @property
    def raw_bounds(self) -> Tensor:
        return torch.stack([self.lower, self.upper])

    def to_box(self, u: Tensor) -> Tensor:
        return self.lower + (self.upper - self.lower) * u

    def design_columns(self, u: Tensor) -> dict[str, np.ndarray]:
        arr = self.to_box(u.detach().double()).numpy()
        return {n: arr[:, j] for j, n in enumerate(self.variable_names)}

    def _evaluate(self, u: Tensor, with_gradients: bool) -> Outcome:
        n, m, k = u.shape[0], self.n_constraints, self.n_objectives
        u = u.detach().clone().requires_grad_(True) if with_gradients else u
        try:
            with torch.set_grad_enabled(with_gradients):
                obj, slacks = self.fn(self.to_box(u))
        except Exception as exc:  # the function's own failure: record it, keep the run alive
            return Outcome.failure(n, m, f"{type(exc).__name__}: {exc}", k)
        obj, slacks = self._shaped(obj, slacks, n, m, k)  # obj: n x k
        grads = self._gradients(u, obj, slacks) if with_gradients else (None, None)
        obj, slacks = obj.detach(), slacks.detach()
        bad_obj, bad_slacks = ~torch.isfinite(obj), ~torch.isfinite(slacks)
        failed = bad_obj.any(-1) | bad_slacks.any(-1)
        names = self.objective_names
        msgs = []
        for i in range(n):
            what = [f"{names[j] if k > 1 else 'objective'} = {float(obj[i, j])}" for j in range(k) if bad_obj[i, j]] + [
                f"slack {self.constraint_names[j]!r} = {float(slacks[i, j])}" for j in range(m) if bad_slacks[i, j]]
            msgs.append(f"non-finite output ({', '.join(what)})" if what else "")
        # a failed row carries NaN outcomes (Outcome's contract), whatever the function returned
        obj = torch.where(failed.unsqueeze(-1), torch.full_like(obj, float("nan")), obj)
        slacks = torch.where(failed.unsqueeze(-1), torch.full_like(slacks, float("nan")), slacks)
        obj_grad = None if grads[0] is None else grads[0][:, 0]
        return Outcome(obj[:, 0], slacks, failed, tuple(msgs), objective_grad=obj_grad, slack_grad=grads[1],
                       objectives=obj if k > 1 else None, objectives_grad=grads[0] if k > 1 else None)

    def _gradients(self, u: Tensor, obj: Tensor, slacks: Tensor) -> tuple[Tensor, Tensor]:
        """(``n x k x d``, ``n x m x d``) autograd gradients of the objectives and slacks w.r.t.
        the unit cube (NaN where ``fn`` is not differentiable in torch)."""
        n, k, m, d = u.shape[0], obj.shape[-1], slacks.shape[-1], u.shape[-1]
        outs = [obj[:, j] for j in range(k)] + [slacks[:, j] for j in range(m)]
        grads = []
        for i, out in enumerate(outs):
            if out.requires_grad:
                (g,) = torch.autograd.grad(out.sum(), u, retain_graph=i < len(outs) - 1, allow_unused=True)
            else:
                g = None
            grads.append(torch.full((n, d), float("nan"), dtype=torch.float64) if g is None else g.detach())
        return (torch.stack(grads[:k], 1),
                torch.stack(grads[k:], 1) if m else torch.empty(n, 0, d, dtype=torch.float64))

    def _shaped(self, obj, slacks, n: int, m: int, k: int = 1) -> tuple[Tensor, Tensor]:
        """The function's outputs as ``n x k`` and ``n x m`` float64 tensors; ``EvaluationError``
        naming the expected shapes otherwise (one objective: ``n`` or ``n x 1``; slacks ``n x m``,
        or ``n`` when m = 1)."""
        what = "objective" if k == 1 else "objectives"
        try:
            obj = torch.as_tensor(obj, dtype=torch.float64)
            slacks = torch.as_tensor(slacks, dtype=torch.float64)
        except (TypeError, ValueError, RuntimeError) as exc:
            raise EvaluationError(f"{self.name}: the function must return ({what}, slacks) as numbers or tensors "
                                  f"({type(exc).__name__}: {exc})") from None
        ok_obj = tuple(obj.shape) in (((n,), (n, 1)) if k == 1 else ((n, k),))
        ok_slacks = tuple(slacks.shape) == (n, m) or (m == 1 and tuple(slacks.shape) == (n,)) or (
            m == 0 and slacks.numel() == 0)
        if not (ok_obj and ok_slacks):
            want = f"({n},)" if k == 1 else f"({n}, {k})"
            raise EvaluationError(
                f"{self.name}: for {n} point(s) the function must return {'an objective' if k == 1 else 'objectives'}"
                f" of shape {want} and slacks of shape ({n}, {m}); it returned shapes {tuple(obj.shape)} and "
                f"{tuple(slacks.shape)}")
        return obj.reshape(n, k), slacks.reshape(n, m)
