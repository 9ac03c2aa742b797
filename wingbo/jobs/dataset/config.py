"""``DatasetConfig``: everything that determines the rows of a dataset.

A dataset is a ``HoverSpec`` (the problem: mass, Re limit, box and sub-box, quadrature,
dtype, device, compile, penalties, constants) plus the dataset's own settings (how many
designs, which sampler and seed, how they are chunked and batched, and which extra columns).
``identity()`` is what a resume must match; ``settings_hash()`` is its short hash, stored in
the card and in every part.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, Mapping

import numpy as np

from wingbo.errors import ConfigError
from wingbo.problems.hover_spec import HoverSpec

__all__ = ["DatasetConfig", "FORMAT_VERSION", "SAMPLERS", "DEFAULT_CHUNK_SIZE", "DEFAULT_BATCH_SIZE",
           "default_chunk_size", "default_out_dir"]

#: the dataset format this code writes and reads (2: unit-cube columns ``u0 .. u7``, the
#: problem stored as a ``HoverSpec`` identity; 1 had ``u_<name>`` columns and flat problem fields)
FORMAT_VERSION = 2
SAMPLERS = ("sobol", "lhs", "uniform")
MAX_SOBOL = 2**30  # scipy's Sobol engine holds 2^30 points
DEFAULT_CHUNK_SIZE = 65536
DEFAULT_BATCH_SIZE = 4096

Sampler = Literal["sobol", "lhs", "uniform"]


@dataclass(frozen=True)
class DatasetConfig:
    """The settings of a dataset (frozen; validated on construction, ``ConfigError`` naming the field).

    Attributes:
        n: number of designs (rows).
        sampler: ``"sobol"`` (scrambled, Owen), ``"lhs"`` (Latin hypercube of all n) or
            ``"uniform"`` (independent uniform); see ``wingbo.jobs.dataset.sampling``.
        seed: the sampler's seed.
        chunk_size: rows per part (and per task on Ray).
        batch_size: rows per evaluator call inside a chunk (bounds the working memory:
            about 30 kB per row in float64, a few times more with gradients).
        histories: samples per period of the time-history list columns (t_k = k T / N,
            k = 0..N-1), or None for none.
        gradients: add d(lift_g)/dx and d(power_w)/dx for the 8 inputs (autograd).
        problem: the hover problem (``HoverSpec``): its box (``space``, ``sigma``, ``bounds``)
            is the sampled box; its ``device`` is *not* part of the settings (a dataset may be
            resumed on another device; each part records where it was computed); ``compile``
            is (compiled kernels round differently in the last bits). A mapping is read with
            ``HoverSpec.from_dict``.
    """

    n: int = 100_000
    sampler: Sampler = "sobol"
    seed: int = 0
    chunk_size: int = DEFAULT_CHUNK_SIZE
    batch_size: int = DEFAULT_BATCH_SIZE
    histories: int | None = None
    gradients: bool = False
    problem: HoverSpec = field(default_factory=HoverSpec)

    def __post_init__(self) -> None:
        def _int(name: str, value: Any, lo: int) -> None:
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
                raise ConfigError(f"{name} must be an integer >= {lo}, got {value!r}")

        _int("n", self.n, 1)
        _int("seed", self.seed, 0)
        _int("chunk_size", self.chunk_size, 1)
        _int("batch_size", self.batch_size, 1)
        if self.sampler not in SAMPLERS:
            raise ConfigError(f"sampler must be one of {', '.join(SAMPLERS)}, got {self.sampler!r}")
        if self.sampler == "sobol" and self.n > MAX_SOBOL:
            raise ConfigError(f"the Sobol sampler holds at most 2^30 = {MAX_SOBOL} points, got n = {self.n}")
        if self.histories is not None:
            _int("histories", self.histories, 2)
        if not isinstance(self.gradients, bool):
            raise ConfigError(f"gradients must be true or false, got {self.gradients!r}")
        if isinstance(self.problem, Mapping):
            object.__setattr__(self, "problem", HoverSpec.from_dict(self.problem, source="problem"))
        if not isinstance(self.problem, HoverSpec):
            raise ConfigError(f"problem must be a HoverSpec, got {type(self.problem).__name__}")

    # ------------------------------------------------------------------ chunks
    @property
    def n_chunks(self) -> int:
        return -(-self.n // self.chunk_size)

    def chunk_range(self, k: int) -> tuple[int, int]:
        """Row range ``[start, stop)`` of chunk ``k``."""
        if not 0 <= k < self.n_chunks:
            raise IndexError(f"chunk {k} out of range 0..{self.n_chunks - 1}")
        start = k * self.chunk_size
        return start, min(self.n, start + self.chunk_size)

    # ------------------------------------------------------------------ what it builds
    def build_space(self):
        """The sampled box (``ParameterSpace``, display units): the problem's box, sub-box included."""
        return self.problem.parameter_space()

    def optimisation_box(self):
        """The problem's box without the ``bounds`` overrides (what an optimiser of the same
        ``space`` searches)."""
        return replace(self.problem, bounds=()).parameter_space()

    def outside_optimisation_box(self) -> list[tuple[str, tuple[float, float], tuple[float, float]]]:
        """The variables whose sampled range reaches outside the optimisation box:
        ``[(column, (lower, upper) sampled, (lower, upper) of the box), ...]`` (empty when the
        sampled box lies inside it)."""
        out = []
        for p, b in zip(self.build_space().parameters, self.optimisation_box().parameters):
            if p.lower < b.lower or p.upper > b.upper:
                out.append((p.column, (p.lower, p.upper), (b.lower, b.upper)))
        return out

    def build_problem(self, device: str | None = None):
        """The ``HoverProblem`` (on ``device``, default ``problem.device``)."""
        return self.problem.build(None if device is None else str(device))

    # ------------------------------------------------------------------ identity
    def identity(self) -> dict[str, Any]:
        """The settings that determine the rows (JSON values): a resume must match them. The
        problem is its ``HoverSpec.identity()``; ``bounds`` is the resolved sampled box
        ``{column: [lower, upper]}`` (derived from the problem; stored for readers)."""
        return {
            "format_version": FORMAT_VERSION,
            "n": int(self.n), "sampler": self.sampler, "seed": int(self.seed),
            "chunk_size": int(self.chunk_size), "batch_size": int(self.batch_size),
            "histories": None if self.histories is None else int(self.histories),
            "gradients": bool(self.gradients),
            "problem": self.problem.identity(),
            "bounds": {p.column: [p.lower, p.upper] for p in self.build_space().parameters},
        }

    def settings_hash(self) -> str:
        text = json.dumps(self.identity(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def default_chunk_size(histories: int | None = None, gradients: bool = False) -> int:
    """A chunk size (a power of 2) that keeps one part's table near <= 128 MB: 65536 rows
    without histories, fewer with them."""
    from wingbo.jobs.dataset.schema import HISTORY_COLUMNS
    from wingbo.problems.hover import OUTPUT_COLUMNS
    from wingbo.space import TABLE1_SPACE

    row_bytes = 8 * (len(TABLE1_SPACE.columns) * (2 + (2 if gradients else 0)) + len(OUTPUT_COLUMNS) + 1)
    if histories:
        row_bytes += 8 * histories * len(HISTORY_COLUMNS)
    rows = max(256, (128 << 20) // row_bytes)
    return int(min(DEFAULT_CHUNK_SIZE, 2 ** int(math.log2(rows))))


def default_out_dir(config: DatasetConfig) -> Path:
    """``data/datasets/<sampler>-<n>-seed<seed>`` (relative to the working directory: the
    git-ignored ``data/`` home of generated data, described in ``data/README.md``)."""
    return Path("data") / "datasets" / f"{config.sampler}-{config.n}-seed{config.seed}"
