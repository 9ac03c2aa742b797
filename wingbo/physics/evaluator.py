"""The batched, differentiable UBET evaluator (docs/model.md §2-§8).

``UBETEvaluator(resolution, constants).evaluate(X)`` takes designs ``... x 8`` in display
units (mm, mm, mm, Hz, deg, deg, deg, -) and returns a frozen ``UBETResult`` of named
per-design tensors (shape ``...``), SI units, one wing. No Python loop runs over designs,
span elements or time steps; the same code runs on CPU and CUDA, in float64 (default) or
float32, and is differentiable end to end (the inflow solve by the implicit-function
theorem).
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass, fields
from typing import Callable, Literal

import torch
from torch import Tensor

from wingbo.constants import DEFAULT_CONSTANTS, PhysicalConstants
from wingbo.errors import ConfigError, ResourceError, first_line
from wingbo.space import TABLE1_SPACE, ParameterSpace
from wingbo.physics.components import Components
from wingbo.physics.fast import fast_cycle_means
from wingbo.physics.fields import WingDesign, WingHistories, wing_histories
from wingbo.physics.geometry import span_grid
from wingbo.physics.kinematics import flapping, pitch_amplitude, pitch_shape
from wingbo.physics.quadrature import GaussQuarterTime, MidpointTime, UniformTime
from wingbo.physics.compile_support import prepare_for_compile

__all__ = ["Resolution", "UBETEvaluator", "UBETResult", "UBETHistoryResult", "evaluate", "memory_per_design",
           "DEFAULT_MAX_MEMORY_GB"]

#: the default working-memory limit of one evaluator call [GiB] (``UBETEvaluator(max_memory_gb=...)``)
DEFAULT_MAX_MEMORY_GB = 8.0
#: tensors of one span x time node that the cycle means hold at once (calibrated: about 30 kB per
#: design at the default 6 x 20 Gauss resolution in float64, 6 x 80 nodes)
_FIELDS_PER_NODE = 8
#: tensors per node that ``histories`` returns or holds (every force and power component)
_HISTORY_FIELDS = 48


def _time_nodes(res: "Resolution") -> int:
    """Time nodes of one design: the Gauss scheme's four mirrored quarters (its refinement of the
    sign changes included), the midpoint rule's samples of one period."""
    return 4 * res.n_time * (1 + res.n_fine // 2) if res.scheme == "gauss" else res.n_time


def memory_per_design(res: "Resolution", itemsize: int = 8) -> int:
    """Working memory of one design's cycle means at resolution ``res`` [bytes] (an upper estimate
    used by the memory guard; ``itemsize`` 8 for float64, 4 for float32)."""
    return _FIELDS_PER_NODE * res.n_span * _time_nodes(res) * itemsize


def _node_memory(res: "Resolution") -> int:
    """Memory of building the Gauss-Legendre rules (a dense eigenproblem: 8 n^2 bytes, three times)."""
    return 3 * 8 * (res.n_span ** 2 + (res.n_time ** 2 if res.scheme == "gauss" else 0))

Scheme = Literal["gauss", "midpoint"]

_COMPILED: dict[str, Callable] = {}


def _compiled_fast_cycle_means() -> Callable:
    """``torch.compile(fast_cycle_means)``, built once per process (inductor fuses the
    elementwise field and Newton passes into loops: 1.7x the eager throughput at batch 1024,
    measured; the data-dependent refinement and positive-part gathers stay eager through graph
    breaks). The first call compiles, about 10-90 s (torch caches the kernels on disk)."""
    fn = _COMPILED.get("fast")
    if fn is None:
        prepare_for_compile()  # the data-dependent parts stay eager (graph breaks)
        fn = _COMPILED["fast"] = torch.compile(fast_cycle_means, dynamic=False)
    return fn


@dataclass(frozen=True)
class Resolution:
    """Quadrature resolution.

    scheme "gauss" (default, fast): ``n_span`` Gauss nodes in beta (r = r0 + L sin beta) and
    ``n_time`` Gauss nodes on the first quarter period (two panels), mirrored; where a power
    component changes sign between two Gauss nodes, its positive part is integrated on
    ``n_fine`` sub-segments of that node segment. Defaults 6 x 20, n_fine = 4: <= 0.1 % error
    over the whole Table 1 box (``wingbo speed`` measures it; 0.077 % worst of 2048 Sobol
    designs; n_fine = 2, 4, 8 and 16 give the same worst case, 1 does not).

    scheme "midpoint" (reference): ``n_span`` equal elements x ``n_time`` samples over the
    full period (docs/model.md §8); ~100 x 600 for 0.1 %.
    """

    n_span: int = 6
    n_time: int = 20
    scheme: Scheme = "gauss"
    n_fine: int = 4
    newton_min_iter: int = 3
    newton_max_iter: int = 40

    def __post_init__(self) -> None:
        if self.scheme not in ("gauss", "midpoint"):
            raise ConfigError(f"scheme must be 'gauss' or 'midpoint', got {self.scheme!r}")
        if not (isinstance(self.n_span, int) and self.n_span >= 1):
            raise ConfigError(f"n_span must be an integer >= 1, got {self.n_span!r}")
        if not (isinstance(self.n_time, int) and self.n_time >= 2 and self.n_time % 2 == 0):
            raise ConfigError(f"n_time must be an even integer >= 2, got {self.n_time!r}")
        if not (isinstance(self.n_fine, int) and self.n_fine >= 1):
            raise ValueError(f"n_fine must be an integer >= 1, got {self.n_fine!r}")
        if not (1 <= self.newton_min_iter <= self.newton_max_iter):
            raise ValueError("need 1 <= newton_min_iter <= newton_max_iter")

    @classmethod
    def reference(cls) -> "Resolution":
        """The plain midpoint baseline of docs/model.md §8 (100 x 600)."""
        return cls(n_span=100, n_time=600, scheme="midpoint")

    @classmethod
    def converged(cls) -> "Resolution":
        """A Gauss resolution converged far below 0.1 % (used as truth by ``wingbo speed``)."""
        return cls(n_span=32, n_time=400, n_fine=256)


@dataclass(frozen=True)
class UBETResult:
    """Cycle-mean results per design, one wing, SI. Every field has the batch shape ``...``.

    Forces [N]: ``lift`` (mean vertical force F_zeta, P41-P42) and its four components.
    Powers [W]: ``power`` = ``power_aero`` + ``power_inertial`` (P46, P47, P49) and the eight
    positive-part component means (1/T) int max(P_x,j, 0) dt, x in {flap, pitch}, j in
    {trans, rot, added, inertial}. ``power_inertial_net`` is the plain mean of P_f,I + P_r,I.
    Geometry: ``reynolds`` (P10), ``aspect_ratio``, ``area`` [m^2], ``r2`` [m], ``mean_chord``
    [m], ``wing_mass`` [kg]. Solver: ``nonconverged`` (int64 count of inflow points that
    missed the tolerance), ``newton_iterations`` (int, for the batch).
    """

    lift: Tensor
    lift_translational: Tensor
    lift_rotational: Tensor
    lift_added_mass: Tensor
    lift_inertial: Tensor
    power: Tensor
    power_aero: Tensor
    power_inertial: Tensor
    power_flap_trans: Tensor
    power_flap_rot: Tensor
    power_flap_added: Tensor
    power_flap_inertial: Tensor
    power_pitch_trans: Tensor
    power_pitch_rot: Tensor
    power_pitch_added: Tensor
    power_pitch_inertial: Tensor
    power_inertial_net: Tensor
    reynolds: Tensor
    aspect_ratio: Tensor
    area: Tensor
    r2: Tensor
    mean_chord: Tensor
    wing_mass: Tensor
    nonconverged: Tensor
    newton_iterations: int
    gravity: float = DEFAULT_CONSTANTS.gravity

    @property
    def lift_g(self) -> Tensor:
        """Mean vertical force in gram-force, 1e3 F / g."""
        return self.lift * (1e3 / self.gravity)

    @property
    def converged(self) -> Tensor:
        return self.nonconverged == 0

    def tensors(self) -> dict[str, Tensor]:
        """All tensor fields by name (for tables and records)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if isinstance(getattr(self, f.name), Tensor)}


@dataclass(frozen=True)
class UBETHistoryResult:
    """Time histories over one period at t_k = k T / M, k = 0..M (endpoints included).

    ``time`` [s], ``phi`` [rad] and ``theta_r_root``/``theta_r_tip`` [rad]: ``... x (M+1)``.
    ``vertical``, ``horizontal`` [N], ``flap_power``, ``pitch_power`` [W]: ``Components`` of
    ``... x (M+1)`` tensors, one wing. ``power_aero``/``power_inertial``/``power_total`` are
    the instantaneous positive-part sums of (P46, P47, P49) before the time mean.
    """

    time: Tensor
    phi: Tensor
    theta_r_root: Tensor
    theta_r_tip: Tensor
    vertical: Components
    horizontal: Components
    flap_power: Components
    pitch_power: Components

    @property
    def power_aero(self) -> Tensor:
        pos = lambda x: torch.clamp(x, min=0.0)  # noqa: E731 - P48
        return sum(pos(a) + pos(b) for a, b in zip(self.flap_power.aerodynamic, self.pitch_power.aerodynamic))

    @property
    def power_inertial(self) -> Tensor:
        return torch.clamp(self.flap_power.inertial, min=0.0) + torch.clamp(self.pitch_power.inertial, min=0.0)

    @property
    def power_total(self) -> Tensor:
        return self.power_aero + self.power_inertial


_SCALAR_FIELDS = ("newton_iterations", "gravity")


class UBETEvaluator:
    """Batched UBET model of one flapping wing.

    Args:
        resolution: quadrature (default: the fast Gauss scheme, 6 x 20).
        constants: air density, viscosity, wing areal density, g (docs/model.md §1 defaults).
        space: the parameter space (units and physical validation).
        validate: check every design is physically meaningful (finite, lengths > 0, angles
            in [0, 90] deg, ...) and raise ``DesignError`` naming the row, column and value.
        chunk_size: designs evaluated per internal chunk; bounds the working memory (about
            30 kB per design in float64 at the default resolution, more with autograd)
            whatever the batch size. Results do not depend on it.
        compile: run the fast scheme through ``torch.compile`` (CPU: needs a C++ compiler;
            the first call compiles for 10-90 s). Same numbers to rounding (~1e-15); worth it
            for long batch jobs (datasets), not for a few calls. Gauss scheme only.
        max_memory_gb: the working-memory limit of one call [GiB] (default 8). A resolution
            whose single design would need more is refused at construction (``ResourceError``,
            before anything is allocated); a batch is evaluated in chunks that fit (fewer than
            ``chunk_size`` designs when the resolution is fine), and ``histories`` refuses a
            batch that would not fit. The estimate is ``memory_per_design``.

    An empty batch (``0 x 8``) gives results of shape ``(0,)``. Half precision (float16,
    bfloat16) is refused (``TypeError``): it puts the lift about 3 % off; use float32 or float64.
    """

    def __init__(self, resolution: Resolution | None = None, constants: PhysicalConstants | None = None,
                 space: ParameterSpace | None = None, validate: bool = True, chunk_size: int = 4096,
                 compile: bool = False, max_memory_gb: float = DEFAULT_MAX_MEMORY_GB) -> None:
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        if resolution is not None and not isinstance(resolution, Resolution):
            raise ConfigError(f"resolution must be a wingbo Resolution (e.g. Resolution(n_span=6, n_time=20)), "
                              f"got {resolution!r}")
        if not (isinstance(max_memory_gb, (int, float)) and max_memory_gb > 0):
            raise ConfigError(f"max_memory_gb must be a positive number, got {max_memory_gb!r}")
        self.compile = bool(compile)
        self.resolution = resolution or Resolution()
        self.max_memory_gb = float(max_memory_gb)
        per_design = memory_per_design(self.resolution)
        fixed = _node_memory(self.resolution)
        limit = self.max_memory_gb * 2**30
        if per_design + fixed > limit:  # refused before anything is allocated
            res = self.resolution
            raise ResourceError(f"resolution {res.n_span} x {res.n_time} ({res.scheme}) needs about "
                                f"{(per_design + fixed) / 2**30:,.1f} GiB for a single design, over the limit of "
                                f"{self.max_memory_gb:g} GiB; lower n_span/n_time (--n-span, --n-time), or raise "
                                "the limit (UBETEvaluator(max_memory_gb=...))")
        self.constants = constants or DEFAULT_CONSTANTS
        self.space = space or TABLE1_SPACE
        self.validate = validate
        self.chunk_size = int(chunk_size)

    # ------------------------------------------------------------------ public
    def evaluate(self, designs: Tensor) -> UBETResult:
        """Cycle means for designs ``... x 8`` in display units -> ``UBETResult`` of shape ``...``."""
        flat, batch_shape = self._prepare(designs)
        if flat.shape[0] == 0:
            return self._empty(flat, batch_shape)
        x_si = self.space.to_si(flat)
        chunk = self._chunk(flat.dtype)
        if x_si.shape[0] <= chunk:
            result = self._evaluate_si(x_si)
        else:
            parts = [self._evaluate_si(c) for c in x_si.split(chunk)]
            result = UBETResult(**{
                f.name: (torch.cat([getattr(p, f.name) for p in parts]) if f.name not in _SCALAR_FIELDS
                         else (max(getattr(p, f.name) for p in parts) if f.name == "newton_iterations"
                               else getattr(parts[0], f.name)))
                for f in fields(UBETResult)})
        if batch_shape == flat.shape[:1]:
            return result
        return UBETResult(**{k: (v.reshape(batch_shape) if isinstance(v, Tensor) else v)
                             for k, v in ((f.name, getattr(result, f.name)) for f in fields(result))})

    def histories(self, designs: Tensor, n_time: int = 200, n_span: int | None = None) -> UBETHistoryResult:
        """Time histories of every force and power component (Figures 8 and 9 of the paper).

        ``designs``: ``... x 8`` display units; ``n_time`` intervals per period; span nodes
        from the evaluator's resolution unless ``n_span`` is given (Gauss-in-beta rule).
        """
        flat, batch_shape = self._prepare(designs)
        res = self.resolution
        ns = n_span or max(res.n_span, 12)
        need = flat.shape[0] * ns * (n_time + 1) * _HISTORY_FIELDS * flat.element_size() + 8 * ns * ns
        if need > self.max_memory_gb * 2**30:
            raise ResourceError(f"histories of {flat.shape[0]} design(s) at {ns} span x {n_time + 1} time nodes need "
                                f"about {need / 2**30:,.1f} GiB, over the limit of {self.max_memory_gb:g} GiB; ask "
                                "for fewer designs or nodes at a time")
        design = WingDesign.from_si(self.space.to_si(flat))
        span = span_grid(design.planform, ns, "gauss")
        grid = UniformTime.build(n_time, flat)
        h = wing_histories(design, span, grid.sin_tau, grid.cos_tau, self.constants, False,
                           res.newton_min_iter, res.newton_max_iter)
        shape = pitch_shape(design.c_theta, design.omega, grid.sin_tau, grid.cos_tau)
        flap = flapping(design.phi_m, design.omega, grid.sin_tau, grid.cos_tau)
        half_pi = 0.5 * math.pi
        out_shape = (*batch_shape, n_time + 1)
        rs = lambda x: x.reshape(out_shape)  # noqa: E731
        period = 1.0 / torch.clamp(design.frequency, min=1e-300)
        time = torch.where(design.frequency > 0, grid.tau / (2.0 * math.pi) * period, grid.tau / (2.0 * math.pi))
        return UBETHistoryResult(
            time=rs(time.expand(flat.shape[0], 1, -1)),
            phi=rs(flap.phi),
            theta_r_root=rs(half_pi + design.theta_root * shape.value),
            theta_r_tip=rs(half_pi + design.theta_tip * shape.value),
            vertical=h.vertical.map(rs), horizontal=h.horizontal.map(rs),
            flap_power=h.flap_power.map(rs), pitch_power=h.pitch_power.map(rs),
        )

    def angle_of_attack(self, designs: Tensor, u: Tensor, tau: Tensor) -> Tensor:
        """Geometric AoA theta = pi/2 - theta_rm(u) |G(tau)| [rad] (docs/model.md §3).

        ``designs``: ``B x 8`` display units; ``u = (r - r0)/L``: ``K``; ``tau = 2 pi f t``:
        ``M``. Returns ``B x K x M``.
        """
        flat, _ = self._prepare(designs)
        d = WingDesign.from_si(self.space.to_si(flat))
        shape = pitch_shape(d.c_theta, d.omega, torch.sin(tau).reshape(1, 1, -1), torch.cos(tau).reshape(1, 1, -1))
        theta_rm = pitch_amplitude(d.theta_root, d.theta_tip, u.reshape(1, -1, 1).to(flat))
        return 0.5 * math.pi - theta_rm * shape.value.abs()

    # ------------------------------------------------------------------ private
    def _chunk(self, dtype: torch.dtype) -> int:
        """Designs per internal chunk: ``chunk_size``, fewer where the memory limit needs it."""
        itemsize = torch.finfo(dtype).bits // 8
        room = self.max_memory_gb * 2**30 - _node_memory(self.resolution)
        return max(1, min(self.chunk_size, int(room // memory_per_design(self.resolution, itemsize))))

    def _empty(self, flat: Tensor, batch_shape: torch.Size) -> UBETResult:
        """The result of an empty batch: every tensor of shape ``batch_shape`` (one element is 0)."""
        probe = self.space.to_si(self.space.bounds(flat.dtype, flat.device).mean(0).reshape(1, -1))
        one = self._evaluate_si(probe)
        return UBETResult(**{f.name: (getattr(one, f.name)[:0].reshape(batch_shape)
                                      if f.name not in _SCALAR_FIELDS else getattr(one, f.name))
                             for f in fields(UBETResult)})

    def _prepare(self, designs: Tensor) -> tuple[Tensor, torch.Size]:
        self.space.check_shape(designs)
        if self.validate:
            self.space.validate_physical(designs)
        batch_shape = designs.shape[:-1]
        return designs.reshape(-1, designs.shape[-1]), batch_shape

    def _evaluate_si(self, x_si: Tensor) -> UBETResult:
        res = self.resolution
        design = WingDesign.from_si(x_si)
        span = span_grid(design.planform, res.n_span, res.scheme)
        if res.scheme == "gauss":
            if bool((design.theta_root < 0).any() | (design.theta_tip < 0).any()):
                # the factored scheme relies on theta_rm(r) >= 0 (sign-definite T and R powers per quarter)
                raise ValueError("the fast 'gauss' scheme needs pitch amplitudes >= 0; use scheme='midpoint'")
            grid = GaussQuarterTime.build(design.c_theta, res.n_time, res.n_fine)
            if self.compile:
                dynamo_log = logging.getLogger("torch._dynamo")
                level = dynamo_log.level
                dynamo_log.setLevel(logging.ERROR)  # dynamo's notes on its (expected) graph breaks
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    try:
                        m = _compiled_fast_cycle_means()(design, span, grid, self.constants, res.newton_min_iter,
                                                         res.newton_max_iter)
                    except Exception as exc:  # inductor: no C++ compiler, unsupported platform, ...
                        if type(exc).__module__.startswith("torch._"):
                            raise RuntimeError(f"compile=True failed in torch.compile ({type(exc).__name__}: "
                                               f"{first_line(exc, '')}); use compile=False") from exc
                        raise
                    finally:
                        dynamo_log.setLevel(level)
            else:
                m = fast_cycle_means(design, span, grid, self.constants, res.newton_min_iter, res.newton_max_iter)
            lift, flap, pitch, p_net, reynolds, inflow = m.lift, m.flap, m.pitch, m.inertial_net, m.reynolds, m.inflow
        else:
            grid = MidpointTime.build(res.n_time, x_si)
            lift, flap, pitch, p_net, reynolds, inflow = reference_cycle_means(
                design, span, grid, self.constants, res.newton_min_iter, res.newton_max_iter)
        p_aero = sum(a + b for a, b in zip(flap.aerodynamic, pitch.aerodynamic))
        p_inertial = flap.inertial + pitch.inertial
        plan = design.planform
        sq = lambda x: x.reshape(-1)  # noqa: E731
        return UBETResult(
            lift=lift.total(), lift_translational=lift.translational, lift_rotational=lift.rotational,
            lift_added_mass=lift.added_mass, lift_inertial=lift.inertial,
            power=p_aero + p_inertial, power_aero=p_aero, power_inertial=p_inertial,
            power_flap_trans=flap.translational, power_flap_rot=flap.rotational,
            power_flap_added=flap.added_mass, power_flap_inertial=flap.inertial,
            power_pitch_trans=pitch.translational, power_pitch_rot=pitch.rotational,
            power_pitch_added=pitch.added_mass, power_pitch_inertial=pitch.inertial,
            power_inertial_net=p_net,
            reynolds=sq(reynolds), aspect_ratio=sq(plan.aspect_ratio), area=sq(plan.area), r2=sq(plan.r2),
            mean_chord=sq(plan.mean_chord), wing_mass=sq(self.constants.wing_areal_density * plan.area),
            nonconverged=inflow.nonconverged, newton_iterations=inflow.iterations,
            gravity=self.constants.gravity,
        )


def reference_cycle_means(design: WingDesign, span, grid, constants: PhysicalConstants,
                          newton_min_iter: int = 3, newton_max_iter: int = 40):
    """Cycle means by the reference path: every force on every element at every node of
    ``grid`` (``MidpointTime`` or ``GaussQuarterTime``), then the grid's mean rules.

    Returns (lift, flap, pitch) ``Components`` of ``B`` tensors, the plain inertial-power
    mean, Re and the inflow solution.
    """
    h: WingHistories = wing_histories(design, span, grid.sin_tau, grid.cos_tau, constants,
                                      grid.mirrored, newton_min_iter, newton_max_iter)
    lift = h.vertical.map(grid.mean)
    flap = h.flap_power.map(grid.positive_mean)
    pitch = h.pitch_power.map(grid.positive_mean)
    p_net = grid.mean(h.flap_power.inertial + h.pitch_power.inertial)
    return lift, flap, pitch, p_net, h.reynolds, h.inflow


def evaluate(designs: Tensor, resolution: Resolution | None = None,
             constants: PhysicalConstants | None = None) -> UBETResult:
    """Shortcut: ``UBETEvaluator(resolution, constants).evaluate(designs)``."""
    return UBETEvaluator(resolution, constants).evaluate(designs)
