"""The hover design problem (docs/model.md §7, P34-P39, P43, P50-P52).

    minimise    P* = P_m / m          [W/g]: one wing's mean mechanical power over body mass in g
    subject to  2 F_zeta >= m g       (P43)  -> slack_lift = 2 F / (m g) - 1 >= 0
                Re <= Re_max = 13000   (P39)  -> slack_re   = 1 - Re / Re_max >= 0
                chi in the box (Table 1 by default)

and the paper's exterior-penalty objective (P51), with r = s = 1000:

    F(chi) = P* + r min(2F/(mg) - 1, 0)^2 + s min(Re_max/Re - 1, 0)^2.

(The Re term's "-1" is a reconstruction, docs/model.md A12; its normalisation differs from the
slack's, 1 - Re/Re_max, but the sign and the feasible set are the same.)

``HoverProblem`` is one instance of the generic ``Problem`` protocol; optimisers see only
unit-cube points, objective values and slacks.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor

from wingbo.physics import Resolution, UBETEvaluator, UBETResult
from wingbo.physics.aero import reynolds_number
from wingbo.physics.geometry import Planform
from wingbo._util.devices import dtype_of, resolve_device
from wingbo.errors import ConfigError, DesignError
from wingbo.problems.base import KnownConstraint, KnownObjective, Outcome, Problem
from wingbo.problems.fronts import reference_front
from wingbo.problems.hover_spec import OBJECTIVES, HoverSpec
from wingbo.space import TABLE1_SPACE, ParameterSpace

__all__ = ["HoverProblem", "HoverResult", "OUTPUT_COLUMNS"]


@dataclass(frozen=True)
class HoverResult:
    """Problem quantities per design (shape ``...``) plus the full ``UBETResult``.

    p_star: objective P* [W/g]; slack_lift, slack_re: dimensionless margins (>= 0
    feasible); feasible: bool; penalized: the paper's F (P51) [W/g].
    """

    p_star: Tensor
    slack_lift: Tensor
    slack_re: Tensor
    feasible: Tensor
    penalized: Tensor
    ubet: UBETResult


OUTPUT_COLUMNS: dict[str, str] = {
    # column: description (units in the name); the one vocabulary of CLI tables and records
    "lift_g": "mean vertical force of one wing [gram-force]",
    "lift_total_g": "mean vertical force of both wings [gram-force]",
    "weight_g": "vehicle weight [gram-force] (= body mass in g)",
    "lift_translational_g": "translational part of lift_g",
    "lift_rotational_g": "rotational part of lift_g (zero mean by symmetry)",
    "lift_added_mass_g": "added-mass part of lift_g",
    "lift_inertial_g": "wing-inertia part of lift_g (zero mean)",
    "power_w": "mean mechanical power of one wing, P_m = aero + inertial [W] (P49)",
    "power_aero_w": "aerodynamic positive-part power of one wing [W] (P46)",
    "power_inertial_w": "inertial positive-part power of one wing [W] (P47)",
    "power_flap_trans_w": "(1/T) int max(P_f,T, 0) dt [W]",
    "power_flap_rot_w": "(1/T) int max(P_f,R, 0) dt [W]",
    "power_flap_added_w": "(1/T) int max(P_f,A, 0) dt [W]",
    "power_flap_inertial_w": "(1/T) int max(P_f,I, 0) dt [W]",
    "power_pitch_trans_w": "(1/T) int max(P_r,T, 0) dt [W]",
    "power_pitch_rot_w": "(1/T) int max(P_r,R, 0) dt [W]",
    "power_pitch_added_w": "(1/T) int max(P_r,A, 0) dt [W]",
    "power_pitch_inertial_w": "(1/T) int max(P_r,I, 0) dt [W]",
    "reynolds": "Reynolds number rho U_ref c_bar / mu (P10)",
    "aspect_ratio": "AR = L / c_bar",
    "area_mm2": "wing area S [mm^2]",
    "r2_mm": "radius of the second moment of area R2 [mm]",
    "mean_chord_mm": "mean chord c_bar [mm]",
    "wing_mass_g": "mass of one wing [g]",
    "p_star_w_per_g": "objective P* = power_w / body mass [W/g]",
    "slack_lift": "2 F / (m g) - 1 (>= 0: the two wings lift the body)",
    "slack_re": "1 - Re / Re_max (>= 0: Re within the limit)",
    "penalized_objective": "the paper's exterior-penalty objective F (P51) [W/g]",
    "feasible": "both slacks >= 0",
    "converged": "every inflow solve met its tolerance",
    "nonconverged_points": "number of inflow points that missed the tolerance",
}


#: descriptions of the objective columns that are not output columns
_OBJECTIVE_COLUMNS = {"tip_radius_mm": "tip radius R = r0 + L [mm]", "f_hz": "flapping frequency f [Hz]"}


class HoverProblem(Problem):
    """The paper's hover problem, built from a ``HoverSpec`` (Table 1 box, 30 g by default).

        HoverProblem()                                  # the paper's problem
        HoverProblem(HoverSpec(mass_g=20, space="scaling-law"))
        HoverProblem(mass_g=20, space="scaling-law")    # the same: HoverSpec fields as keywords

    Args:
        spec: the settings (``HoverSpec``; default ``HoverSpec()``).
        **fields_: ``HoverSpec`` fields that replace the spec's. For Python callers three of
            them also take the objects they describe: ``space`` a ``ParameterSpace`` (kept as
            the box; stored in the spec as bounds over Table 1, or as the scaling-law box it
            equals), ``resolution`` a ``Resolution`` (its scheme and node counts), ``dtype`` a
            ``torch.dtype``, ``device`` a ``torch.device``.

    Attributes: ``spec``, ``space`` (the box), ``mass_g``, ``re_max``, ``penalty_lift``,
    ``penalty_re``, ``constants``, ``evaluator`` (a ``UBETEvaluator``), ``device``, ``dtype``
    (results always come back as float64 on the CPU); with several objectives,
    ``hypervolume_reference`` and ``max_hypervolume`` of the stored exact front of the spec
    (``wingbo.problems.fronts``; None where none is stored).
    """

    name = "hover"
    constraint_names = ("lift", "reynolds")
    column_descriptions = {**OUTPUT_COLUMNS, **_OBJECTIVE_COLUMNS}

    def __init__(self, spec: HoverSpec | None = None, **fields_: Any) -> None:
        spec = spec if spec is not None else HoverSpec()
        if not isinstance(spec, HoverSpec):
            raise TypeError(f"spec must be a HoverSpec, got {type(spec).__name__}")
        space_obj = fields_.get("space")
        if fields_:
            spec = replace(spec, **_spec_fields(spec, fields_))
        self.spec = spec
        self.space = space_obj if isinstance(space_obj, ParameterSpace) else spec.parameter_space()
        # the flat wing ties theta_tip to theta_root: the optimiser's coordinates leave theta_tip out
        self._tied = (self.space.columns.index("theta_tip_deg"), self.space.columns.index("theta_root_deg")) \
            if spec.flat_wing else None
        if self._tied is not None:
            tip, root = (self.space.parameters[i] for i in self._tied)
            if (tip.lower, tip.upper) != (root.lower, root.upper):
                raise ConfigError("flat_wing needs the same bounds for theta_root and theta_tip, got "
                                  f"[{root.lower:g}, {root.upper:g}] and [{tip.lower:g}, {tip.upper:g}] deg")
        self.variable_names = tuple(c for i, c in enumerate(self.space.columns)
                                    if self._tied is None or i != self._tied[0])
        self.dim = len(self.variable_names)
        self.mass_g, self.re_max = spec.mass_g, spec.re_max
        self.penalty_lift, self.penalty_re = spec.penalty_lift, spec.penalty_re
        self.constants = spec.constants
        self.evaluator = UBETEvaluator(spec.resolution(), self.constants, self.space, compile=spec.compile)
        self.device = resolve_device(spec.device)
        self.dtype = dtype_of(spec.dtype)
        # objective_names: the record columns of spec.objectives (P* first when it is one of them)
        self.objective_names = tuple(OBJECTIVES[o] for o in spec.objectives) if len(spec.objectives) > 1 \
            else ("objective",)
        # the stored exact front of these objectives, where the spec is the one it was computed for
        front = reference_front(spec)
        self.hypervolume_reference = None if front is None else front.reference_point
        self.max_hypervolume = None if front is None else front.hypervolume

    # ------------------------------------------------------------------ physics -> problem
    @property
    def weight(self) -> float:
        """m g [N]."""
        return self.mass_g * 1e-3 * self.constants.gravity

    def from_result(self, ubet: UBETResult) -> HoverResult:
        """Objective, slacks, feasibility and penalty from an evaluator result."""
        p_star = ubet.power / self.mass_g
        slack_lift = 2.0 * ubet.lift / self.weight - 1.0
        slack_re = 1.0 - ubet.reynolds / self.re_max
        # P51; the Re term is nonzero only when Re > Re_max (clamped so the unused branch stays finite)
        re_term = torch.where(ubet.reynolds > self.re_max,
                              self.re_max / torch.clamp(ubet.reynolds, min=self.re_max) - 1.0,
                              torch.zeros_like(ubet.reynolds))
        penalized = (p_star + self.penalty_lift * torch.clamp(slack_lift, max=0.0) ** 2
                     + self.penalty_re * re_term ** 2)
        feasible = (slack_lift >= 0) & (slack_re >= 0)
        return HoverResult(p_star, slack_lift, slack_re, feasible, penalized, ubet)

    def evaluate_designs(self, designs: Tensor) -> HoverResult:
        """Designs ``... x 8`` in display units (any physically meaningful design)."""
        x = designs.to(device=self.device, dtype=self.dtype)
        return self.from_result(self.evaluator.evaluate(x))

    def _reynolds_si(self, si: Tensor) -> Tensor:
        """Re of SI designs ``... x 8`` (docs/model.md §4.1): rho 4 phi_m f R2 c_bar / mu."""
        plan = Planform(si[..., 0], si[..., 1], si[..., 2])
        return reynolds_number(si[..., 4], si[..., 3], plan.r2, plan.mean_chord,
                               self.constants.air_density, self.constants.viscosity)

    def full_unit(self, u: Tensor) -> Tensor:
        """The problem's unit-cube points ``... x dim`` as points ``... x 8`` of the 8-variable box:
        the identity, or for the flat wing (``spec.flat_wing``) theta_tip's coordinate inserted as a
        copy of theta_root's (the two boxes are the same). Differentiable."""
        if self._tied is None:
            return u
        tip, root = self._tied
        return torch.cat([u[..., :tip], u[..., root:root + 1], u[..., tip:]], dim=-1)

    def unit_from_full(self, u8: Tensor) -> Tensor:
        """The inverse of ``full_unit`` on points with theta_tip = theta_root: ``... x 8`` -> ``... x dim``."""
        if self._tied is None:
            return u8
        tip = self._tied[0]
        return torch.cat([u8[..., :tip], u8[..., tip + 1:]], dim=-1)

    def designs_from_unit(self, u: Tensor) -> Tensor:
        """Unit-cube points ``... x dim`` -> designs ``... x 8`` in display units (``full_unit``,
        then the box's affine map), and with
        ``spec.reparametrise_re`` the frequency coordinate read as ``s`` in
        ``f = f_lo + s max(min(f_hi, f_Re) - f_lo, 0)``, ``f_Re`` the frequency at which Re =
        Re_max for the other variables (Re is linear in f; less a relative margin of
        max(1e-12, 16 eps) of the problem's dtype, so that the slack stays >= 0 after rounding in
        float32 too), so that Re <= Re_max wherever ``f_lo`` allows it.
        Differentiable in ``u``."""
        u = self.full_unit(u)
        x = self.space.from_unit(u)
        if not self.spec.reparametrise_re:
            return x
        j = self.space.columns.index("f_hz")
        p = self.space.parameters[j]
        unit_f = x.clone()
        unit_f[..., j] = 1.0  # Re at f = 1 Hz
        re_1hz = self._reynolds_si(self.space.to_si(unit_f))
        safe = re_1hz > self.re_max / p.upper
        # at s = 1 the slack stays >= 0 after rounding (float32's eps is 1.2e-7: 1 - 1e-12 == 1 there)
        eps = max(torch.finfo(self.dtype).eps, torch.finfo(u.dtype).eps if u.is_floating_point() else 0.0)
        margin = max(1e-12, 16.0 * eps)  # the coarser of the points' and the evaluation's dtype
        f_cap = torch.where(safe, (1.0 - margin) * self.re_max / torch.where(safe, re_1hz, torch.ones_like(re_1hz)),
                            torch.full_like(re_1hz, p.upper))
        f = p.lower + u[..., j] * (f_cap - p.lower).clamp(min=0.0)
        return torch.cat([x[..., :j], f.unsqueeze(-1), x[..., j + 1:]], dim=-1)

    def reynolds_slack_unit(self, u: Tensor) -> Tensor:
        """Closed-form slack 1 - Re/Re_max of unit-cube points ``... x dim`` (docs/model.md §4.1):
        Re = rho 4 phi_m f R2 c_bar / mu depends on r0, L, C_R, f, phi_m only."""
        return 1.0 - self._reynolds_si(self.space.to_si(self.designs_from_unit(u))) / self.re_max

    @property
    def known_constraints(self) -> tuple[KnownConstraint, ...]:
        return (KnownConstraint(index=1, fn=self.reynolds_slack_unit),)

    # ------------------------------------------------------------------ objectives
    def objective_values_unit(self, name: str, u: Tensor, power_per_mass: Tensor | None = None) -> Tensor:
        """Objective ``name`` (a key of ``hover_spec.OBJECTIVES``) of unit-cube points ``... x dim``
        in its display units; ``power`` needs the evaluated P* [W/g] (``power_per_mass``), the
        others are closed-form in the design (differentiable)."""
        if name == "power":
            if power_per_mass is None:
                raise ValueError("the power objective needs the evaluated P*")
            return power_per_mass
        x = self.designs_from_unit(u)
        col = self.space.columns.index
        if name == "tip_radius":
            return x[..., col("r0_mm")] + x[..., col("L_mm")]
        if name == "frequency":
            return x[..., col("f_hz")]
        if name == "wing_mass":
            si = self.space.to_si(x)
            return self.constants.wing_areal_density * Planform(si[..., 0], si[..., 1], si[..., 2]).area * 1e3
        raise ValueError(f"unknown objective {name!r}; choose from {', '.join(OBJECTIVES)}")

    @property
    def known_objectives(self) -> tuple[KnownObjective, ...]:
        """Every objective but ``power`` (closed-form in the design), for a multi-objective problem."""
        if len(self.spec.objectives) < 2:
            return ()
        return tuple(KnownObjective(index=i, fn=lambda u, name=name: self.objective_values_unit(name, u))
                     for i, name in enumerate(self.spec.objectives) if name != "power")

    @property
    def raw_bounds(self) -> Tensor:
        """The box of the optimiser's variables in display units (mm, Hz, deg, -), ``2 x dim``."""
        b = self.space.bounds()
        return b if self._tied is None else self.unit_from_full(b)

    # ------------------------------------------------------------------ Problem protocol
    def _evaluate(self, u: Tensor, with_gradients: bool) -> Outcome:
        problems = [f"DesignError: {m}" if m else "" for m in self.space.physical_problems(self.designs_from_unit(u))]
        if any(problems):  # evaluate the meaningful rows; the others fail with their reason
            good = torch.tensor([not m for m in problems])
            parts = self._evaluate_valid(u[good], with_gradients) if bool(good.any()) else None
            return _merge_rows(good, parts, problems, with_gradients, self.n_objectives)
        return self._evaluate_valid(u, with_gradients)

    def _evaluate_valid(self, u: Tensor, with_gradients: bool) -> Outcome:
        n = u.shape[0]
        x_unit = u.to(device=self.device, dtype=self.dtype)
        if with_gradients:
            x_unit = x_unit.detach().requires_grad_(True)
        try:
            with torch.set_grad_enabled(with_gradients):
                res = self.evaluate_designs(self.designs_from_unit(x_unit))
        except (DesignError, RuntimeError, ValueError) as exc:
            return Outcome.failure(n, 2, f"{type(exc).__name__}: {exc}", self.n_objectives)
        names = self.spec.objectives
        with torch.set_grad_enabled(with_gradients):
            objs = [self.objective_values_unit(o, x_unit, res.p_star) for o in names] if len(names) > 1 \
                else [res.p_star]
        obj_grad = slack_grad = objs_grad = None
        if with_gradients:
            outs = objs + [res.slack_lift, res.slack_re]
            grads = [torch.autograd.grad(o.sum(), x_unit, retain_graph=i < len(outs) - 1)[0]
                     for i, o in enumerate(outs)]
            grads = [g.detach().double().cpu() for g in grads]
            obj_grad, slack_grad = grads[0], torch.stack(grads[len(objs):], dim=1)
            objs_grad = torch.stack(grads[:len(objs)], dim=1) if len(objs) > 1 else None
        cpu = lambda t: t.detach().double().cpu()  # noqa: E731
        values = torch.stack([cpu(o) for o in objs], -1)
        slacks = torch.stack([cpu(res.slack_lift), cpu(res.slack_re)], -1)
        bad = ~torch.isfinite(values).all(-1) | ~torch.isfinite(slacks).all(-1)
        nonconv = res.ubet.nonconverged.cpu()
        msgs = tuple("non-finite result" if b else (f"{int(k)} inflow points did not converge" if k else "")
                     for b, k in zip(bad.tolist(), nonconv.tolist()))
        return Outcome(values[:, 0], slacks, bad, msgs, penalized=cpu(res.penalized),
                       extras={k: torch.as_tensor(v) for k, v in self.output_columns(res).items()},
                       objective_grad=obj_grad, slack_grad=slack_grad,
                       objectives=values if len(objs) > 1 else None, objectives_grad=objs_grad)

    def design_columns(self, u: Tensor) -> dict[str, np.ndarray]:
        return self.space.columns_to_dict(self.designs_from_unit(u.detach().double().cpu()))

    # ------------------------------------------------------------------ tables
    def output_columns(self, res: HoverResult) -> dict[str, np.ndarray]:
        """The named output columns (``OUTPUT_COLUMNS``) as numpy arrays, display units."""
        u = res.ubet
        g = lambda t: t.detach().double().cpu().reshape(-1).numpy()  # noqa: E731
        to_g = 1e3 / self.constants.gravity
        cols = {
            "lift_g": g(u.lift) * to_g, "lift_total_g": 2.0 * g(u.lift) * to_g,
            "weight_g": np.full(g(u.lift).shape, self.mass_g),
            "lift_translational_g": g(u.lift_translational) * to_g, "lift_rotational_g": g(u.lift_rotational) * to_g,
            "lift_added_mass_g": g(u.lift_added_mass) * to_g, "lift_inertial_g": g(u.lift_inertial) * to_g,
            "power_w": g(u.power), "power_aero_w": g(u.power_aero), "power_inertial_w": g(u.power_inertial),
        }
        for f in fields(u):
            if f.name.startswith(("power_flap_", "power_pitch_")):
                cols[f.name + "_w"] = g(getattr(u, f.name))
        cols.update({
            "reynolds": g(u.reynolds), "aspect_ratio": g(u.aspect_ratio), "area_mm2": g(u.area) * 1e6,
            "r2_mm": g(u.r2) * 1e3, "mean_chord_mm": g(u.mean_chord) * 1e3, "wing_mass_g": g(u.wing_mass) * 1e3,
            "p_star_w_per_g": g(res.p_star), "slack_lift": g(res.slack_lift), "slack_re": g(res.slack_re),
            "penalized_objective": g(res.penalized), "feasible": g(res.feasible).astype(bool),
            "converged": g(u.converged).astype(bool), "nonconverged_points": g(u.nonconverged).astype(np.int64),
        })
        return cols

    def describe(self) -> dict:
        return {"name": self.name, "dim": self.dim, "constraints": list(self.constraint_names),
                "space": self.space.label, "bounds": {p.column: [p.lower, p.upper] for p in self.space.parameters},
                "mass_g": self.mass_g, "re_max": self.re_max, "penalty_lift": self.penalty_lift,
                "penalty_re": self.penalty_re, "reparametrise_re": self.spec.reparametrise_re,
                **({"flat_wing": True, "variables": list(self.variable_names)} if self.spec.flat_wing else {}),
                **({"objectives": list(self.objective_names)} if self.n_objectives > 1 else {}),
                "resolution": vars(self.evaluator.resolution).copy()
                if hasattr(self.evaluator.resolution, "__dict__") else str(self.evaluator.resolution),
                "constants": vars(self.constants).copy() if hasattr(self.constants, "__dict__") else {}}


