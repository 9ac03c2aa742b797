"""The source paper's optimiser, replicated: SLHD initial design + Dempster-Shafer mixture
surrogate + CAND candidate search (J. Mueller's 2012 Surrogate Model Toolbox,
``SurrogateModelModule_v1(..., 'MIX_RcKgM' or 'MIX_RcKg', 'CAND', 'SLHD', 30)``), behind the
ask/tell interface.

One iteration (``CandidatePointSampling.m``):

1. Targets: the penalised objective ``F`` of every told point (the problem's own
   ``Outcome.penalized`` where finite, e.g. the hover problem's P51; otherwise the generic
   exterior penalty ``objective + penalty * sum(min(slack, 0)^2)``). Failed rows (and any
   non-finite ``F``) get the worst finite ``F`` observed so far (1.0 if there is none): they
   then count as bad points for the median and, being above it, are clipped to the median
   like every other bad point; they are never the best point. Every ``F`` above the median
   of all ``F`` is replaced by the median before fitting (MATLAB median: the mean of the
   two middle values for an even count). The best point is the lowest *unclipped* ``F``
   (first on ties).
2. The mixture surrogate is refitted (``wingbo.surrogates.mixture``).
3. Candidates: ``1000 d`` perturbations of the best point -- each coordinate perturbed
   with probability ``P = max(0.1, 5/d)`` if ``d > 5`` else 1, by ``sigma * N(0, 1)``, with
   ``sigma`` drawn at random for *each perturbed coordinate of each candidate* from
   ``{0.1, 0.01, 0.001} * (smallest variable range)`` (the toolbox's ``Perturbation.m``
   picks ``sigma_stdev(randperm(3)(1))`` inside its double loop; the three levels never
   change during the run), clipped to the box -- plus ``1000 d`` uniform points in the box.
   ``sigma_mode='per_run'`` instead draws one level per coordinate once per run and keeps
   it (a reading of the spec's wording; not the toolbox).
4. Score ``w * s_scaled + (1 - w) * d_scaled``: ``s_scaled`` the mixture prediction min-max
   scaled over the candidates, ``d_scaled = (maxD - D) / (maxD - minD)`` with ``D`` the
   Euclidean distance to the nearest evaluated point (each is 1 where max = min).
   Candidates with ``D < 1e-6`` are excluded (all new candidates are drawn again if none
   is left). The candidate with the lowest score is proposed.
5. ``w`` cycles ``0, 0.1, ..., 1.0`` (period 11), starting at 0 with the first iteration.

Units: by default the surrogates, the perturbation sigmas, the distances and the
exclusion tolerance all work in the problem's raw (display) units, ``raw_bounds`` (mm, Hz,
deg for the hover problem), exactly as the toolbox worked on the box of its data file.
``space='unit'`` runs the same algorithm on the unit cube instead (a different
algorithm: the RBF and the distance criterion are not scale invariant).

Batches: the paper's method proposes one point per iteration (``q = 1``). ``ask(n)`` with
``n > 1`` after the initial design repeats step 3-5 ``n`` times on the same fitted
surrogate, the weight cycle advancing once per point, and treats the points already
proposed (in this batch and any asked-but-not-told ones) as evaluated for the distance
criterion, so that the batch does not repeat itself.

Randomness: everything comes from ``self.generator``: the SLHD (drawn in the
constructor), the per-run sigma levels (drawn in the constructor, used only with
``sigma_mode='per_run'``), the cross-validation permutation for ``m > 50`` (drawn in
``tell``, stored) and the candidates (drawn in ``ask``). The fitted surrogate is a pure
function of the told data and the stored permutation, so a resumed optimiser refits it
identically.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from wingbo.problems.base import KnownConstraint, Outcome, Problem
from wingbo.optim.base import Optimizer
from wingbo.optim.design import slhd
from wingbo._util.threads import torch_threads
from wingbo.surrogates.mixture import EVIDENCE_MODES, MIXTURES, MixtureConfig, MixtureSurrogate
from wingbo.surrogates.registry import make_surrogate

__all__ = ["CANDOptimizer", "WEIGHT_CYCLE", "perturbation_probability"]

#: the toolbox's weight pattern for the surrogate criterion (period 11)
WEIGHT_CYCLE: tuple[float, ...] = tuple(k / 10 for k in range(11))
#: perturbation scales as fractions of the smallest variable range
SIGMA_LEVELS: tuple[float, ...] = (0.1, 0.01, 0.001)
SPACES = ("raw", "unit")
SIGMA_MODES = ("per_perturbation", "per_run")


def perturbation_probability(d: int) -> float:
    """``max(0.1, 5/d)`` for ``d > 5``, else 1 (toolbox ``CandidatePointSampling.m``)."""
    return max(0.1, 5.0 / d) if d > 5 else 1.0


class CANDOptimizer(Optimizer):
    """SLHD + mixture surrogate (RBF/Kriging[/MARS], Dempster-Shafer weights) + CAND.

    Args:
        dim: number of variables ``d``.
        n_constraints: number of constraint slacks in the outcomes.
        seed: seed of ``self.generator``.
        known_constraints: accepted for the common interface; CAND does not use them (the
            paper's method only sees the penalised objective).
        raw_bounds: ``2 x d`` box in the problem's display units (``Problem.raw_bounds``);
            default the unit cube.
        n_init: size of the SLHD initial design (30 in the paper; ``>= max(d + 3, 2 d)``).
        mixture: ``'MIX_RcKgM'`` (RBF + Kriging + MARS, the paper's text; default) or
            ``'MIX_RcKg'`` (RBF + Kriging: what the toolbox label names).
        corrected_weights: ``False`` reproduces the toolbox's Dempster-Shafer quirks.
        space: ``'raw'`` (default, the toolbox) or ``'unit'`` (see module docstring).
        sigma_mode: ``'per_perturbation'`` (default, the toolbox) or ``'per_run'``.
        evidence: ``'toolbox'`` (default: what the 2012 source does -- its Dempster-Shafer loop
            ``for yy = 2:numberOfModels`` combines only the first K of the four measures,
            correlation + RMSE for two models, + max error for three) or ``'all'`` (the four
            measures, as CAND_BASELINE.md describes it; the source was checked and the
            description is wrong on this point, so the faithful default follows the source).
        n_candidates_per_dim: candidates per group are this times ``d`` (1000).
        penalty: exterior-penalty factor for problems without their own penalised objective.
        tolerance: minimum distance of a candidate to the evaluated points (1e-6).
        max_redraws: candidate sets drawn again at most this often when all are excluded.
        kriging_max_iter: L-BFGS-B iteration limit per batched Kriging fit.
        threads: torch intra-op threads during a CAND step (surrogate fits, predictions,
            distances); default 1 (faster for these small batched problems, and avoids a
            torch/MKL deadlock of batched LU with 2 threads, see
            ``wingbo._util.threads.torch_threads``); ``None`` leaves the global setting.
    """

    name = "cand"

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0,
                 known_constraints: tuple[KnownConstraint, ...] = (), raw_bounds: Tensor | None = None,
                 n_init: int = 30, mixture: str = "MIX_RcKgM", corrected_weights: bool = False,
                 space: str = "raw", sigma_mode: str = "per_perturbation", evidence: str = "toolbox",
                 n_candidates_per_dim: int = 1000, penalty: float = 1000.0, tolerance: float = 1e-6,
                 max_redraws: int = 100, kriging_max_iter: int = 200, threads: int | None = 1) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints)
        if mixture not in MIXTURES:
            raise ValueError(f"unknown mixture {mixture!r}; use one of {sorted(MIXTURES)}")
        if space not in SPACES:
            raise ValueError(f"space must be one of {SPACES}, got {space!r}")
        if sigma_mode not in SIGMA_MODES:
            raise ValueError(f"sigma_mode must be one of {SIGMA_MODES}, got {sigma_mode!r}")
        if evidence not in EVIDENCE_MODES:
            raise ValueError(f"evidence must be one of {EVIDENCE_MODES}, got {evidence!r}")
        if n_init < max(dim + 3, 2 * dim):
            raise ValueError(f"n_init must be >= max(dim + 3, 2 dim) = {max(dim + 3, 2 * dim)} (full-rank "
                             f"SLHD; leave-one-out Kriging with a linear trend), got {n_init}")
        if n_candidates_per_dim < 1 or not (tolerance >= 0) or not (penalty >= 0) or max_redraws < 1:
            raise ValueError("n_candidates_per_dim and max_redraws must be >= 1, tolerance and penalty >= 0")
        if raw_bounds is None:
            raw_bounds = torch.stack([torch.zeros(dim), torch.ones(dim)])
        raw_bounds = torch.as_tensor(raw_bounds, dtype=torch.float64).clone()
        if raw_bounds.shape != (2, dim) or not torch.isfinite(raw_bounds).all():
            raise ValueError(f"raw_bounds must be a finite 2 x {dim} tensor, got shape {tuple(raw_bounds.shape)}")
        if not (raw_bounds[1] > raw_bounds[0]).all():
            bad = int(torch.nonzero(raw_bounds[1] <= raw_bounds[0])[0])
            raise ValueError(f"raw_bounds: need lower < upper, variable {bad} has "
                             f"[{float(raw_bounds[0, bad])}, {float(raw_bounds[1, bad])}]")
        self.raw_bounds = raw_bounds
        self.n_init, self.mixture, self.corrected_weights = int(n_init), mixture, bool(corrected_weights)
        self.space, self.sigma_mode, self.evidence = space, sigma_mode, evidence
        self.n_candidates_per_dim, self.penalty = int(n_candidates_per_dim), float(penalty)
        self.tolerance, self.max_redraws, self.kriging_max_iter = float(tolerance), int(max_redraws), int(kriging_max_iter)
        if threads is not None and threads < 1:
            raise ValueError(f"threads must be >= 1 or None, got {threads}")
        self.threads = threads

        # drawn once, in this order, from the optimiser's own generator
        self.initial_design = slhd(self.n_init, dim, self.generator)
        self.run_sigma_index = torch.randint(0, len(SIGMA_LEVELS), (dim,), generator=self.generator)

        self._init_pos = 0  # initial-design points handed out
        self._cycle = 0  # position in WEIGHT_CYCLE of the next CAND point
        self._cv_perm: Tensor | None = None  # validation-group permutation for m > 50
        self._pending = torch.empty(0, dim, dtype=torch.float64)  # asked, not yet told (unit cube)
        self._fit: MixtureSurrogate | None = None
        self._fit_n = -1

    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "CANDOptimizer":
        """Build for ``problem`` (dimension, constraints and ``raw_bounds`` taken from it)."""
        return cls(problem.dim, problem.n_constraints, seed, problem.known_constraints,
                   raw_bounds=problem.raw_bounds, **options)

    # ------------------------------------------------------------------ geometry
    @property
    def _lower(self) -> Tensor:
        return self.raw_bounds[0] if self.space == "raw" else torch.zeros(self.dim, dtype=torch.float64)

    @property
    def _upper(self) -> Tensor:
        return self.raw_bounds[1] if self.space == "raw" else torch.ones(self.dim, dtype=torch.float64)

    def to_space(self, u: Tensor) -> Tensor:
        """Unit-cube points ``n x d`` -> the working space (raw units by default)."""
        return self._lower + (self._upper - self._lower) * u

    def from_space(self, x: Tensor) -> Tensor:
        """Working-space points ``n x d`` -> the unit cube."""
        return ((x - self._lower) / (self._upper - self._lower)).clamp(0.0, 1.0)

    @property
    def sigma_levels(self) -> Tensor:
        """The three perturbation scales ``{0.1, 0.01, 0.001} * min range`` (working units)."""
        return torch.tensor(SIGMA_LEVELS, dtype=torch.float64) * float((self._upper - self._lower).min())

    @property
    def run_sigmas(self) -> Tensor:
        """``d`` per-coordinate sigmas of ``sigma_mode='per_run'`` (working units)."""
        return self.sigma_levels[self.run_sigma_index]

    # ------------------------------------------------------------------ targets
    def penalized_values(self) -> Tensor:
        """``m`` penalised objective values of the told points (failed -> worst finite)."""
        d = self.data
        pen = d.penalized.clone()
        generic = d.objective.clone()
        if d.m:
            generic = generic + self.penalty * torch.clamp(d.slacks, max=0.0).pow(2).sum(-1)
        F = torch.where(torch.isfinite(pen), pen, generic)
        bad = d.failed | ~torch.isfinite(F)
        worst = F[~bad].max() if (~bad).any() else torch.tensor(1.0, dtype=torch.float64)
        return torch.where(bad, worst, F)

    # ------------------------------------------------------------------ ask / tell
    def _tell(self, u: Tensor, outcome: Outcome) -> None:
        m = len(self.data)
        self._cv_perm = torch.randperm(m, generator=self.generator) if m > 50 else None
        if self._pending.shape[0]:
            told = u.reshape(-1, self.dim)
            close = torch.cdist(self._pending, told, compute_mode="donot_use_mm_for_euclid_dist") <= 1e-12
            self._pending = self._pending[~close.any(dim=1)]

    def _ask(self, n: int) -> Tensor:
        out: list[Tensor] = []
        phases: list[str] = []
        ws: list[float | None] = []
        k_init = min(n, self.n_init - self._init_pos)
        if k_init > 0:
            out.append(self.initial_design[self._init_pos:self._init_pos + k_init])
            self._init_pos += k_init
            phases += ["init"] * k_init
            ws += [None] * k_init
        n_cand = n - k_init
        info: dict[str, Any] = {"mixture": self.mixture}
        if n_cand > 0:
            if len(self.data) < self.dim + 3:
                u = torch.rand(n_cand, self.dim, generator=self.generator, dtype=torch.float64)
                out.append(u)
                phases += ["fallback"] * n_cand
                ws += [None] * n_cand
                info["fallback"] = "uniform"
                info["reason"] = (f"only {len(self.data)} told points; the mixture surrogate needs "
                                  f">= {self.dim + 3} (tell the initial design first)")
            else:
                with torch_threads(self.threads):
                    surrogate = self._surrogate()
                    proposed = [self._pending] + out  # asked-but-untold points count as evaluated
                    chosen: list[Tensor] = []
                    for _ in range(n_cand):
                        w = WEIGHT_CYCLE[self._cycle % len(WEIGHT_CYCLE)]
                        self._cycle += 1
                        x = self._cand_step(surrogate, w, self.to_space(torch.cat(proposed + chosen)))
                        chosen.append(self.from_space(x).reshape(1, self.dim))
                        phases.append("cand")
                        ws.append(w)
                out.append(torch.cat(chosen))
                info["model_weights"] = surrogate.named_weights
        U = torch.cat(out)
        self._pending = torch.cat([self._pending, U])
        info["phase"] = phases[0] if len(set(phases)) == 1 else "+".join(dict.fromkeys(phases))
        info["w"] = ws[0] if n == 1 else ws
        if n > 1:
            info["phases"] = phases
        self.last_ask_info = info
        return U

    # ------------------------------------------------------------------ internals
    def _surrogate(self) -> MixtureSurrogate:
        """The mixture fitted to the current data (cached per number of told points)."""
        m = len(self.data)
        if self._fit is None or self._fit_n != m:
            X = self.to_space(self.data.u)
            F = self.penalized_values()
            med = torch.quantile(F, 0.5)
            y = torch.where(F > med, med, F)
            config = MixtureConfig(mixture=self.mixture, corrected=self.corrected_weights, evidence=self.evidence,
                                   kriging_max_iter=self.kriging_max_iter, threads=self.threads)
            self._fit = make_surrogate("mixture", config).fit(X, y, perm=self._cv_perm if m > 50 else None)
            self._fit_n = m
        return self._fit

    def candidates(self, best: Tensor) -> Tensor:
        """Draw the ``2 x 1000 d`` candidates around ``best`` (working units, ``d``)
        -> ``2000 d x d`` (first group: perturbations, second: uniform)."""
        d, N = self.dim, self.n_candidates_per_dim * self.dim
        lo, hi = self._lower, self._upper
        g = self.generator
        perturb = torch.rand(N, d, generator=g, dtype=torch.float64) < perturbation_probability(d)
        if self.sigma_mode == "per_perturbation":
            level = torch.randint(0, len(SIGMA_LEVELS), (N, d), generator=g)
            sig = self.sigma_levels[level]
        else:
            sig = self.run_sigmas.expand(N, d)
        step = sig * torch.randn(N, d, generator=g, dtype=torch.float64)
        group1 = torch.minimum(torch.maximum(best + torch.where(perturb, step, torch.zeros_like(step)), lo), hi)
        group2 = lo + torch.rand(N, d, generator=g, dtype=torch.float64) * (hi - lo)
        return torch.cat([group1, group2])

    def _cand_step(self, surrogate: MixtureSurrogate, w: float, extra: Tensor) -> Tensor:
        """One CAND selection with weight ``w`` on the surrogate criterion; ``extra``:
        proposed-but-unevaluated points (working units) counted as evaluated. -> ``d``."""
        X = self.to_space(self.data.u)
        F = self.penalized_values()
        best = X[int(torch.argmin(F))]
        sites = torch.cat([X, extra]) if extra.shape[0] else X
        for _ in range(self.max_redraws):
            cand = self.candidates(best)
            dist = torch.cdist(cand, sites, compute_mode="donot_use_mm_for_euclid_dist").min(dim=1).values
            ok = dist >= self.tolerance
            if not ok.any():
                continue
            s = surrogate.predict(cand).mean[:, 0]
            score = w * _scale(s) + (1.0 - w) * _scale_distance(dist)
            score = torch.where(ok, score, torch.full_like(score, math.inf))
            return cand[int(torch.argmin(score))]
        raise RuntimeError(f"CAND: every candidate lay within {self.tolerance} of an evaluated point "
                           f"in {self.max_redraws} draws")

    # ------------------------------------------------------------------ state / config
    def _extra_state(self) -> dict[str, Any]:
        return {"initial_design": self.initial_design.clone(), "run_sigma_index": self.run_sigma_index.clone(),
                "init_pos": self._init_pos, "cycle": self._cycle,
                "cv_perm": None if self._cv_perm is None else self._cv_perm.clone(),
                "pending": self._pending.clone()}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        self.initial_design = state["initial_design"].clone()
        self.run_sigma_index = state["run_sigma_index"].clone()
        self._init_pos, self._cycle = int(state["init_pos"]), int(state["cycle"])
        self._cv_perm = None if state["cv_perm"] is None else state["cv_perm"].clone()
        self._pending = state["pending"].clone()
        self._fit, self._fit_n = None, -1

    def config(self) -> dict[str, Any]:
        return {"name": self.name, "seed": self.seed, "dim": self.dim, "n_constraints": self.n_constraints,
                "method": "SLHD + Dempster-Shafer mixture surrogate + CAND (Mueller 2012 toolbox replica)",
                "mixture": self.mixture, "mixture_models": list(MIXTURES[self.mixture]),
                "corrected_weights": self.corrected_weights, "evidence": self.evidence,
                "n_init": self.n_init, "initial_design": "SLHD", "space": self.space,
                "raw_bounds": self.raw_bounds.tolist(), "sigma_mode": self.sigma_mode,
                "sigma_levels": list(SIGMA_LEVELS), "perturbation_probability": perturbation_probability(self.dim),
                "n_candidates_per_group": self.n_candidates_per_dim * self.dim,
                "weight_cycle": list(WEIGHT_CYCLE), "tolerance": self.tolerance, "penalty": self.penalty,
                "failed_value": "worst finite penalised value", "median_clipping": True,
                "kriging": {"regression": "linear", "correlation": "gauss", "theta_bounds": [0.1, 20.0],
                            "theta0": 1.0, "optimizer": "L-BFGS-B (batched over folds)",
                            "max_iter": self.kriging_max_iter},
                "mars": {"max_funcs": 21, "c": 3.0, "additive": True, "cubic": True},
                "threads": self.threads,
                "q": "1 per iteration (batches repeat the CAND step)"}


def _scale(v: Tensor) -> Tensor:
    """Min-max scale to [0, 1] (all ones where max = min)."""
    lo, hi = v.min(), v.max()
    if hi == lo:
        return torch.ones_like(v)
    return (v - lo) / (hi - lo)


def _scale_distance(dist: Tensor) -> Tensor:
    """``(maxD - D) / (maxD - minD)`` (all ones where max = min)."""
    lo, hi = dist.min(), dist.max()
    if hi == lo:
        return torch.ones_like(dist)
    return (hi - dist) / (hi - lo)
