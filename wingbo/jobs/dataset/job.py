"""Datasets of evaluated designs for learned surrogates (``wingbo dataset``).

``make_dataset(DatasetConfig(n=...), out_dir)`` samples ``n`` designs of the box (or a
sub-box), evaluates them with the hover problem in chunks and writes one Parquet part per
chunk, beside a dataset card::

    out_dir/
      dataset_card.json      schema (column -> dtype, unit, description), generator
                             settings, package versions, row count, status, timing
      README.md              the same card, for people
      part-000000.parquet    rows [0, chunk_size)
      part-000001.parquet    rows [chunk_size, 2 chunk_size)
      ...

Determinism. Row ``i`` of the dataset is design ``i`` of one fixed sequence of the unit
cube, whatever the backend, the number of workers or the order in which chunks finish:

* ``sobol``: points ``i`` of the scrambled Sobol sequence with the seed
  (``sampling.sobol(n, 8, seed, skip=start)``: fast-forwarding gives the points of one
  long draw, bit for bit);
* ``uniform``: PCG64 seeded as ``numpy.random.default_rng(seed)``, advanced by ``8 start``
  draws (so the rows equal ``sampling.uniform(n, 8, seed)``, bit for bit);
* ``lhs``: a Latin hypercube of all ``n`` points (not per chunk), computed per row: in each
  dimension a keyed pseudo-random permutation of ``0..n-1`` (a Feistel network with cycle
  walking) plus a keyed jitter in the cell, so any chunk is computed in memory
  proportional to the chunk alone. (It is not scipy's ``LatinHypercube`` stream.)

Chunk ``k`` holds rows ``[k C, min((k+1) C, n))`` (C = ``chunk_size``) and is evaluated in
the same sub-batches of ``batch_size`` rows on every backend, so the floating-point work is
the same too. Memory is bounded by the chunk (and the evaluator sub-batch), whatever ``n``.

Resume. A part is written to a hidden temporary file and renamed into place, so a part on
disk is complete. A rerun with the same settings skips the chunks whose part exists and is
valid (row count, chunk index and settings hash in the part's metadata) and computes the
rest; a rerun with different settings is refused (``DatasetError`` naming the settings).

Backends: ``"local"`` (this process; Ray is not imported) and ``"ray"`` (one task per chunk,
at most ``workers`` in flight; see ``docs/datasets.md``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import platform
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal, Mapping, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch

from wingbo._util.pause import PausePoint
from wingbo._util.atomic_files import atomic_write, atomic_write_text
from wingbo.errors import ConfigError, DatasetError, EvaluationError, first_line
from wingbo.physics import Resolution
from wingbo.problems.hover import OUTPUT_COLUMNS, HoverProblem
from wingbo.records.core import package_version, package_versions, utc_now_iso
from wingbo.space import TABLE1_SPACE, DesignError, ParameterSpace
from wingbo._util.threads import torch_threads

__all__ = [
    "DatasetConfig",
    "DatasetSummary",
    "ColumnInfo",
    "make_dataset",
    "read_dataset",
    "read_card",
    "dataset_schema",
    "sample_chunk",
    "compute_chunk",
    "write_part",
    "default_chunk_size",
    "default_out_dir",
    "CARD_NAME",
]

CARD_NAME = "dataset_card.json"
README_NAME = "README.md"
FORMAT_VERSION = 1
_META_KEY = b"wingbo.jobs.dataset.job"
_SAMPLERS = ("sobol", "lhs", "uniform")
_MAX_SOBOL = 2**30  # scipy's Sobol engine holds 2^30 points

Sampler = Literal["sobol", "lhs", "uniform"]


# ============================================================================ configuration
def _resolution_default() -> Resolution:
    return Resolution()


@dataclass(frozen=True)
class DatasetConfig:
    """Everything that determines the rows of a dataset (the *settings*; see ``identity``).

    Attributes:
        n: number of designs (rows).
        sampler: ``"sobol"`` (scrambled, Owen), ``"lhs"`` (Latin hypercube of all n) or
            ``"uniform"`` (independent uniform); see the module docstring.
        seed: the sampler's seed.
        space: ``"table1"`` (the paper's Table 1 as printed) or ``"scaling-law"`` (L and C_R
            from the body-mass law +- ``sigma``).
        sigma: half-width of the scaling-law box.
        bounds: sub-box overrides, ``((name, lower, upper), ...)`` in display units; name is
            a parameter name (``"f"``) or its column (``"f_hz"``).
        chunk_size: rows per part (and per task on Ray).
        batch_size: rows per evaluator call inside a chunk (bounds the working memory:
            about 30 kB per row in float64, a few times more with gradients).
        resolution: the evaluator's quadrature.
        histories: samples per period of the time-history list columns (t_k = k T / N,
            k = 0..N-1), or None for none.
        gradients: add d(lift_g)/dx and d(power_w)/dx for the 8 inputs (autograd).
        mass_g, re_max: the hover problem's body mass [g] and Reynolds limit.
        dtype: ``"float64"`` or ``"float32"`` (the evaluator's precision; columns are float64).
        device: ``"cpu"``, ``"cuda"`` or ``"cuda:N"``; *not* part of the settings (a dataset
            may be resumed on another device; each part records where it was computed).
        compile: evaluate through ``torch.compile`` (``UBETEvaluator(compile=True)``); part of
            the settings, because compiled kernels round differently in the last bits.
    """

    n: int = 100_000
    sampler: Sampler = "sobol"
    seed: int = 0
    space: Literal["table1", "scaling-law"] = "table1"
    sigma: float = 0.2
    bounds: tuple[tuple[str, float, float], ...] = ()
    chunk_size: int = 65536
    batch_size: int = 4096
    resolution: Resolution = field(default_factory=_resolution_default)
    histories: int | None = None
    gradients: bool = False
    mass_g: float = 30.0
    re_max: float = 13000.0
    dtype: Literal["float64", "float32"] = "float64"
    device: str = "cpu"
    compile: bool = False

    def __post_init__(self) -> None:
        def _int(name: str, value: Any, lo: int) -> None:
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")

        _int("n", self.n, 1)
        _int("seed", self.seed, 0)
        _int("chunk_size", self.chunk_size, 1)
        _int("batch_size", self.batch_size, 1)
        if self.sampler not in _SAMPLERS:
            raise ValueError(f"sampler must be one of {', '.join(_SAMPLERS)}, got {self.sampler!r}")
        if self.sampler == "sobol" and self.n > _MAX_SOBOL:
            raise ValueError(f"the Sobol sampler holds at most 2^30 = {_MAX_SOBOL} points, got n = {self.n}")
        if self.space not in ("table1", "scaling-law"):
            raise ValueError(f"space must be 'table1' or 'scaling-law', got {self.space!r}")
        if self.histories is not None:
            _int("histories", self.histories, 2)
        if self.dtype not in ("float64", "float32"):
            raise ValueError(f"dtype must be 'float64' or 'float32', got {self.dtype!r}")
        if not isinstance(self.resolution, Resolution):
            raise TypeError("resolution must be a wingbo.physics.Resolution")
        for label, value in (("mass_g", self.mass_g), ("re_max", self.re_max), ("sigma", self.sigma)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be finite and > 0, got {value!r}")
        # normalise the bounds: parameter names, floats, design-vector order
        names, columns = TABLE1_SPACE.names, TABLE1_SPACE.columns
        seen: dict[str, tuple[float, float]] = {}
        for item in self.bounds:
            if len(item) != 3:
                raise ValueError(f"bounds entries are (name, lower, upper), got {item!r}")
            name, lo, hi = item
            if name in columns:
                name = names[columns.index(name)]
            if name not in names:
                raise ValueError(f"unknown parameter {item[0]!r} in bounds; known: "
                                 f"{', '.join(names)} (or the columns {', '.join(columns)})")
            lo, hi = float(lo), float(hi)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"bounds for {name}: need finite lower < upper, got [{lo}, {hi}]")
            if name in seen:
                raise ValueError(f"bounds for {name} given twice")
            seen[name] = (lo, hi)
        object.__setattr__(self, "bounds", tuple((k, *seen[k]) for k in names if k in seen))

    # ------------------------------------------------------------------ derived
    @property
    def n_chunks(self) -> int:
        return -(-self.n // self.chunk_size)

    def chunk_range(self, k: int) -> tuple[int, int]:
        """Row range ``[start, stop)`` of chunk ``k``."""
        if not 0 <= k < self.n_chunks:
            raise IndexError(f"chunk {k} out of range 0..{self.n_chunks - 1}")
        start = k * self.chunk_size
        return start, min(self.n, start + self.chunk_size)

    def build_space(self) -> ParameterSpace:
        """The sampled box (display units)."""
        base = TABLE1_SPACE if self.space == "table1" else ParameterSpace.from_body_mass(self.mass_g, self.sigma)
        space = base.with_bounds(**{k: (lo, hi) for k, lo, hi in self.bounds}) if self.bounds else base
        # both corners must be physically meaningful (the evaluator checks every row anyway)
        try:
            space.validate_physical(space.bounds())
        except DesignError as exc:
            msg = str(exc).replace("row 0:", "lower bound", 1).replace("row 1:", "upper bound", 1)
            raise DesignError(msg) from None
        return space

    def build_problem(self, device: str | torch.device | None = None) -> HoverProblem:
        return HoverProblem(space=self.build_space(), mass_g=self.mass_g, re_max=self.re_max,
                            resolution=self.resolution, device=device or self.device,
                            dtype=torch.float64 if self.dtype == "float64" else torch.float32,
                            compile=self.compile)

    def identity(self) -> dict[str, Any]:
        """The settings that determine the rows (JSON types): a rerun must match them."""
        space = self.build_space()
        return {
            "format_version": FORMAT_VERSION,
            "n": int(self.n), "sampler": self.sampler, "seed": int(self.seed),
            "space": self.space, "sigma": float(self.sigma) if self.space == "scaling-law" else None,
            "bounds": {p.column: [p.lower, p.upper] for p in space.parameters},
            "chunk_size": int(self.chunk_size), "batch_size": int(self.batch_size),
            "resolution": dataclasses.asdict(self.resolution),
            "histories": None if self.histories is None else int(self.histories),
            "gradients": bool(self.gradients),
            "mass_g": float(self.mass_g), "re_max": float(self.re_max), "dtype": self.dtype,
            # compiled kernels round differently in the last bits: part of the identity, but only
            # when on, so that the hash of every dataset made without it is unchanged
            **({"compile": True} if self.compile else {}),
        }

    def settings_hash(self) -> str:
        text = json.dumps(self.identity(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def default_chunk_size(histories: int | None = None, gradients: bool = False) -> int:
    """A chunk size (a power of 2) that keeps one part's table near <= 128 MB: 65536 rows
    without histories, fewer with them."""
    row_bytes = 8 * (len(TABLE1_SPACE.columns) * (2 + (2 if gradients else 0)) + len(OUTPUT_COLUMNS) + 1)
    if histories:
        row_bytes += 8 * histories * len(_HISTORY_COLUMNS)
    rows = max(256, (128 << 20) // row_bytes)
    return int(min(65536, 2 ** int(math.log2(rows))))


def default_out_dir(config: DatasetConfig) -> Path:
    """``datasets/<sampler>-<n>-seed<seed>`` (relative to the working directory)."""
    return Path("datasets") / f"{config.sampler}-{config.n}-seed{config.seed}"


# ============================================================================ sampling
def _sobol_chunk(start: int, stop: int, dim: int, seed: int) -> np.ndarray:
    from wingbo.sampling import sobol

    return sobol(stop - start, dim, seed=seed, skip=start).numpy()


def _uniform_chunk(start: int, stop: int, dim: int, seed: int) -> np.ndarray:
    # default_rng(seed) is Generator(PCG64(seed)); random() uses one 64-bit draw per double
    bitgen = np.random.PCG64(seed)
    bitgen.advance(start * dim)
    return np.random.Generator(bitgen).random((stop - start, dim))


def _mix64(z: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser on a uint64 array (wrapping arithmetic)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def _feistel(x: np.ndarray, keys: np.ndarray, half_bits: int) -> np.ndarray:
    """A keyed bijection of ``[0, 4^half_bits)`` (balanced Feistel network)."""
    mask = np.uint64((1 << half_bits) - 1)
    shift = np.uint64(half_bits)
    left, right = x >> shift, x & mask
    for key in keys:
        left, right = right, left ^ (_mix64(right ^ key) & mask)
    return (left << shift) | right


def _permutation(i: np.ndarray, n: int, keys: np.ndarray) -> np.ndarray:
    """A keyed pseudo-random permutation of ``0..n-1`` evaluated at the indices ``i``
    (Feistel on the next power of 4, cycle walking back into ``[0, n)``)."""
    half_bits = max(1, math.ceil(math.log2(max(n, 2)) / 2))
    y = _feistel(i, keys, half_bits)
    out_of_range = y >= np.uint64(n)
    while out_of_range.any():
        y[out_of_range] = _feistel(y[out_of_range], keys, half_bits)
        out_of_range = y >= np.uint64(n)
    return y


def _lhs_chunk(start: int, stop: int, dim: int, seed: int, n: int) -> np.ndarray:
    rounds = 6
    state = np.random.SeedSequence([seed, 0x4C4853]).generate_state(dim * (rounds + 1), dtype=np.uint64)
    keys = state.reshape(dim, rounds + 1)
    i = np.arange(start, stop, dtype=np.uint64)
    out = np.empty((stop - start, dim))
    golden = np.uint64(0x9E3779B97F4A7C15)
    for j in range(dim):
        cell = _permutation(i, n, keys[j, :rounds])
        jitter = (_mix64(keys[j, rounds] + (i + np.uint64(1)) * golden) >> np.uint64(11)).astype(np.float64)
        out[:, j] = (cell.astype(np.float64) + jitter * 2.0**-53) / n
    return out


def sample_chunk(config: DatasetConfig, k: int) -> np.ndarray:
    """Unit-cube points of chunk ``k``: ``rows x 8`` float64 (rows ``config.chunk_range(k)``)."""
    start, stop = config.chunk_range(k)
    dim = len(TABLE1_SPACE.names)
    if config.sampler == "sobol":
        return _sobol_chunk(start, stop, dim, config.seed)
    if config.sampler == "uniform":
        return _uniform_chunk(start, stop, dim, config.seed)
    return _lhs_chunk(start, stop, dim, config.seed, config.n)


# ============================================================================ schema
@dataclass(frozen=True)
class ColumnInfo:
    """One column of the dataset: name, Arrow type (as text), unit and description."""

    name: str
    dtype: str
    unit: str
    description: str


def _unit_of_output(name: str) -> str:
    for suffix, unit in (("_w_per_g", "W/g"), ("_mm2", "mm^2"), ("_mm", "mm"), ("_w", "W"),
                         ("_g", "g"), ("_hz", "Hz"), ("_deg", "deg")):
        if name.endswith(suffix):
            return unit
    return "-"


# time-history list columns: name -> (unit, description); one wing, t_k = k T / N
_HISTORY_COLUMNS: dict[str, tuple[str, str]] = {
    "hist_phi_deg": ("deg", "flapping angle phi(t)"),
    "hist_theta_root_deg": ("deg", "pitch angle theta_r at the root, 90 deg + theta_root G(t)"),
    "hist_theta_tip_deg": ("deg", "pitch angle theta_r at the tip, 90 deg + theta_tip G(t)"),
    "hist_lift_g": ("g", "vertical force F_zeta(t), sum of the four parts [gram-force]"),
    "hist_lift_translational_g": ("g", "translational part of hist_lift_g"),
    "hist_lift_rotational_g": ("g", "rotational part of hist_lift_g"),
    "hist_lift_added_mass_g": ("g", "added-mass part of hist_lift_g"),
    "hist_lift_inertial_g": ("g", "wing-inertia part of hist_lift_g"),
    "hist_horizontal_g": ("g", "horizontal force (in the stroke plane), sum of the four parts [gram-force]"),
    "hist_horizontal_translational_g": ("g", "translational part of hist_horizontal_g"),
    "hist_horizontal_rotational_g": ("g", "rotational part of hist_horizontal_g"),
    "hist_horizontal_added_mass_g": ("g", "added-mass part of hist_horizontal_g"),
    "hist_horizontal_inertial_g": ("g", "wing-inertia part of hist_horizontal_g"),
    "hist_power_flap_trans_w": ("W", "flapping power P_f,T(t) (signed)"),
    "hist_power_flap_rot_w": ("W", "flapping power P_f,R(t) (signed)"),
    "hist_power_flap_added_w": ("W", "flapping power P_f,A(t) (signed)"),
    "hist_power_flap_inertial_w": ("W", "flapping power P_f,I(t) (signed)"),
    "hist_power_pitch_trans_w": ("W", "pitching power P_r,T(t) (signed)"),
    "hist_power_pitch_rot_w": ("W", "pitching power P_r,R(t) (signed)"),
    "hist_power_pitch_added_w": ("W", "pitching power P_r,A(t) (signed)"),
    "hist_power_pitch_inertial_w": ("W", "pitching power P_r,I(t) (signed)"),
    "hist_power_aero_w": ("W", "aerodynamic positive-part power, sum of max(P, 0) (P46 before the mean)"),
    "hist_power_inertial_w": ("W", "inertial positive-part power (P47 before the mean)"),
    "hist_power_w": ("W", "total positive-part power hist_power_aero_w + hist_power_inertial_w; "
                          "its mean over the period approximates power_w"),
}


def _gradient_columns(space: ParameterSpace) -> list[ColumnInfo]:
    cols = []
    for out, unit_out, what in (("lift_g", "g", "lift_g"), ("power_w", "W", "power_w")):
        for p in space.parameters:
            unit = f"{unit_out}/{p.unit}" if p.unit else unit_out
            cols.append(ColumnInfo(f"d{out}_d_{p.column}", "double", unit,
                                   f"d {what} / d {p.column} (autograd, display units per display unit)"))
    return cols


def dataset_schema(config: DatasetConfig) -> list[ColumnInfo]:
    """The columns of a dataset made with ``config``, in order."""
    space = config.build_space()
    cols = [ColumnInfo("design_index", "int64", "-", "row index i in the sample sequence (0-based; sort key)")]
    cols += [ColumnInfo(p.column, "double", p.unit or "-", f"{p.description} (display units, as evaluated)")
             for p in space.parameters]
    cols += [ColumnInfo(f"u_{p.name}", "double", "-",
                        f"unit-cube coordinate of {p.column} in the sampled box, in [0, 1)")
             for p in space.parameters]
    bool_cols, int_cols = {"feasible", "converged"}, {"nonconverged_points"}
    for name, desc in OUTPUT_COLUMNS.items():
        dtype = "bool" if name in bool_cols else ("int64" if name in int_cols else "double")
        cols.append(ColumnInfo(name, dtype, _unit_of_output(name), desc))
    if config.histories is not None:
        n = config.histories
        for name, (unit, desc) in _HISTORY_COLUMNS.items():
            cols.append(ColumnInfo(name, f"fixed_size_list<double>[{n}]", unit,
                                   f"{desc}; {n} samples at t_k = k T / {n}, k = 0..{n - 1} (one wing)"))
    if config.gradients:
        cols += _gradient_columns(space)
    return cols


def _arrow_schema(config: DatasetConfig) -> pa.Schema:
    fields_ = []
    for c in dataset_schema(config):
        if c.dtype == "double":
            t = pa.float64()
        elif c.dtype == "int64":
            t = pa.int64()
        elif c.dtype == "bool":
            t = pa.bool_()
        else:
            t = pa.list_(pa.float64(), config.histories)
        fields_.append(pa.field(c.name, t, nullable=False))
    return pa.schema(fields_)


# ============================================================================ computing a chunk
def _histories_numpy(problem: HoverProblem, x: torch.Tensor, n: int) -> dict[str, np.ndarray]:
    h = problem.evaluator.histories(x, n_time=n)
    rad_to_deg = 180.0 / math.pi
    to_g = 1e3 / problem.constants.gravity
    f = lambda t, s=1.0: (t[..., :n].detach().double().cpu().numpy() * s)  # noqa: E731 - drop t = T
    out = {"hist_phi_deg": f(h.phi, rad_to_deg), "hist_theta_root_deg": f(h.theta_r_root, rad_to_deg),
           "hist_theta_tip_deg": f(h.theta_r_tip, rad_to_deg)}
    for prefix, comps in (("hist_lift", h.vertical), ("hist_horizontal", h.horizontal)):
        out[f"{prefix}_g"] = f(comps.total(), to_g)
        for name, t in comps.items():
            out[f"{prefix}_{name}_g"] = f(t, to_g)
    short = {"translational": "trans", "rotational": "rot", "added_mass": "added", "inertial": "inertial"}
    for prefix, comps in (("hist_power_flap", h.flap_power), ("hist_power_pitch", h.pitch_power)):
        for name, t in comps.items():
            out[f"{prefix}_{short[name]}_w"] = f(t)
    out["hist_power_aero_w"] = f(h.power_aero)
    out["hist_power_inertial_w"] = f(h.power_inertial)
    out["hist_power_w"] = f(h.power_total)
    return out


def compute_chunk(config: DatasetConfig, k: int, problem: HoverProblem | None = None) -> pa.Table:
    """Evaluate chunk ``k`` -> an Arrow table with the dataset's schema (rows in order).

    The chunk is evaluated in sub-batches of ``config.batch_size`` rows; the same on every
    backend. ``problem``: a prebuilt ``config.build_problem()`` (built here when None).
    """
    problem = problem or config.build_problem()
    space = problem.space
    start, stop = config.chunk_range(k)
    rows = stop - start
    u = sample_chunk(config, k)
    x64 = space.from_unit(torch.from_numpy(u))
    x_eval = x64.to(device=problem.device, dtype=problem.dtype)
    schema = _arrow_schema(config)
    cols: dict[str, np.ndarray] = {}

    def put(name: str, lo: int, values: np.ndarray) -> None:
        if name not in cols:
            cols[name] = np.empty((rows, *values.shape[1:]), dtype=values.dtype)
        cols[name][lo:lo + len(values)] = values

    for lo in range(0, rows, config.batch_size):
        xb = x_eval[lo:lo + config.batch_size]
        if config.gradients:
            xb = xb.detach().clone().requires_grad_(True)
            with torch.enable_grad():
                res = problem.evaluate_designs(xb)
                to_g = 1e3 / problem.constants.gravity
                g_lift = torch.autograd.grad(res.ubet.lift.sum() * to_g, xb, retain_graph=True)[0]
                g_power = torch.autograd.grad(res.ubet.power.sum(), xb)[0]
            for out, g in (("lift_g", g_lift), ("power_w", g_power)):
                g = g.detach().double().cpu().numpy()
                for j, c in enumerate(space.columns):
                    put(f"d{out}_d_{c}", lo, g[:, j])
        else:
            with torch.no_grad():
                res = problem.evaluate_designs(xb)
        for name, values in problem.output_columns(res).items():
            put(name, lo, values)
        if config.histories is not None:
            with torch.no_grad():
                for name, values in _histories_numpy(problem, xb.detach(), config.histories).items():
                    put(name, lo, values)
        del res

    x_stored = x_eval.detach().double().cpu().numpy()
    arrays: list[pa.Array] = []
    for f_ in schema:
        name = f_.name
        if name == "design_index":
            arrays.append(pa.array(np.arange(start, stop, dtype=np.int64)))
        elif name in space.columns:
            arrays.append(pa.array(np.ascontiguousarray(x_stored[:, space.columns.index(name)])))
        elif name.startswith("u_") and name[2:] in space.names:
            arrays.append(pa.array(np.ascontiguousarray(u[:, space.names.index(name[2:])])))
        elif pa.types.is_fixed_size_list(f_.type):
            flat = pa.array(np.ascontiguousarray(cols[name]).reshape(-1))
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, config.histories))
        else:
            arrays.append(pa.array(cols[name], type=f_.type))
    return pa.Table.from_arrays(arrays, schema=schema)


# ============================================================================ files
def _part_name(k: int) -> str:
    return f"part-{k:06d}.parquet"


def write_part(config: DatasetConfig, out_dir: str | os.PathLike, k: int, table: pa.Table,
               seconds: float | None = None, device: str | None = None) -> Path:
    """Write chunk ``k``'s table atomically as ``out_dir/part-<k>.parquet``; the part's
    key-value metadata records the chunk, its rows, the settings hash and provenance."""
    start, stop = config.chunk_range(k)
    if table.num_rows != stop - start:
        raise ValueError(f"chunk {k}: expected {stop - start} rows, got {table.num_rows}")
    meta = {"chunk": k, "start": start, "stop": stop, "settings_hash": config.settings_hash(),
            "device": device or config.device, "host": socket.gethostname(),
            "seconds": seconds, "wingbo": package_version("wingbo"), "written": utc_now_iso()}
    table = table.replace_schema_metadata({_META_KEY: json.dumps(meta).encode()})
    path = Path(out_dir) / _part_name(k)
    atomic_write(path, lambda tmp: pq.write_table(table, tmp, compression="snappy"))
    return path


def _part_is_valid(config: DatasetConfig, path: Path, k: int) -> bool:
    try:
        md = pq.read_metadata(path)
        meta = json.loads((md.metadata or {}).get(_META_KEY, b"{}"))
    except Exception:  # noqa: BLE001 - any unreadable part is recomputed
        return False
    start, stop = config.chunk_range(k)
    return (md.num_rows == stop - start and meta.get("chunk") == k
            and meta.get("settings_hash") == config.settings_hash())


# ============================================================================ card
def _package_versions() -> dict[str, str | None]:
    out = package_versions(("wingbo", "torch", "numpy", "scipy", "pandas", "pyarrow", "tqdm", "ray"))
    out["platform"] = platform.platform()
    return out


def read_card(out_dir: str | os.PathLike) -> dict[str, Any]:
    """The dataset card (``dataset_card.json``) of ``out_dir``."""
    path = Path(out_dir) / CARD_NAME
    if not path.exists():
        raise DatasetError(f"{out_dir}: not a wingbo dataset (no {CARD_NAME})")
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: cannot read the dataset card: {exc}") from None


def _card(config: DatasetConfig, status: str, rows: int, runs: list[dict], created: str) -> dict[str, Any]:
    return {
        "name": "wingbo hover-problem dataset",
        "format_version": FORMAT_VERSION,
        "status": status,
        "rows": rows,
        "n_chunks": config.n_chunks,
        "parts": f"part-000000.parquet .. {_part_name(config.n_chunks - 1)} (rows [k C, (k+1) C), C = chunk_size)",
        "sort_key": "design_index",
        "settings": config.identity(),
        "settings_hash": config.settings_hash(),
        "schema": [dataclasses.asdict(c) for c in dataset_schema(config)],
        "generator": {
            "command": "wingbo dataset / wingbo.jobs.dataset.job.make_dataset",
            "sampling": _sampler_note(config.sampler),
            "model": "wingbo.physics.UBETEvaluator via wingbo.problems.hover.HoverProblem; one wing; "
                     "display units in the columns",
        },
        "package_versions": _package_versions(),
        "created": created,
        "updated": utc_now_iso(),
        "runs": runs,
    }


def _sampler_note(sampler: str) -> str:
    return {
        "sobol": "scrambled (Owen) Sobol sequence, scipy.stats.qmc.Sobol(8, scramble=True, seed); row i is "
                 "point i of one long draw; each power-of-2 chunk starting at a multiple of its size is a net",
        "uniform": "independent uniform, numpy PCG64 seeded like numpy.random.default_rng(seed); row i is "
                   "draws 8i..8i+7 of one stream",
        "lhs": "Latin hypercube of all n rows: per dimension a keyed Feistel permutation of 0..n-1 (cycle "
               "walking) plus a keyed jitter in the cell; computed per row, so chunks need no shared state",
    }[sampler]


def _readme(card: dict[str, Any]) -> str:
    s = card["settings"]
    lines = [
        f"# {card['name']}", "",
        f"Status: **{card['status']}**; {card['rows']} rows of {s['n']} in {card['n_chunks']} part(s) "
        f"of up to {s['chunk_size']} rows; updated {card['updated']}.", "",
        "Read it with:", "", "```python", "from wingbo.jobs.dataset.job import read_dataset",
        "df = read_dataset(\"<this folder>\")   # pandas, ordered by design_index", "```", "",
        "## Generator settings", "",
        f"- sampler: `{s['sampler']}`, seed {s['seed']} -- {card['generator']['sampling']}",
        f"- space: `{s['space']}`" + (f" (sigma {s['sigma']})" if s.get("sigma") else ""),
        f"- chunk_size {s['chunk_size']}, evaluator batch {s['batch_size']}, dtype {s['dtype']}",
        f"- resolution: {s['resolution']}",
        f"- histories: {s['histories'] or 'none'}; gradients: {'yes' if s['gradients'] else 'no'}",
        f"- body mass {s['mass_g']} g, Re_max {s['re_max']}",
        f"- settings hash `{card['settings_hash']}`", "",
        "Box (display units):", "", "| column | lower | upper |", "| --- | ---: | ---: |",
    ]
    lines += [f"| `{c}` | {lo:g} | {hi:g} |" for c, (lo, hi) in s["bounds"].items()]
    lines += ["", "## Schema", "", "| column | dtype | unit | description |", "| --- | --- | --- | --- |"]
    lines += [f"| `{c['name']}` | {c['dtype']} | {c['unit']} | {c['description']} |" for c in card["schema"]]
    lines += ["", "## Runs", "", "| started | backend | workers | device | rows computed | seconds | designs/s |",
              "| --- | --- | ---: | --- | ---: | ---: | ---: |"]
    for r in card["runs"]:
        lines.append(f"| {r['started']} | {r['backend']} | {r.get('workers') or ''} | {r['device']} | "
                     f"{r['rows_computed']} | {r['seconds']:.1f} | {r['rate']:.0f} |")
    lines += ["", "## Package versions", ""]
    lines += [f"- {k}: {v}" for k, v in card["package_versions"].items()]
    return "\n".join(lines) + "\n"


def _write_card(out_dir: Path, card: dict[str, Any]) -> None:
    atomic_write_text(out_dir / CARD_NAME, json.dumps(card, indent=2) + "\n")
    atomic_write_text(out_dir / README_NAME, _readme(card))


def _diff_settings(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    keys = sorted(set(old) | set(new))
    return [f"{k}: stored {json.dumps(old.get(k))}, asked {json.dumps(new.get(k))}"
            for k in keys if old.get(k) != new.get(k)]


# ============================================================================ driver
@dataclass(frozen=True)
class DatasetSummary:
    """What ``make_dataset`` did: rows in the dataset, chunks computed now and skipped
    (already on disk), wall time of this call and its rate (rows computed / seconds), and the
    CPU time spent computing chunks (this process for the local backend; the sum over the
    tasks on Ray), which, unlike the wall time, hardly moves with the load of a shared machine."""

    out_dir: Path
    rows: int
    chunks_computed: int
    chunks_skipped: int
    seconds: float
    rate: float
    backend: str
    cpu_seconds: float = 0.0


ChunkCallback = Callable[[int, int], None]


def _resolve_device(name: str) -> torch.device:
    from wingbo._util.devices import resolve_device

    return resolve_device(name)


def make_dataset(config: DatasetConfig, out_dir: str | os.PathLike, backend: str = "local",
                 address: str | None = None, workers: int | None = None, progress: bool = True,
                 threads: int | None = 1, on_chunk: ChunkCallback | None = None) -> DatasetSummary:
    """Generate (or resume) the dataset of ``config`` in ``out_dir``.

    Args:
        config: the settings (rows are a function of them alone).
        out_dir: the dataset folder (created; must be empty, or a dataset with the same settings).
        backend: ``"local"`` (this process) or ``"ray"``.
        address: Ray cluster address (``ray.init(address=...)``); None starts a local cluster
            with ``workers`` CPUs (or reuses one already initialised in this process).
        workers: Ray only: tasks in flight at a time (default: the cluster's CPUs).
        progress: show a tqdm bar (designs/s and ETA) on stderr.
        threads: local only: torch intra-op threads while computing (default 1; None leaves
            torch's setting). One thread is the robust choice: on a machine whose cores are
            shared, torch's intra-op threads slowed the evaluator ~10x (measured); use the Ray
            backend with several workers to use several cores. Ray tasks use 1 thread each.
            Values do not depend on it.
        on_chunk: called in the driver as ``on_chunk(chunk_index, rows)`` after each part is
            on disk (a hook for tests and monitors; an exception stops the run, like a kill).

    Returns a ``DatasetSummary``. Raises ``DatasetError`` for a folder with other settings,
    a missing Ray, an unusable device.
    """
    if backend not in ("local", "ray"):
        raise ConfigError(f"unknown backend {backend!r}; use 'local' or 'ray'")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if threads is not None and threads < 1:
        raise ConfigError(f"--threads must be >= 1, got {threads}")
    device = _resolve_device(config.device)
    try:
        identity = config.identity()
    except DesignError as exc:
        raise ConfigError(f"bounds: {exc}") from None
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)

    runs: list[dict] = []
    created = utc_now_iso()
    card_path = out / CARD_NAME
    if card_path.exists():
        old = read_card(out)
        diffs = _diff_settings(old.get("settings", {}), identity)
        if diffs:
            raise DatasetError(f"{out} holds a dataset with other settings ({'; '.join(diffs)}); "
                               "use another --out folder, or delete this one to start again")
        runs, created = list(old.get("runs", [])), old.get("created", created)
    else:
        foreign = [p.name for p in out.iterdir() if not p.name.startswith(".")]
        if foreign:
            raise DatasetError(f"{out}: the folder is not empty and holds no {CARD_NAME} "
                               f"(found {', '.join(sorted(foreign)[:3])}{', ...' if len(foreign) > 3 else ''}); "
                               "give an empty or new folder")
    # leftovers of a killed run: our temporary files (never valid data)
    for pattern in (".part-*.tmp", f".{CARD_NAME}.*.tmp", f".{README_NAME}.*.tmp"):
        for p in out.glob(pattern):
            try:
                p.unlink()
            except OSError:
                pass
    todo = [k for k in range(config.n_chunks)
            if not ((out / _part_name(k)).exists() and _part_is_valid(config, out / _part_name(k), k))]
    done_rows = config.n - sum(config.chunk_range(k)[1] - config.chunk_range(k)[0] for k in todo)
    _write_card(out, _card(config, "running", done_rows, runs, created))

    started, t0 = utc_now_iso(), time.perf_counter()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=config.n, initial=done_rows, unit="design", unit_scale=True, smoothing=0.05,
                   desc=f"dataset {out.name}", dynamic_ncols=True, file=sys.stderr)
    rows_now = 0
    cpu_seconds = 0.0
    pause = PausePoint(out.name)  # the documented test hook (wingbo._util.pause): counts written chunks

    def finished(k: int, rows: int, cpu: float) -> None:
        nonlocal rows_now, cpu_seconds
        rows_now += rows
        cpu_seconds += cpu
        if bar is not None:
            bar.update(rows)
        if on_chunk is not None:
            on_chunk(k, rows)
        pause.step(1)

    status = "incomplete"
    try:
        if todo:
            if backend == "local":
                _run_local(config, out, todo, device, threads, finished)
            else:
                workers = _run_ray(config, out, todo, address, workers, finished)
        status = "complete"
    finally:
        if bar is not None:
            bar.close()
        seconds = time.perf_counter() - t0
        if rows_now:
            runs.append({"started": started, "backend": backend, "workers": workers if backend == "ray" else None,
                         "threads": 1 if backend == "ray" else (threads or torch.get_num_threads()),
                         "device": str(device), "host": socket.gethostname(), "rows_computed": rows_now,
                         "seconds": round(seconds, 3), "rate": rows_now / seconds if seconds > 0 else 0.0,
                         "cpu_seconds": round(cpu_seconds, 3), "status": status})
        on_disk = done_rows + rows_now
        _write_card(out, _card(config, status if on_disk == config.n else "incomplete", on_disk, runs, created))
    return DatasetSummary(out, config.n, len(todo), config.n_chunks - len(todo), seconds,
                          rows_now / seconds if seconds > 0 else 0.0, backend, cpu_seconds)


def _run_local(config: DatasetConfig, out: Path, todo: Sequence[int], device: torch.device,
               threads: int | None, finished: Callable[[int, int, float], None]) -> None:
    with torch_threads(threads):
        problem = config.build_problem(device)
        for k in todo:
            t, c = time.perf_counter(), time.process_time()
            table = compute_chunk(config, k, problem)
            write_part(config, out, k, table, time.perf_counter() - t, str(device))
            finished(k, table.num_rows, time.process_time() - c)
            del table


# ------------------------------------------------------------------ Ray
_WORKER_PROBLEMS: dict[tuple[str, str], HoverProblem] = {}


def _ray_chunk_task(config: DatasetConfig, k: int, out_dir: str) -> tuple[int, int, str, float, float]:
    """One Ray task: evaluate chunk ``k`` with one thread and write its part (atomically).
    Returns (chunk, rows, host, seconds, cpu seconds)."""
    from wingbo._util.malloc_tuning import tune_malloc

    tune_malloc()  # as the wingbo command does
    torch.set_num_threads(1)
    t, c = time.perf_counter(), time.process_time()
    device = "cuda" if config.device.startswith("cuda") else "cpu"  # Ray sets CUDA_VISIBLE_DEVICES
    key = (config.settings_hash(), device)
    if key not in _WORKER_PROBLEMS:
        _WORKER_PROBLEMS.clear()
        _WORKER_PROBLEMS[key] = config.build_problem(device)
    table = compute_chunk(config, k, _WORKER_PROBLEMS[key])
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    write_part(config, out_dir, k, table, time.perf_counter() - t, device)
    return k, table.num_rows, socket.gethostname(), time.perf_counter() - t, time.process_time() - c


def _run_ray(config: DatasetConfig, out: Path, todo: Sequence[int], address: str | None,
             workers: int | None, finished: Callable[[int, int, float], None]) -> int:
    from wingbo.parallel.ray import init_ray

    ray, started_here = init_ray(address, workers)
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        in_flight_max = workers or max(1, cpus)
        options: dict[str, Any] = {"num_cpus": 1, "max_retries": 2}
        if config.device.startswith("cuda"):
            options["num_gpus"] = 1
        task = ray.remote(_ray_chunk_task).options(**options)
        out_abs = str(out.resolve())
        pending: dict[Any, int] = {}
        queue = list(todo)
        try:
            while queue or pending:
                while queue and len(pending) < in_flight_max:
                    k = queue.pop(0)
                    pending[task.remote(config, k, out_abs)] = k
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    k = pending.pop(ref)
                    try:
                        _, rows, host, _secs, cpu = ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        cause = getattr(exc, "cause", None) or exc
                        raise EvaluationError(f"chunk {k} failed on the Ray cluster: {type(cause).__name__}: "
                                           f"{first_line(cause, '')}") from None
                    part = out / _part_name(k)
                    if not part.exists():
                        raise EvaluationError(
                            f"chunk {k} was written by a worker on {host} but {part} is not visible here: on a "
                            "multi-node cluster the --out folder must be on storage shared by all nodes")
                    finished(k, rows, cpu)
        finally:
            for ref in pending:  # stop what is still queued or running (parts are atomic either way)
                ray.cancel(ref)
        return in_flight_max
    finally:
        if started_here:
            ray.shutdown()


# ============================================================================ reading
def read_dataset(out_dir: str | os.PathLike, columns: Sequence[str] | None = None,
                 allow_incomplete: bool = False, as_arrow: bool = False):
    """Read a dataset -> ``pandas.DataFrame`` ordered by ``design_index`` (or an Arrow
    table with ``as_arrow``). ``columns``: a subset to read (``design_index`` is always
    included). An incomplete dataset raises ``DatasetError`` unless ``allow_incomplete``
    (then the parts on disk are read)."""
    out = Path(out_dir)
    card = read_card(out)
    if card.get("status") != "complete" and not allow_incomplete:
        raise DatasetError(f"{out}: the dataset is incomplete ({card.get('rows')} of "
                           f"{card['settings']['n']} rows); rerun the same command to resume it")
    parts = sorted(out.glob("part-*.parquet"))
    cols = None if columns is None else ["design_index"] + [c for c in columns if c != "design_index"]
    tables = [pq.read_table(p, columns=cols) for p in parts]
    if tables:
        table = pa.concat_tables(tables)
    else:
        table = pa.schema([]).empty_table()
    table = table.replace_schema_metadata(None)
    if table.num_rows:
        idx = table.column("design_index").to_numpy()
        if np.any(np.diff(idx) <= 0):
            table = table.take(pa.array(np.argsort(idx, kind="stable")))
    return table if as_arrow else table.to_pandas()