def _spec_fields(spec: HoverSpec, given: dict[str, Any]) -> dict[str, Any]:
    """``HoverProblem`` keywords -> ``HoverSpec`` fields (objects converted to their settings)."""
    out = dict(given)
    space = out.pop("space", None)
    if isinstance(space, ParameterSpace):
        mass, sigma = out.get("mass_g", spec.mass_g), out.get("sigma", spec.sigma)
        if space == TABLE1_SPACE:
            out.update(space="table1", bounds=())
        elif space.label.startswith("scaling-law") and space == ParameterSpace.from_body_mass(mass, sigma):
            out.update(space="scaling-law", bounds=())
        else:
            out.update(space="table1", bounds=tuple(
                (p.name, p.lower, p.upper) for p, t in zip(space.parameters, TABLE1_SPACE.parameters)
                if (p.lower, p.upper) != (t.lower, t.upper)))
    elif space is not None:
        out["space"] = space
    res = out.pop("resolution", None)
    if isinstance(res, Resolution):
        if (res.newton_min_iter, res.newton_max_iter) != (Resolution().newton_min_iter, Resolution().newton_max_iter):
            raise ConfigError("a HoverProblem's resolution takes scheme, n_span, n_time and n_fine; the Newton "
                              "iteration limits are the evaluator's own (use UBETEvaluator directly to change them)")
        out.update(scheme=res.scheme, n_span=res.n_span, n_time=res.n_time, n_fine=res.n_fine)
    elif res is not None:
        raise ConfigError(f"resolution must be a Resolution, got {type(res).__name__}")
    if out.get("constants") is None:
        out.pop("constants", None)
    if isinstance(out.get("dtype"), torch.dtype):
        out["dtype"] = {torch.float64: "float64", torch.float32: "float32"}.get(out["dtype"], str(out["dtype"]))
    if isinstance(out.get("device"), torch.device):
        out["device"] = str(out["device"])
    unknown = sorted(set(out) - {f.name for f in fields(HoverSpec)})
    if unknown:
        raise TypeError(f"HoverProblem got unexpected keyword(s) {unknown}")
    return out


