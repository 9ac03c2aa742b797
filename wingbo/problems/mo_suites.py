"""The multi-objective suite: five of BoTorch's constrained (or box-only) multi-objective test problems.

Every problem is a ``Problem`` with ``k >= 2`` objectives, all minimised (unit cube in; objectives
and slacks out, slack >= 0 feasible), with autograd gradients on request. ``hypervolume_reference``
is BoTorch's reference point. ``max_hypervolume`` is the largest known hypervolume w.r.t. it: the
larger of BoTorch's ``_max_hv`` (where it states one) and the hypervolume of the feasible front
this project computed (``wingbo/data/front_<name>.json``, written by
``experiments/find_mo_fronts.py``). A feasible front's hypervolume is a lower bound of the
maximum; on ``constrained-branin-currin`` the computed front's (609.12) exceeds BoTorch's
``_max_hv`` (608.40), so the benchmark measures against 609.12.

===============================  ===  ===========  ==========  =====================================
name                             dim  objectives   constraints  BoTorch class (bounds: its own)
===============================  ===  ===========  ==========  =====================================
``constrained-branin-currin``    2    2            1            ``ConstrainedBraninCurrin``
``disc-brake``                   4    2            4            ``DiscBrake``
``welded-beam-mo``               4    2            4            ``WeldedBeam`` (multi-objective)
``osy``                          6    2            6            ``OSY``
``vehicle-safety``               5    3            0            ``VehicleSafety``
===============================  ===  ===========  ==========  =====================================

BoTorch's conventions, checked against its source (``botorch.test_functions.multi_objective``):

* The objectives are defined for **minimisation** with ``negate=False`` (its docstrings: "this
  implementation assumes minimization, so please choose negate=True" for a maximising loop).
  ``_ref_point`` is stated in those (minimised) units: ``MultiObjectiveTestProblem.__init__``
  negates it into the ``ref_point`` buffer only when ``negate=True``. So our
  ``hypervolume_reference`` is ``_ref_point`` as it stands; ``_max_hv`` is the same for the
  minimised and the negated problem (negating the front and the reference point together
  preserves the dominated volume).
* The slacks of ``ConstrainedBraninCurrin``, ``DiscBrake`` and ``OSY`` are ">= 0 feasible"
  (``ConstrainedBaseTestProblem``), ours. ``WeldedBeam``'s are pymoo's ``G <= 0 feasible``
  (``g1 = (tau - tau_max) / tau_max``, ..., ``g4 = (P - P_c) / P``; BoTorch copies pymoo's
  implementation without changing the sign), so ``BoTorchMOProblem`` negates them: its
  ``slack_sign = -1``, the one place that says so.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import torch
from botorch.test_functions import multi_objective as botorch_mo
from torch import Tensor

from wingbo._util.data import DATA_DIR
from wingbo.problems.base import Outcome, Problem
from wingbo.problems.suites import BoTorchProblem, SuiteProblem

__all__ = ["BoTorchMOProblem", "MO_SUITE", "StoredFront", "stored_front", "front_path", "build_mo_problem"]


class BoTorchMOProblem(BoTorchProblem):
    """A BoTorch multi-objective test problem (``MultiObjectiveTestProblem``, constrained or not)
    as a ``Problem`` of ``k`` minimised objectives.

    Args:
        function: the BoTorch problem, double precision, no noise, ``negate=False`` (minimised);
            its ``bounds`` (``2 x d``) are the box.
        name: the problem's name.
        objective_names: ``k`` names (record columns ``objective_<name>``).
        variable_names, constraint_names: as ``BoTorchProblem``.
        slack_sign: +1 where BoTorch's ``evaluate_slack_true`` is ">= 0 feasible" (its
            convention), -1 where it is "<= 0 feasible" (``WeldedBeam``, pymoo's sign).
        max_hypervolume: the largest hypervolume w.r.t. BoTorch's reference point, or None.

    ``max_hypervolume_source`` says where ``max_hypervolume`` comes from (BoTorch's ``_max_hv`` or
    the command that computed the stored front); the benchmark report prints it.

    ``evaluate(u)``: ``Outcome.objectives`` is ``function.evaluate_true(x)`` (``n x k``), the
    slacks ``slack_sign * function.evaluate_slack_true(x)`` (``n x m``); with
    ``with_gradients=True`` their autograd gradients w.r.t. ``u`` (``n x k x d``, ``n x m x d``).
    """

    def __init__(self, function: Any, name: str, objective_names: Sequence[str], variable_names: Sequence[str] = (),
                 constraint_names: Sequence[str] = (), slack_sign: float = 1.0,
                 max_hypervolume: float | None = None) -> None:
        super().__init__(function, name, variable_names, constraint_names)
        self.objective_names = tuple(objective_names)
        if len(self.objective_names) != int(function.num_objectives):
            raise ValueError(f"{name}: need {function.num_objectives} objective names")
        if slack_sign not in (1.0, -1.0):
            raise ValueError(f"slack_sign must be 1 or -1, got {slack_sign}")
        self.slack_sign = float(slack_sign)
        self.hypervolume_reference = tuple(float(v) for v in function._ref_point)
        self.max_hypervolume = None if max_hypervolume is None else float(max_hypervolume)
        self.max_hypervolume_source = "" if max_hypervolume is None else "given"

    def _slacks(self, x: Tensor) -> Tensor:
        """``n x m`` slacks, >= 0 feasible (``slack_sign`` converts BoTorch's sign where it differs)."""
        if not self.constraint_names:
            return x.new_zeros(x.shape[0], 0)
        return self.slack_sign * self.function.evaluate_slack_true(x)

    def _evaluate(self, u: Tensor, with_gradients: bool) -> Outcome:
        n, m, k, d = u.shape[0], self.n_constraints, self.n_objectives, self.dim
        u_in = u.detach().clone().requires_grad_(with_gradients)
        try:
            with torch.set_grad_enabled(with_gradients):
                x = self.to_box(u_in)
                obj = self.function.evaluate_true(x).reshape(n, k)
                slacks = self._slacks(x).reshape(n, m)
        except (RuntimeError, ValueError) as exc:
            return Outcome.failure(n, m, f"{type(exc).__name__}: {exc}", k)
        og = sg = None
        if with_gradients:
            outs = [obj[:, j] for j in range(k)] + [slacks[:, j] for j in range(m)]
            grads = [torch.autograd.grad(o.sum(), u_in, retain_graph=i < len(outs) - 1, allow_unused=True)[0]
                     for i, o in enumerate(outs)]
            grads = [torch.zeros_like(u) if g is None else g.detach() for g in grads]
            og = torch.stack(grads[:k], 1)
            sg = torch.stack(grads[k:], 1) if m else torch.zeros(n, 0, d, dtype=torch.float64)
        obj, slacks = obj.detach().double(), slacks.detach().double()
        bad = ~torch.isfinite(obj).all(-1) | ~torch.isfinite(slacks).all(-1)
        msgs = tuple("non-finite output" if b else "" for b in bad.tolist())
        obj = torch.where(bad.unsqueeze(-1), torch.full_like(obj, math.nan), obj)
        slacks = torch.where(bad.unsqueeze(-1), torch.full_like(slacks, math.nan), slacks)
        if og is not None:
            og = torch.where(bad.reshape(n, 1, 1), torch.full_like(og, math.nan), og)
            sg = torch.where(bad.reshape(n, 1, 1), torch.full_like(sg, math.nan), sg)
        return Outcome(obj[:, 0], slacks, bad, msgs, objective_grad=None if og is None else og[:, 0],
                       slack_grad=sg, objectives=obj, objectives_grad=og)

    def describe(self) -> dict:
        return {**super().describe(), "objectives": list(self.objective_names),
                "hypervolume_reference": list(self.hypervolume_reference), "max_hypervolume": self.max_hypervolume}


# ---------------------------------------------------------------------------------------- stored fronts
@dataclass(frozen=True)
class StoredFront:
    """A front this project computed for a suite problem (``wingbo/data/front_<name>.json``).

    reference_point: ``k`` values (BoTorch's); hypervolume: the whole computed front's, w.r.t.
    it; front: ``p x k`` objective values (minimised) of up to a few hundred of its points, spread
    along the first objective; designs_u: their ``p x d`` unit-cube designs; stored_hypervolume:
    the hypervolume of those ``p`` points (a little below ``hypervolume``); botorch_max_hv:
    BoTorch's ``_max_hv`` (None where it states none); command: what recomputes the file."""

    name: str
    reference_point: tuple[float, ...]
    hypervolume: float
    stored_hypervolume: float
    front: tuple[tuple[float, ...], ...]
    designs_u: tuple[tuple[float, ...], ...]
    botorch_max_hv: float | None
    command: str


def front_path(name: str):
    """The stored-front file of MO suite problem ``name`` (it may not exist)."""
    return DATA_DIR / f"front_{name}.json"


def stored_front(name: str) -> StoredFront | None:
    """The stored front of ``name`` (None if its file is missing)."""
    path = front_path(name)
    if not path.is_file():
        return None
    doc = json.loads(path.read_text())
    return StoredFront(name, tuple(doc["reference_point"]), float(doc["hypervolume"]),
                       float(doc["stored_hypervolume"]), tuple(tuple(r) for r in doc["front"]),
                       tuple(tuple(r) for r in doc["designs_u"]),
                       doc.get("botorch_max_hv"), doc["command"])


def _max_hv(name: str, function: Any) -> tuple[float | None, str]:
    """The largest known hypervolume: BoTorch's ``_max_hv`` or the stored front's, whichever is
    larger (a feasible front's hypervolume is a lower bound of the maximum, so a stored front above
    BoTorch's value shows that value to be short of it); None where neither exists. With where
    it comes from."""
    known = []
    if getattr(function, "_max_hv", None) is not None:
        known.append((float(function._max_hv), f"BoTorch's {type(function).__name__}._max_hv"))
    front = stored_front(name)
    if front is not None:
        known.append((front.hypervolume, front.command))
    if not known:
        return None, f"no stored front ({front_path(name).name})"
    return max(known)


# ---------------------------------------------------------------------------------------- the suite
_SPECS: dict[str, tuple[str, tuple[str, ...], tuple[str, ...], tuple[str, ...], float]] = {
    # name: (BoTorch class, objectives, variables, constraints, slack sign)
    "constrained-branin-currin": ("ConstrainedBraninCurrin", ("branin", "currin"), ("x1", "x2"), ("disc",), 1.0),
    "disc-brake": ("DiscBrake", ("mass", "stopping_time"),
                   ("inner_radius", "outer_radius", "engaging_force", "friction_surfaces"),
                   ("radius_gap", "pressure", "c3", "torque"), 1.0),
    "welded-beam-mo": ("WeldedBeam", ("cost", "deflection"), ("h", "l", "t", "b"),
                       ("shear", "bending", "h_le_b", "buckling"), -1.0),
    "osy": ("OSY", ("f1", "f2"), tuple(f"x{j + 1}" for j in range(6)), tuple(f"c{j + 1}" for j in range(6)), 1.0),
    "vehicle-safety": ("VehicleSafety", ("mass", "acceleration", "toe_board_intrusion"),
                       tuple(f"x{j + 1}" for j in range(5)), (), 1.0),
}


def build_mo_problem(name: str) -> BoTorchMOProblem:
    """The MO suite problem ``name`` (``KeyError`` for another name)."""
    cls, objectives, variables, constraints, sign = _SPECS[name]
    function = getattr(botorch_mo, cls)(negate=False)
    hv, source = _max_hv(name, function)
    problem = BoTorchMOProblem(function, name, objectives, variables, constraints, sign, hv)
    problem.max_hypervolume_source = source
    return problem


def _builder(name: str) -> Callable[[], Problem]:
    def build() -> Problem:
        return build_mo_problem(name)

    return build


_DESCRIPTIONS = {
    "constrained-branin-currin": ("Branin and Currin on [0, 1]^2 with Gelbart's disc constraint (BoTorch "
                                  "ConstrainedBraninCurrin)", "botorch.test_functions.multi_objective."
                                  "ConstrainedBraninCurrin (Gelbart et al. 2014)"),
    "disc-brake": ("disc brake design: mass and stopping time (BoTorch DiscBrake, its bounds)",
                   "botorch.test_functions.multi_objective.DiscBrake (Tanabe & Ishibuchi 2020)"),
    "welded-beam-mo": ("welded beam design: cost and deflection (BoTorch's multi-objective WeldedBeam, its bounds)",
                       "botorch.test_functions.multi_objective.WeldedBeam (pymoo's welded_beam)"),
    "osy": ("Osyczka and Kundu's OSY: 6 variables, 6 constraints (BoTorch OSY, its bounds)",
            "botorch.test_functions.multi_objective.OSY (Osyczka & Kundu 1995)"),
    "vehicle-safety": ("vehicle crash-worthiness: mass, acceleration, toe-board intrusion (BoTorch VehicleSafety)",
                       "botorch.test_functions.multi_objective.VehicleSafety (Tanabe & Ishibuchi 2020)"),
}

#: the MO suite: ``SuiteProblem`` entries (``reference`` names the stored front's file)
MO_SUITE: dict[str, SuiteProblem] = {
    name: SuiteProblem(name, len(spec[2]), len(spec[3]), _DESCRIPTIONS[name][0], _builder(name),
                       front_path(name).name, _DESCRIPTIONS[name][1])
    for name, spec in _SPECS.items()}
