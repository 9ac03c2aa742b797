"""The benchmark suite: the hover problem at three masses, five constrained test problems and three multimodal ones.

Every problem is a ``Problem`` (unit cube in, objective and slacks out, slack >= 0 feasible)
with autograd gradients on request, so ``bo-grad`` and the reference optimiser work on all of
them. ``wingbo.problems.registry.make_problem(name)`` builds one by name; each has a reference
optimum computed by this project (``wingbo/data/optimum_<name>.json``, written by
``experiments/find_suite_optima.py``; the hover problem's is ``reference_optimum.json``).

=============================  ====  ===========  ==============================================
name                           dim   constraints  what
=============================  ====  ===========  ==============================================
``hover``                      8     2            the paper's problem: Table 1 box, 30 g
``hover-10g``, ``hover-60g``   8     2            the scaling-law box (``HoverSpec(space=
                                                  "scaling-law", mass_g=...)``) at 10 g / 60 g
``pressure-vessel``            4     4            ``botorch.test_functions.PressureVessel``
``welded-beam``                4     6            ``botorch.test_functions.WeldedBeamSO``
``tension-compression-string`` 3     4            ``botorch.test_functions.TensionCompressionString``
``speed-reducer``              7     11           ``botorch.test_functions.SpeedReducer``
``ackley-10d``                 10    2            SCBO's constrained Ackley (Eriksson & Poloczek
                                                  2021): ``sum x <= 0``, ``||x||_2 <= 5``,
                                                  box ``[-5, 10]^10``
``levy-10d``                   10    2            Levy with SCBO's constraints, box ``[-5, 10]^10``
``michalewicz-5d``             5     2            Michalewicz with SCBO's constraints carried to
                                                  its box ``[0, pi]^5`` through the unit cube
``styblinski-tang-8d``         8     2            Styblinski-Tang with SCBO's constraints, box
                                                  ``[-5, 10]^8``
=============================  ====  ===========  ==============================================

The engineering problems are BoTorch's own torch functions, wrapped once (``BoTorchProblem``),
in BoTorch's bounds. BoTorch's ``evaluate_slack_true`` is already ">= 0 is feasible" (its
``ConstrainedBaseTestProblem`` convention), which is ours: ``BoTorchProblem._slacks`` is the one
place that maps BoTorch's constraints onto ours, and it does not change the sign. Two of
BoTorch's ``_optimal_value`` figures are for other variants than the functions it ships:

* ``PressureVessel`` (6059.946, Coello Coello 2002) is the optimum with the thicknesses x1, x2
  *restricted* to multiples of 0.0625; BoTorch rounds x1, x2 in the objective only (its
  constraints see the unrounded values), so a continuous x1 up to half a step above the
  rounded value is allowed, and the optimum in BoTorch's bounds is lower (see the data file).
  The objective is piecewise constant in x1, x2 (autograd gives zero there).
* ``WeldedBeamSO`` (1.728226) is for the classic buckling load ``P_c = 4.013 E sqrt(x3^2 x4^6
  / 36) / L^2 (...)``; BoTorch's ``P_c`` has ``x3 x4^3 6`` in place of ``x3 x4^3 / 6`` (36x
  larger, the buckling constraint is weaker), so its optimum is lower too.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch
from botorch.test_functions import synthetic
from botorch.test_functions.synthetic import Ackley, ConstrainedSyntheticTestFunction
from torch import Tensor

from wingbo._util.data import DATA_DIR
from wingbo.errors import ConfigError
from wingbo.problems.base import Outcome, Problem

__all__ = ["BoTorchProblem", "ConstrainedAckley", "SuiteProblem", "SUITE", "HOVER_MO", "ReferenceOptimum",
           "reference_optimum", "reference_path"]


# ---------------------------------------------------------------------------------------- BoTorch -> Problem
class BoTorchProblem(Problem):
    """A BoTorch synthetic test function (constrained or not) as a ``Problem``.

    Args:
        function: a ``botorch.test_functions.SyntheticTestFunction`` (for constraints a
            ``ConstrainedSyntheticTestFunction``), in double precision, without noise; its
            ``bounds`` (``2 x d``) are the box.
        name: the problem's name (records, tables).
        variable_names: ``d`` names for the record columns (default ``x1 .. xd``, BoTorch's).
        constraint_names: one per constraint (default ``c1 .. cm``).
        steps: the declared step variables ``{index: step}`` (raw units, from the lower bound;
            ``Problem.variable_steps``).

    ``evaluate(u)`` maps ``n x d`` unit-cube points onto the box (the step variables rounded
    onto their grids, so that the objective and the constraints see the same value), calls
    ``function.evaluate_true`` (``n``) and ``function.evaluate_slack_true`` (``n x m``); with
    ``with_gradients=True`` it adds their autograd gradients w.r.t. ``u``. Non-finite values
    mark the row failed (NaN outcomes, a message), as in ``FunctionProblem``.
    """

    def __init__(self, function: Any, name: str, variable_names: Sequence[str] = (),
                 constraint_names: Sequence[str] = (), steps: Mapping[int, float] | None = None) -> None:
        self.function = function
        self.steps = {int(j): float(v) for j, v in (steps or {}).items()}
        self.name = name
        bounds = function.bounds.detach().to(dtype=torch.float64, device="cpu")
        self.lower, self.upper = bounds[0].clone(), bounds[1].clone()
        self.dim = int(function.dim)
        m = int(getattr(function, "num_constraints", 0))
        self.constraint_names = tuple(constraint_names) or tuple(f"c{j + 1}" for j in range(m))
        self.variable_names = tuple(variable_names) or tuple(f"x{j + 1}" for j in range(self.dim))
        if len(self.constraint_names) != m or len(self.variable_names) != self.dim:
            raise ValueError(f"{name}: need {self.dim} variable names and {m} constraint names")

    @property
    def raw_bounds(self) -> Tensor:
        return torch.stack([self.lower, self.upper])

    @property
    def variable_steps(self) -> Mapping[int, float]:
        return dict(self.steps)

    def to_box(self, u: Tensor) -> Tensor:
        """``... x d`` unit-cube points -> the box (exactly within it: BoTorch checks the bounds),
        each step variable rounded to its nearest grid value in the box."""
        x = self.lower + (self.upper - self.lower) * u
        for j, step in self.steps.items():
            k = torch.round((x[..., j] - self.lower[j]) / step).clamp(0, math.floor((self.upper[j] - self.lower[j]) / step))
            x = torch.cat([x[..., :j], (self.lower[j] + k * step).unsqueeze(-1), x[..., j + 1:]], -1)
        x = torch.where(x > self.upper, self.upper, x)
        return torch.where(x < self.lower, self.lower, x)

    def _slacks(self, x: Tensor) -> Tensor:
        """``n x m`` slacks, >= 0 feasible: BoTorch's ``evaluate_slack_true`` has our sign already
        (``ConstrainedBaseTestProblem``: "positive slack corresponds to the constraint being
        feasible"); this is the one place that says so."""
        if not self.constraint_names:
            return x.new_zeros(x.shape[0], 0)
        return self.function.evaluate_slack_true(x)

    def _evaluate(self, u: Tensor, with_gradients: bool) -> Outcome:
        n, m = u.shape[0], self.n_constraints
        u_in = u.detach().clone().requires_grad_(with_gradients)
        try:
            with torch.set_grad_enabled(with_gradients):
                x = self.to_box(u_in)
                obj = self.function.evaluate_true(x)
                slacks = self._slacks(x)
        except (RuntimeError, ValueError) as exc:
            return Outcome.failure(n, m, f"{type(exc).__name__}: {exc}")
        og = sg = None
        if with_gradients:
            outs = [obj] + [slacks[:, j] for j in range(m)]
            grads = [torch.autograd.grad(o.sum(), u_in, retain_graph=j < m, allow_unused=True)[0]
                     for j, o in enumerate(outs)]
            grads = [torch.zeros_like(u) if g is None else g.detach() for g in grads]
            og = grads[0]
            sg = torch.stack(grads[1:], dim=1) if m else torch.zeros(n, 0, self.dim, dtype=torch.float64)
        obj, slacks = obj.detach().double(), slacks.detach().double().reshape(n, m)
        bad = ~torch.isfinite(obj) | ~torch.isfinite(slacks).all(-1)
        msgs = tuple("non-finite output" if b else "" for b in bad.tolist())
        obj = torch.where(bad, torch.full_like(obj, math.nan), obj)
        slacks = torch.where(bad.unsqueeze(-1), torch.full_like(slacks, math.nan), slacks)
        if og is not None:
            og = torch.where(bad.unsqueeze(-1), torch.full_like(og, math.nan), og)
            sg = torch.where(bad.reshape(n, 1, 1), torch.full_like(sg, math.nan), sg)
        return Outcome(obj, slacks, bad, msgs, objective_grad=og, slack_grad=sg)

    def design_columns(self, u: Tensor) -> dict[str, np.ndarray]:
        arr = self.to_box(u.detach().double().cpu()).numpy()
        return {c: arr[:, j] for j, c in enumerate(self.variable_names)}

    def describe(self) -> dict:
        return {"name": self.name, "dim": self.dim, "constraints": list(self.constraint_names),
                "variables": list(self.variable_names), "bounds": self.raw_bounds.tolist(),
                "botorch_function": type(self.function).__name__, **({"steps": self.steps} if self.steps else {})}


# ---------------------------------------------------------------------------------------- SCBO's Ackley
class ConstrainedAckley(Ackley, ConstrainedSyntheticTestFunction):
    """SCBO's 10-D Ackley (Eriksson & Poloczek 2021, Section 4.1) as a BoTorch test function:
    minimise Ackley on ``[-5, 10]^10`` subject to ``sum(x) <= 0`` and ``||x||_2 <= 5``.

    Slacks (BoTorch's sign, >= 0 feasible): ``-sum(x)`` and ``5 - ||x||_2``. The unconstrained
    minimiser, the origin (f = 0), is feasible with neither constraint active.
    """

    num_constraints = 2
    _check_grad_at_opt = False

    def __init__(self, dim: int = 10, noise_std: float | None = None, negate: bool = False,
                 bounds: list[tuple[float, float]] | None = None, dtype: torch.dtype = torch.double) -> None:
        Ackley.__init__(self, dim=dim, noise_std=noise_std, negate=negate,
                        bounds=bounds or [(-5.0, 10.0)] * dim, dtype=dtype)
        self.constraint_noise_std = None

    def _evaluate_slack_true(self, X: Tensor) -> Tensor:
        return torch.stack([-X.sum(-1), 5.0 - torch.linalg.norm(X, dim=-1)], dim=-1)


# ---------------------------------------------------------------------------------------- the suite
def _botorch(cls_name: str, name: str, variables: Sequence[str], constraints: Sequence[str],
            steps: Mapping[int, float] | None = None) -> Callable[[], Problem]:
    def build() -> Problem:
        return BoTorchProblem(getattr(synthetic, cls_name)(), name, variables, constraints, steps)

    return build


def _ackley() -> Problem:
    return BoTorchProblem(ConstrainedAckley(), "ackley-10d", (), ("sum", "norm"))


def _hover(**spec: Any) -> Callable[[], Problem]:
    def build() -> Problem:
        from wingbo.problems.hover import HoverProblem
        from wingbo.problems.hover_spec import HoverSpec

        return HoverProblem(HoverSpec(**spec))

    return build


@dataclass(frozen=True)
class SuiteProblem:
    """One problem of the suite: ``build()`` makes it; ``reference`` names its optimum's file in
    ``wingbo/data``; ``hover_spec`` the ``HoverSpec`` fields of a hover problem (else None)."""

    name: str
    dim: int
    n_constraints: int
    description: str
    build: Callable[[], Problem]
    reference: str
    source: str = ""
    hover_spec: Mapping[str, Any] | None = None


SUITE: dict[str, SuiteProblem] = {p.name: p for p in (
    SuiteProblem("hover", 8, 2, "hover problem, Table 1 box, 30 g, Re <= 13000 (the paper's)", _hover(),
                 "reference_optimum.json", "this project (docs/model.md)", {}),
    SuiteProblem("hover-10g", 8, 2, "hover problem, scaling-law box at 10 g (sigma 0.2), Re <= 13000",
                 _hover(space="scaling-law", mass_g=10.0), "optimum_hover-10g.json", "this project",
                 {"space": "scaling-law", "mass_g": 10.0}),
    SuiteProblem("hover-60g", 8, 2, "hover problem, scaling-law box at 60 g (sigma 0.2), Re <= 13000",
                 _hover(space="scaling-law", mass_g=60.0), "optimum_hover-60g.json", "this project",
                 {"space": "scaling-law", "mass_g": 60.0}),
    SuiteProblem("pressure-vessel", 4, 4, "pressure vessel design (BoTorch PressureVessel, its bounds; the "
                 "thicknesses Ts, Th in steps of 1/16)",
                 _botorch("PressureVessel", "pressure-vessel", ("Ts", "Th", "R", "L"),
                          ("shell_thickness", "head_thickness", "volume", "length"), {0: 0.0625, 1: 0.0625}),
                 "optimum_pressure-vessel.json", "botorch.test_functions.PressureVessel (Coello Coello 2002)"),
    SuiteProblem("welded-beam", 4, 6, "welded beam design (BoTorch WeldedBeamSO, its bounds)",
                 _botorch("WeldedBeamSO", "welded-beam", ("h", "l", "t", "b"),
                          ("shear", "bending", "h_le_b", "cost", "deflection", "buckling")),
                 "optimum_welded-beam.json", "botorch.test_functions.WeldedBeamSO (Coello Coello 2002)"),
    SuiteProblem("tension-compression-string", 3, 4,
                 "tension/compression spring design (BoTorch TensionCompressionString, its bounds)",
                 _botorch("TensionCompressionString", "tension-compression-string", ("d", "D", "N"),
                          ("deflection", "shear", "surge", "diameter")),
                 "optimum_tension-compression-string.json",
                 "botorch.test_functions.TensionCompressionString (Hedar & Fukushima 2006)"),
    SuiteProblem("speed-reducer", 7, 11, "speed reducer design (BoTorch SpeedReducer, its bounds)",
                 _botorch("SpeedReducer", "speed-reducer", (), ()), "optimum_speed-reducer.json",
                 "botorch.test_functions.SpeedReducer (Lemonge et al. 2010)"),
    SuiteProblem("ackley-10d", 10, 2, "SCBO's constrained Ackley: sum x <= 0, ||x||_2 <= 5, box [-5, 10]^10",
                 _ackley, "optimum_ackley-10d.json", "Eriksson & Poloczek 2021 (SCBO), Section 4.1"),
)}


#: the multi-objective hover problems: their reference is the stored exact front
#: (``wingbo.problems.fronts``), which gives ``max_hypervolume``, not a reference optimum
HOVER_MO: dict[str, SuiteProblem] = {p.name: p for p in (
    SuiteProblem("hover-mo", 8, 2, "hover problem, Table 1 box, 30 g, Re <= 13000; minimise P* and the tip "
                 "radius R = r0 + L", _hover(objectives=("power", "tip_radius")),
                 "front_hover_power_tip_radius.json", "this project (docs/multi_objective.md)",
                 {"objectives": ("power", "tip_radius")}),
)}


# ---------------------------------------------------------------------------------------- reference optima
@dataclass(frozen=True)
class ReferenceOptimum:
    """A problem's best known feasible objective, as this project computed it.

    value: f*; scale: what regret is divided by (``|f*|``, or the file's ``regret_scale``
    where f* = 0); u / x: the design (unit cube / box); active_constraints, active_bounds:
    the active set; command: what recomputes it; doc: the whole file.
    """

    name: str
    value: float
    scale: float
    u: tuple[float, ...]
    x: Mapping[str, float]
    active_constraints: tuple[str, ...]
    active_bounds: Mapping[str, str]
    command: str
    doc: Mapping[str, Any] = field(default_factory=dict, repr=False)

    def normalised_regret(self, best: np.ndarray | float) -> np.ndarray | float:
        """``(best - f*) / scale`` (inf where no feasible point: best = inf)."""
        return (np.asarray(best, dtype=float) - self.value) / self.scale


def reference_path(name: str):
    """The reference-optimum file of suite problem ``name`` (it may not exist yet)."""
    if name not in SUITE:
        raise ConfigError(f"unknown problem {name!r}; known: {', '.join(SUITE)}")
    return DATA_DIR / SUITE[name].reference


def reference_optimum(name: str) -> ReferenceOptimum | None:
    """The reference optimum of suite problem ``name`` (None if its file is missing)."""
    path = reference_path(name)
    if not path.is_file():
        return None
    doc = json.loads(path.read_text())
    if name == "hover":  # experiments/find_reference_optimum.py's file
        value = float(doc["p_star_ref"])
        x = doc["design"]
        return ReferenceOptimum(name, value, abs(value), tuple(doc["design_unit_cube"]), x,
                                tuple(doc["active_constraints"]), doc["active_bounds"],
                                "python experiments/find_reference_optimum.py", doc)
    value = float(doc["value"])
    scale = float(doc.get("regret_scale") or abs(value))
    return ReferenceOptimum(name, value, scale, tuple(doc["u"]), doc["x"], tuple(doc["active_constraints"]),
                            doc["active_bounds"], doc["command"], doc)


# ---------------------------------------------------------------------------------------- multimodal problems
class SCBOConstraints(ConstrainedSyntheticTestFunction):
    """SCBO's two constraints (those of ``ackley-10d``), carried to any box through the unit cube.

    With ``u = (x - lower) / (upper - lower)`` and ``z = -5 + 15 u`` (Ackley-10's box
    ``[-5, 10]`` mapped onto the unit cube, so that ``z = x`` there), the constraints are
    ``sum(z) <= 0`` and ``||z||_2 <= 5``; the slacks (>= 0 feasible) are ``-sum(z)`` and
    ``5 - ||z||_2``. In the unit cube every such problem's feasible set is the same as
    Ackley-10's: ``mean(u) <= 1/3`` and ``||u - 1/3||_2 <= 1/3`` (a half ball; it holds about
    8e-5 of the 10-D cube, 3e-4 of the 8-D one and 1e-2 of the 5-D one). A subclass names the function first in its
    bases (``class ConstrainedLevy(SCBOConstraints, Levy)``) and calls ``_init`` with its box.
    """

    num_constraints = 2
    _check_grad_at_opt = False

    def _init(self, function_cls: type, dim: int, bounds: list[tuple[float, float]], noise_std: float | None,
              negate: bool, dtype: torch.dtype) -> None:
        function_cls.__init__(self, dim=dim, noise_std=noise_std, negate=negate, bounds=bounds, dtype=dtype)
        self.constraint_noise_std = None

    def scbo_coordinates(self, X: Tensor) -> Tensor:
        """``... x d`` points in the box -> ``z = -5 + 15 (x - lower) / (upper - lower)`` (same shape)."""
        lower, upper = self.bounds[0].to(X), self.bounds[1].to(X)
        return -5.0 + 15.0 * (X - lower) / (upper - lower)

    def _evaluate_slack_true(self, X: Tensor) -> Tensor:
        z = self.scbo_coordinates(X)
        return torch.stack([-z.sum(-1), 5.0 - torch.linalg.norm(z, dim=-1)], dim=-1)


class ConstrainedLevy(SCBOConstraints, synthetic.Levy):
    """Levy on SCBO's box ``[-5, 10]^d`` (there ``z = x``: ``sum x <= 0``, ``||x||_2 <= 5``).

    Levy's ripples have period 4 in every coordinate; its minimiser ``x = 1`` (f = 0) has
    ``sum x = d > 0`` and is infeasible, so the constrained optimum lies on the ``sum``
    constraint among the ripples (``wingbo/data/optimum_levy-10d.json``).
    """

    def __init__(self, dim: int = 10, noise_std: float | None = None, negate: bool = False,
                 bounds: list[tuple[float, float]] | None = None, dtype: torch.dtype = torch.double) -> None:
        self._init(synthetic.Levy, dim, bounds or [(-5.0, 10.0)] * dim, noise_std, negate, dtype)


class ConstrainedMichalewicz(SCBOConstraints, synthetic.Michalewicz):
    """Michalewicz (m = 10) on its own box ``[0, pi]^d``; SCBO's constraints through the unit
    cube read ``mean(x) <= pi / 3`` and ``||x - pi/3||_2 <= pi / 3``.

    The function is defined on ``[0, pi]`` only (``sin x`` changes sign outside), so its box is
    kept and the constraints are carried over. Its unconstrained minimiser (f = -4.687658 for
    d = 5) has ``mean(x) > pi / 3`` and is infeasible; the feasible half ball holds several of
    the narrow valleys ``i x_i^2 / pi = pi / 2 + k pi``.
    """

    def __init__(self, dim: int = 5, noise_std: float | None = None, negate: bool = False,
                 bounds: list[tuple[float, float]] | None = None, dtype: torch.dtype = torch.double) -> None:
        self._init(synthetic.Michalewicz, dim, bounds or [(0.0, math.pi)] * dim, noise_std, negate, dtype)


class ConstrainedStyblinskiTang(SCBOConstraints, synthetic.StyblinskiTang):
    """Styblinski–Tang on SCBO's box ``[-5, 10]^d`` (``z = x``: ``sum x <= 0``, ``||x||_2 <= 5``).

    Each coordinate has two wells, at -2.904 (-39.17) and 2.747 (-25.03); on SCBO's box both lie
    inside the feasible ball (on the usual ``[-5, 5]^d`` carried through the unit cube the
    right-hand wells would be cut off, and the problem would be nearly unimodal). The
    unconstrained minimiser ``x = -2.903534`` (f = -39.166166 d) has ``||x||_2 = 8.21 > 5`` for
    d = 8 and is infeasible: the ``norm`` constraint decides how many coordinates can sit deep.
    """

    def __init__(self, dim: int = 8, noise_std: float | None = None, negate: bool = False,
                 bounds: list[tuple[float, float]] | None = None, dtype: torch.dtype = torch.double) -> None:
        self._init(synthetic.StyblinskiTang, dim, bounds or [(-5.0, 10.0)] * dim, noise_std, negate, dtype)


def _scbo(cls: type, name: str) -> Callable[[], Problem]:
    def build() -> Problem:
        return BoTorchProblem(cls(), name, (), ("sum", "norm"))

    return build


#: the multimodal problems with SCBO's constraints: the suite's confirmation split (docs/benchmark.md)
MULTIMODAL = ("levy-10d", "michalewicz-5d", "styblinski-tang-8d")
SUITE.update({p.name: p for p in (
    SuiteProblem("levy-10d", 10, 2, "Levy with SCBO's constraints: sum x <= 0, ||x||_2 <= 5, box [-5, 10]^10",
                 _scbo(ConstrainedLevy, "levy-10d"), "optimum_levy-10d.json",
                 "botorch.test_functions.Levy; constraints of Eriksson & Poloczek 2021 (SCBO)"),
    SuiteProblem("michalewicz-5d", 5, 2, "Michalewicz (m = 10) with SCBO's constraints through the unit cube: "
                 "mean x <= pi/3, ||x - pi/3||_2 <= pi/3, box [0, pi]^5",
                 _scbo(ConstrainedMichalewicz, "michalewicz-5d"), "optimum_michalewicz-5d.json",
                 "botorch.test_functions.Michalewicz; constraints of Eriksson & Poloczek 2021 (SCBO)"),
    SuiteProblem("styblinski-tang-8d", 8, 2,
                 "Styblinski-Tang with SCBO's constraints: sum x <= 0, ||x||_2 <= 5, box [-5, 10]^8",
                 _scbo(ConstrainedStyblinskiTang, "styblinski-tang-8d"), "optimum_styblinski-tang-8d.json",
                 "botorch.test_functions.StyblinskiTang; constraints of Eriksson & Poloczek 2021 (SCBO)"),
)})

__all__ += ["SCBOConstraints", "ConstrainedLevy", "ConstrainedMichalewicz", "ConstrainedStyblinskiTang", "MULTIMODAL"]