def _merge_rows(good: Tensor, part: Outcome | None, problems: list[str], with_gradients: bool,
                n_objectives: int = 1) -> Outcome:
    """Outcomes of a batch where only the ``good`` rows were evaluated (``part``); the other
    rows are failures carrying their physical-validity message."""
    n = good.shape[0]
    nan = float("nan")

    def spread(values: Tensor | None, fill=nan) -> Tensor | None:
        if values is None:
            return None
        out = torch.full((n, *values.shape[1:]), fill, dtype=values.dtype)
        out[good] = values
        return out

    if part is None:
        return Outcome(torch.full((n,), nan, dtype=torch.float64), torch.full((n, 2), nan, dtype=torch.float64),
                       torch.ones(n, dtype=torch.bool), tuple(problems),
                       objectives=torch.full((n, n_objectives), nan, dtype=torch.float64) if n_objectives > 1 else None)
    messages, k = [], 0
    for i in range(n):
        if good[i]:
            messages.append(part.message(k))
            k += 1
        else:
            messages.append(problems[i])
    extras = {}
    for name, v in part.extras.items():
        fill = False if v.dtype == torch.bool else (0 if not v.is_floating_point() else nan)
        extras[name] = spread(v, fill)
    failed = torch.ones(n, dtype=torch.bool)
    failed[good] = part.failed
    return Outcome(spread(part.objective), spread(part.slacks), failed, tuple(messages), spread(part.penalized),
                   extras, spread(part.objective_grad), spread(part.slack_grad), spread(part.objectives),
                   spread(part.objectives_grad))
