"""Constrained Bayesian optimisation on BoTorch/GPyTorch (the main method).

``BayesianOptimizer`` (``name = "bo"``) and its gradient-aware variant
``GradientBayesianOptimizer`` (``name = "bo-grad"``), both in ask/tell form.

Model. One batched ``SingleTaskGP`` with independent outputs: the objective (optionally
``log``) and every constraint slack that is not a known closed-form constraint (optionally
``bilog`` = sign(s) log(1 + |s|), which keeps the sign and so the feasible set, and
compresses large margins). Double precision, inputs normalised (``Normalize``), outputs
standardised (``Standardize``), hyperparameters by ``fit_gpytorch_mll``. Failed rows are
imputed with the worst observed values (objective: max, slacks: min).

Acquisition. ``qLogExpectedImprovement`` (default) or ``qLogNoisyExpectedImprovement`` of
the (negated: BoTorch maximises) objective, weighted by the probability of feasibility
through BoTorch's ``constraints=`` callables. Sign convention, converted in one place
(``_botorch_constraints``): our slacks are >= 0 feasible, BoTorch's callables are <= 0
feasible, so each callable is ``-slack / scale``, where ``scale`` is the standard deviation
of that modelled slack over the data: the sigmoid temperature ``eta`` then means "a
fraction of the slack's spread" whatever the slack's units. Known constraints (e.g. the
hover problem's Re, a closed form of the design) are not modelled: their exact slack
enters the acquisition as the same smoothed indicator, ``log sigmoid(slack / (scale
eta))`` added to the log acquisition (``_KnownConstraintWeighted``), and the qLogNEI
baseline keeps only points that satisfy them. While no feasible point is known the
acquisition is the (log) probability of feasibility (``qLogProbabilityOfFeasibility`` plus
the known-constraint terms), maximised over the whole box.

Batches. ``ask(n)`` builds the n points sequentially (greedy): each point is proposed with
the previous ones (and every asked-but-untold point) as ``X_pending``.

Trust region (SCBO-style, ``trust_region=True``). A box centred on the best feasible point,
side ``length`` in the unit cube scaled per dimension by the objective GP's lengthscales
(TuRBO weights, geometric mean 1), clipped to the cube. After each told batch of TR points:
an improvement of the best feasible objective by more than ``tr_success_threshold``
(relative) is a success, anything else a failure; ``tr_success_tol`` successes in a row
double the length (up to ``tr_length_max``), ``tr_failure_tol`` failures halve it; below
``tr_length_min`` the region restarts at ``tr_length_init`` (``tr_restart="reset"``, data
kept) or stays at the minimum (``"hold"``). The acquisition (same as above) is maximised
inside the region.

Robustness. A failed GP fit (Cholesky / NotPSD / ModelFittingError / any error in the fit or
the acquisition) is retried with more jitter (``fit_jitters``); if every try fails the
point is the next point of a Sobol stream, and ``last_ask_info`` says so
(``{"fallback": "sobol", "reason": ...}``).

Determinism and resume. Every BoTorch/GPyTorch step that may touch the global RNG runs
inside ``botorch.utils.sampling.manual_seed(s)`` with ``s`` drawn from ``self.generator``;
QMC samplers and raw candidates are seeded from ``s`` too. The first GP fit starts from the
default hyperparameters; later fits start from the previous fit's (``warm_start``), which
the state keeps, so a refit after ``load_state_dict`` is the same fit. The state is the
told data, the generator, the last hyperparameters, the trust-region counters, the
pending points and (polish) the gradients and chains; the next asks after a round trip
are bit-identical.

Gradient-aware variant (``polish=True``; class ``GradientBayesianOptimizer``,
``wants_gradients = True``). BO as above for the global phase, then a constrained local
polish: SLSQP (``jac=True``) on the evaluator's autograd gradients of the objective (plain,
divided by its value at the start: with log P* SLSQP heads for f -> 0 and stalls) and
slacks, in the unit cube, from the best feasible point. SLSQP runs in ask/tell form by
replay (``wingbo.optim.reference.SLSQPChain``): every told point is memoised with its
gradients, SLSQP is re-run from its start at each ask, and the first untold point it needs
becomes the ask. One forward+backward evaluation is one evaluation and one recorded
sample. When a chain ends, BO resumes; a new chain starts (after ``polish_gap`` more
evaluations) only from a best feasible point that no chain has visited.
"""

from __future__ import annotations

import contextlib
import math
import time
import warnings
from dataclasses import asdict, dataclass
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import Tensor

from wingbo.problems.base import KnownConstraint, Outcome, Problem
from wingbo.sampling import sample_unit, sobol
from wingbo.optim.base import Optimizer
from wingbo.optim.reference import GradientMemo, SLSQPChain, _grad_state, _key, _load_grad_state

__all__ = ["BOConfig", "BayesianOptimizer", "GradientBayesianOptimizer", "GPFitError"]

_ACQUISITIONS = ("qlogei", "qlognei")
_INIT_KINDS = ("sobol", "lhs", "slhd", "uniform")


class GPFitError(RuntimeError):
    """Every attempt to fit the GP (and use it) failed."""


@dataclass(frozen=True)
class BOConfig:
    """Options of ``BayesianOptimizer`` (defaults: the best settings measured on the hover
    benchmark; see the README's "Bayesian optimisation" section).

    acquisition: 'qlogei' or 'qlognei'.
    log_objective: model log(objective) (only while every observed objective is > 0).
    constraint_transform: 'bilog' or 'none' for the modelled slacks.
    use_known_constraints: use the problem's closed-form constraints instead of GPs.
    n_init, init_design: size (None: 2 (d + 1)) and kind ('sobol', 'lhs', 'slhd', 'uniform').
    eta: sigmoid temperature of the feasibility indicators, in units of each slack's std.
    known_eta: the same for the known constraints (None: ``eta``); their slack is exact, so a
        sharper indicator lets the proposals sit closer to an active known constraint.
    mc_samples, num_restarts, raw_samples, acq_maxiter, acq_maxls: acquisition settings
        (L-BFGS-B iterations and line-search steps per iteration of its optimisation).
    fixed_noise: None to infer the GP noise, else a fixed noise variance (in standardised
        units) for a deterministic objective.
    fit_jitters: Cholesky jitters for the retries after a failed fit (cold starts).
    fit_maxiter, warm_fit_maxiter: L-BFGS-B iterations of a cold / warm-started fit.
    refit_every: optimise the hyperparameters at every this-many BO asks; in between the
        GP keeps the last hyperparameters and is only conditioned on the new data (cheaper).
    warm_start: start each fit from the previous fit's hyperparameters (kept in the state,
        so resume stays exact); the first fit and the retries start from the defaults.
    trust_region and tr_*: see the module docs; tr_failure_tol None: ceil(max(4, d) / q).
    tr_local_points: fit the GP on the nearest this-many points to the TR centre (None: all).
    tr_lengthscale_weights: scale the TR's sides by the objective GP's lengthscales (TuRBO);
        False: a cube of side ``length``.
    polish and polish_*: the gradient-aware local phase (see the module docs):
        polish_after: evaluations before the first chain; polish_gap: BO evaluations
        between chains; polish_max_evals: points per chain; polish_ftol, polish_maxiter,
        polish_margin: SLSQP settings (margin: slack >= margin, so the end point is
        strictly feasible); polish_patience: end a chain after this many points without
        a better feasible point.
    exploit_every: every this-many BO asks (0: never) the first point is the GP's own
        constrained optimum instead of an acquisition maximiser: argmin of the posterior mean
        of the objective subject to mean - exploit_beta * std >= 0 for the modelled slacks and
        the exact known constraints, by SLSQP inside the trust region (the whole box
        without one), from the best feasible points. Falls back to the acquisition when the
        model optimum is already a sample. ``last_ask_info["step"]`` says which.
    """

    acquisition: str = "qlogei"
    log_objective: bool = True
    constraint_transform: str = "bilog"
    use_known_constraints: bool = True
    n_init: int | None = None
    init_design: str = "sobol"
    eta: float = 1e-3
    known_eta: float | None = 1e-5
    mc_samples: int = 64
    num_restarts: int = 4
    raw_samples: int = 256
    acq_maxiter: int = 40
    acq_maxls: int = 10
    fixed_noise: float | None = 1e-6
    fit_jitters: tuple[float, ...] = (1e-6, 1e-4)
    fit_maxiter: int = 200
    warm_start: bool = True
    warm_fit_maxiter: int = 30
    refit_every: int = 1
    trust_region: bool = True
    tr_length_init: float = 0.8
    tr_length_min: float = 0.5 ** 7
    tr_length_max: float = 1.6
    tr_success_tol: int = 3
    tr_failure_tol: int | None = None
    tr_success_threshold: float = 1e-3
    tr_restart: str = "reset"
    tr_local_points: int | None = None
    tr_lengthscale_weights: bool = True
    polish: bool = False
    polish_after: int = 0
    polish_gap: int = 10
    polish_max_evals: int = 100
    polish_maxiter: int = 200
    polish_ftol: float = 1e-10
    polish_margin: float = 1e-9
    polish_patience: int | None = 30
    exploit_every: int = 0
    exploit_beta: float = 0.0

    def __post_init__(self) -> None:
        if self.acquisition not in _ACQUISITIONS:
            raise ValueError(f"acquisition must be one of {_ACQUISITIONS}, got {self.acquisition!r}")
        if self.constraint_transform not in ("bilog", "none"):
            raise ValueError(f"constraint_transform must be 'bilog' or 'none', got {self.constraint_transform!r}")
        if self.init_design not in _INIT_KINDS:
            raise ValueError(f"init_design must be one of {_INIT_KINDS}, got {self.init_design!r}")
        if self.n_init is not None and self.n_init < 1:
            raise ValueError(f"n_init must be >= 1 (or None), got {self.n_init}")
        if not self.eta > 0 or (self.known_eta is not None and not self.known_eta > 0):
            raise ValueError(f"eta and known_eta must be > 0, got {self.eta}, {self.known_eta}")
        for name in ("mc_samples", "num_restarts", "raw_samples", "acq_maxiter", "acq_maxls", "fit_maxiter", "warm_fit_maxiter", "refit_every", "tr_success_tol",
                     "polish_max_evals", "polish_maxiter"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.tr_failure_tol is not None and self.tr_failure_tol < 1:
            raise ValueError(f"tr_failure_tol must be >= 1 (or None), got {self.tr_failure_tol}")
        if not (0 < self.tr_length_min <= self.tr_length_init <= self.tr_length_max):
            raise ValueError("need 0 < tr_length_min <= tr_length_init <= tr_length_max")
        if self.tr_restart not in ("reset", "hold"):
            raise ValueError(f"tr_restart must be 'reset' or 'hold', got {self.tr_restart!r}")
        if self.tr_local_points is not None and self.tr_local_points < 4:
            raise ValueError(f"tr_local_points must be >= 4 (or None), got {self.tr_local_points}")
        if self.fixed_noise is not None and not self.fixed_noise > 0:
            raise ValueError(f"fixed_noise must be > 0 (or None), got {self.fixed_noise}")
        if self.polish_after < 0 or self.polish_gap < 0 or self.tr_success_threshold < 0:
            raise ValueError("polish_after, polish_gap and tr_success_threshold must be >= 0")
        if not (self.polish_ftol > 0 and self.polish_margin >= 0):
            raise ValueError("need polish_ftol > 0 and polish_margin >= 0")
        object.__setattr__(self, "fit_jitters", tuple(float(j) for j in self.fit_jitters))


def bilog(y: Tensor) -> Tensor:
    """sign(y) log(1 + |y|): keeps the sign (the feasible set), compresses large margins."""
    return torch.sign(y) * torch.log1p(y.abs())


# ---------------------------------------------------------------------------------------- BoTorch glue
def _botorch_constraints(columns: Sequence[int], scales: Sequence[float]) -> list[Callable[[Tensor], Tensor]]:
    """The one place where our sign convention meets BoTorch's.

    Our slacks: ``s >= 0`` feasible. BoTorch's ``constraints=`` callables: ``c(Y) <= 0``
    feasible. So ``c(Y) = -Y[..., j] / scale_j`` for model output column ``j``; dividing by
    the slack's std makes ``eta`` a fraction of its spread.
    """
    return [(lambda Y, j=int(j), s=float(s): -Y[..., j] / s) for j, s in zip(columns, scales)]


def _known_indicator(X: Tensor, fns: Sequence[Callable[[Tensor], Tensor]], scales: Sequence[float],
                     eta: float) -> Tensor:
    """``sum_q sum_k log sigmoid(slack_k(x_q) / (scale_k eta))`` for ``b x q x d`` X -> ``b``."""
    out = X.new_zeros(X.shape[:-2])
    for fn, s in zip(fns, scales):
        out = out + torch.nn.functional.logsigmoid(fn(X) / (s * eta)).sum(-1)
    return out


def _make_known_weighted(model, base, fns, scales, eta):
    from botorch.acquisition import AcquisitionFunction

    class _KnownConstraintWeighted(AcquisitionFunction):
        """log acquisition + smoothed log indicators of the known (closed-form) constraints."""

        def __init__(self) -> None:
            super().__init__(model=model)
            self.base = base

        def forward(self, X: Tensor) -> Tensor:  # X: b x q x d -> b
            val = self.base(X) if self.base is not None else X.new_zeros(X.shape[:-2])
            return val + _known_indicator(X, fns, scales, eta)

    return _KnownConstraintWeighted()


def _fit_errors() -> tuple[type[BaseException], ...]:
    errs: list[type[BaseException]] = [RuntimeError, ValueError, ArithmeticError]
    try:
        from linear_operator.utils.errors import NotPSDError, NanError

        errs += [NotPSDError, NanError]
    except ImportError:  # pragma: no cover
        pass
    try:
        from botorch.exceptions.errors import ModelFittingError

        errs.append(ModelFittingError)
    except ImportError:  # pragma: no cover
        pass
    return tuple(errs)


# ---------------------------------------------------------------------------------------- optimiser
class BayesianOptimizer(Optimizer):
    """Constrained BO (GP per output, q(Log)EI / qLogNEI x probability of feasibility).

    Args:
        dim, n_constraints, seed, known_constraints: as ``Optimizer``.
        config: a ``BOConfig``; or give its fields as keyword options.

    ``last_ask_info``: ``{"phase": "init" | "feasibility" | "bo" | "tr" | "polish", ...}``
    with ``tr_length``, ``acq_value``, ``fit_attempts``, and ``fallback``/``reason`` when a
    Sobol point replaced a failed proposal.
    """

    name = "bo"

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0,
                 known_constraints: tuple[KnownConstraint, ...] = (), config: BOConfig | None = None,
                 **options: Any) -> None:
        super().__init__(dim, n_constraints, seed, known_constraints)
        if config is not None and options:
            raise TypeError("give either config or options, not both")
        self.cfg = config if config is not None else BOConfig(**options)
        for kc in self.known_constraints:
            if not 0 <= kc.index < n_constraints:
                raise ValueError(f"known constraint index {kc.index} out of range for {n_constraints} constraints")
        self._known = tuple(kc for kc in self.known_constraints if self.cfg.use_known_constraints)
        known_idx = {kc.index for kc in self._known}
        self._modelled = tuple(j for j in range(n_constraints) if j not in known_idx)
        self.n_init = self.cfg.n_init if self.cfg.n_init is not None else 2 * (dim + 1)
        self._init_design: Tensor | None = None
        # trust region
        self._tr_length = self.cfg.tr_length_init
        self._tr_success = 0
        self._tr_failure = 0
        self._tr_restarts = 0
        self._tr_best: float | None = None
        self._last_q = 1
        # bookkeeping
        self._pending: dict[bytes, str] = {}      # asked, not told: key -> phase
        self._n_fallback = 0
        self._fallbacks = 0
        self._hypers: dict[str, Tensor] | None = None
        self._n_bo_asks = 0
        # polish
        self.memo = GradientMemo(dim, n_constraints)
        self._chains: list[dict[str, Any]] = []   # {"x0": tuple, "done": bool, "reason": str, "end": int}
        self._chain_keys: set[bytes] = set()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_problem(cls, problem: Problem, seed: int = 0, **options: Any) -> "BayesianOptimizer":
        """An optimiser for ``problem`` (its dim, constraints and known constraints)."""
        allowed = set(BOConfig.__dataclass_fields__)
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise TypeError(f"{cls.__name__} ({cls.name!r}) got unexpected option(s) {unknown}; "
                            f"its options are {sorted(allowed)}")
        return cls(problem.dim, problem.n_constraints, seed=seed,
                   known_constraints=tuple(problem.known_constraints), **options)

    @property
    def wants_gradients(self) -> bool:  # type: ignore[override]
        return bool(self.cfg.polish)

    def config(self) -> dict[str, Any]:
        cfg = asdict(self.cfg)
        cfg["fit_jitters"] = list(cfg["fit_jitters"])
        return {**super().config(), **cfg, "n_init_resolved": self.n_init,
                "known_constraints_used": [kc.index for kc in self._known]}

    # ------------------------------------------------------------------ ask
    def initial_design(self) -> Tensor:
        """The ``n_init x d`` initial design (deterministic in ``seed``)."""
        if self._init_design is None:
            kind, n, d = self.cfg.init_design, self.n_init, self.dim
            if kind == "slhd":
                from wingbo.optim.design import slhd

                # an SLHD of fewer than 2 (d + 1) points is rarely of full rank: draw that many, keep n
                self._init_design = slhd(max(n, 2 * (d + 1)), d, torch.Generator().manual_seed(self.seed))[:n]
            else:
                self._init_design = sample_unit(kind, n, d, seed=self.seed)
        return self._init_design

    def _ask(self, n: int) -> Tensor:
        self._last_q = n
        points: list[Tensor] = []
        infos: list[dict[str, Any]] = []
        n_init_left = self.n_init - min(self.n_asked, self.n_init)
        if n_init_left > 0:
            k = min(n, n_init_left)
            start = self.n_asked
            points += list(self.initial_design()[start:start + k])
            infos += [{"phase": "init"}] * k
        if self.cfg.polish and len(points) < n:
            p, i = self._polish_points(n - len(points), points)
            points += p
            infos += i
        if len(points) < n:
            p, i = self._bo_points(n - len(points), points)
            points += p
            infos += i
        u = torch.stack(points).reshape(n, self.dim).clamp(0.0, 1.0)
        for row, info in zip(u.numpy(), infos):
            self._pending[_key(row)] = info["phase"]
        self.last_ask_info = infos[0] if n == 1 else {"phase": infos[0]["phase"], "points": infos}
        return u

    def _sobol_point(self) -> Tensor:
        x = sobol(1, self.dim, seed=self.seed, skip=self.n_init + self._n_fallback)[0]
        self._n_fallback += 1
        return x

    # ------------------------------------------------------------------ data for the GP
    def _transformed(self) -> tuple[Tensor, Tensor, bool]:
        """(X ``n x d``, Y ``n x (1 + len(modelled))``, log used) with failed rows imputed."""
        d = self.data
        ok = ~d.failed & torch.isfinite(d.objective)
        if self._modelled:
            ok = ok & torch.isfinite(d.slacks[:, list(self._modelled)]).all(-1)
        obj = d.objective.clone()
        use_log = self.cfg.log_objective and bool((obj[ok] > 0).all())
        if use_log:
            obj = torch.log(obj.clamp(min=1e-300))
        cols = [obj]
        for j in self._modelled:
            s = d.slacks[:, j]
            cols.append(bilog(s) if self.cfg.constraint_transform == "bilog" else s.clone())
        Y = torch.stack(cols, -1)
        if (~ok).any():
            worst = torch.cat([Y[ok, :1].max(0).values, Y[ok, 1:].min(0).values]) if ok.any() else torch.zeros(Y.shape[1], dtype=Y.dtype)
            Y[~ok] = worst
        return d.u.clone(), Y, use_log

    def _known_slacks(self, X: Tensor) -> Tensor:
        """``... x k`` exact slacks of the known constraints."""
        if not self._known:
            return X.new_zeros(X.shape[:-1] + (0,))
        return torch.stack([kc.fn(X) for kc in self._known], -1)

    # ------------------------------------------------------------------ GP fit
    def _fit_model(self, X: Tensor, Y: Tensor, warm: dict[str, Tensor] | None = None, optimise: bool = True):
        """Fit the batched independent-output GP, from ``warm`` hyperparameters when given;
        ``optimise=False`` keeps ``warm`` as they are (overridable: tests force failures here)."""
        from botorch.fit import fit_gpytorch_mll
        from botorch.models import SingleTaskGP
        from botorch.models.transforms import Normalize, Standardize
        from gpytorch.mlls import ExactMarginalLogLikelihood

        kw: dict[str, Any] = {}
        if self.cfg.fixed_noise is not None:
            kw["train_Yvar"] = torch.full_like(Y, self.cfg.fixed_noise) * Y.var(0, keepdim=True).clamp(min=1e-12)
        model = SingleTaskGP(X, Y, input_transform=Normalize(X.shape[-1]),
                             outcome_transform=Standardize(Y.shape[-1]), **kw)
        maxiter = self.cfg.fit_maxiter
        if warm:
            own = model.state_dict()
            if all(k in own and own[k].shape == v.shape for k, v in warm.items()):
                model.load_state_dict(warm, strict=False)
                maxiter = self.cfg.warm_fit_maxiter
            else:
                optimise = True
        else:
            optimise = True
        if optimise:
            mll = ExactMarginalLogLikelihood(model.likelihood, model)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                # warnings (e.g. ABNORMAL line search) keep the parameters reached instead of
                # triggering BoTorch's retries from prior samples (5 fits for one); exceptions still retry
                fit_gpytorch_mll(mll, optimizer_kwargs={"options": {"maxiter": maxiter}},
                                 warning_handler=lambda w: True)
        model.eval()
        return model

    @staticmethod
    def _hyperparameters(model) -> dict[str, Tensor]:
        return {k: v.detach().clone() for k, v in model.state_dict().items()
                if k.startswith(("likelihood.", "covar_module.", "mean_module."))}

    # ------------------------------------------------------------------ BO proposals
    def _bo_points(self, k: int, already: list[Tensor]) -> tuple[list[Tensor], list[dict[str, Any]]]:
        import gpytorch
        from botorch.utils.sampling import manual_seed

        seed = int(torch.randint(0, 2 ** 31 - 1, (1,), generator=self.generator))
        pending = [torch.as_tensor(np.frombuffer(kb, dtype=np.float64).copy()) for kb in self._pending] + list(already)
        n_ok = int((~self.data.failed).sum())
        if n_ok < 2:
            pts = [self._sobol_point() for _ in range(k)]
            return pts, [{"phase": "init", "reason": "too few evaluated points for a GP"}] * k
        errors: list[str] = []
        for attempt, jitter in enumerate((None,) + self.cfg.fit_jitters):
            try:
                ctx = (gpytorch.settings.cholesky_jitter(float_value=jitter, double_value=jitter)
                       if jitter is not None else contextlib.nullcontext())
                with ctx, manual_seed(seed), warnings.catch_warnings(record=True):
                    warnings.simplefilter("ignore")
                    pts, infos = self._propose(k, pending, seed, warm=attempt == 0)
                for info in infos:
                    info["fit_attempts"] = attempt + 1
                    if errors:
                        info["fit_errors"] = errors
                return pts, infos
            except _fit_errors() as exc:  # noqa: PERF203
                errors.append(f"{type(exc).__name__}: {str(exc)[:200]}")
        self._fallbacks += k
        pts = [self._sobol_point() for _ in range(k)]
        reason = errors[-1] if errors else "unknown"
        return pts, [{"phase": "fallback", "fallback": "sobol", "reason": reason, "fit_errors": errors,
                      "fit_attempts": len(errors)}] * k

    def _tr_bounds(self, model, center: Tensor, X: Tensor) -> tuple[Tensor, Tensor]:
        ls = model.covar_module.lengthscale.detach().reshape(-1, self.dim)[0].double()
        tf = model.input_transform
        rng = (tf.ranges.reshape(-1) if hasattr(tf, "ranges") else torch.ones(self.dim, dtype=torch.float64))
        ls = (ls * rng).clamp(min=1e-6)
        w = ls / ls.mean()
        w = w / w.log().mean().exp()
        if not self.cfg.tr_lengthscale_weights:
            w = torch.ones_like(w)
        half = w * self._tr_length / 2.0
        return (center - half).clamp(0.0, 1.0), (center + half).clamp(0.0, 1.0)

    def _propose(self, k: int, pending: list[Tensor], seed: int,
                 warm: bool = True) -> tuple[list[Tensor], list[dict[str, Any]]]:
        from botorch.acquisition import qLogExpectedImprovement, qLogNoisyExpectedImprovement
        from botorch.acquisition.logei import qLogProbabilityOfFeasibility
        from botorch.acquisition.objective import GenericMCObjective
        from botorch.sampling import SobolQMCNormalSampler

        cfg = self.cfg
        X_all, Y_all, use_log = self._transformed()
        feas = self.data.feasible
        best = self.data.best_feasible()
        phase = "feasibility" if best is None else ("tr" if cfg.trust_region else "bo")
        idx = torch.arange(X_all.shape[0])
        center = None
        if best is not None:
            center = X_all[best[0]]
            if phase == "tr" and cfg.tr_local_points is not None and X_all.shape[0] > cfg.tr_local_points:
                idx = torch.argsort((X_all - center).norm(dim=-1))[: cfg.tr_local_points]
        X, Y = X_all[idx], Y_all[idx]
        t_fit = time.perf_counter()
        reuse = warm and self._hypers is not None and self._n_bo_asks % cfg.refit_every != 0
        model = self._fit_model(X, Y, self._hypers if (warm and (cfg.warm_start or reuse)) else None,
                                optimise=not reuse)
        self._hypers = self._hyperparameters(model)
        self._n_bo_asks += 1
        t_fit = time.perf_counter() - t_fit
        m_mod = len(self._modelled)
        scales = [float(Y_all[:, 1 + i].std().clamp(min=1e-12)) for i in range(m_mod)]
        cons = _botorch_constraints(range(1, 1 + m_mod), scales)
        known_fns = [kc.fn for kc in self._known]
        known_scales = []
        if self._known:
            ks = self._known_slacks(X_all)
            known_scales = [float(ks[:, i].std().clamp(min=1e-12)) for i in range(len(self._known))]
        lb = torch.zeros(self.dim, dtype=torch.float64)
        ub = torch.ones(self.dim, dtype=torch.float64)
        if phase == "tr":
            lb, ub = self._tr_bounds(model, center, X)
        extra = []
        if best is not None:
            order = torch.argsort(torch.where(feas, self.data.objective, torch.tensor(float("inf"), dtype=torch.float64)))
            extra = [X_all[i] for i in order[: min(5, int(feas.sum()))].tolist()]
        objective = GenericMCObjective(lambda Yc, X=None: -Yc[..., 0])
        obj_t = Y_all[:, 0]
        out: list[Tensor] = []
        infos: list[dict[str, Any]] = []
        chosen: list[Tensor] = []
        exploit_now = (phase != "feasibility" and cfg.exploit_every > 0
                       and (self._n_bo_asks - 1) % cfg.exploit_every == cfg.exploit_every - 1)
        for j in range(k):
            t_acq = time.perf_counter()
            if j == 0 and exploit_now:
                x = self._exploit_point(model, lb, ub, extra, pending, known_fns)
                if x is not None:
                    info = {"phase": phase, "step": "exploit", "fit_seconds": t_fit,
                            "acq_seconds": time.perf_counter() - t_acq}
                    if phase == "tr":
                        info.update(tr_length=self._tr_length, tr_restarts=self._tr_restarts)
                    chosen.append(x)
                    out.append(x)
                    infos.append(info)
                    continue
            X_pend = torch.stack(pending + chosen) if (pending or chosen) else None
            sampler = SobolQMCNormalSampler(sample_shape=torch.Size([cfg.mc_samples]), seed=seed + j)
            if phase == "feasibility":
                base = (qLogProbabilityOfFeasibility(model, cons, sampler=sampler, X_pending=X_pend, eta=cfg.eta)
                        if cons else None)
            elif cfg.acquisition == "qlogei":
                best_f = float(-obj_t[feas].min())
                base = qLogExpectedImprovement(model, best_f=best_f, sampler=sampler, objective=objective,
                                               constraints=cons or None, eta=cfg.eta, X_pending=X_pend)
            else:
                okb = ~self.data.failed[idx]
                if self._known:
                    okb = okb & (self._known_slacks(X) >= 0).all(-1)
                Xb = X[okb] if okb.any() else X
                base = qLogNoisyExpectedImprovement(model, X_baseline=Xb, sampler=sampler, objective=objective,
                                                    constraints=cons or None, eta=cfg.eta, X_pending=X_pend,
                                                    prune_baseline=True, cache_root=False)
            acq = _make_known_weighted(model, base, known_fns, known_scales,
                                       cfg.known_eta if cfg.known_eta is not None else cfg.eta)
            x, val = self._optimize_acq(acq, lb, ub, extra, seed + 7919 * (j + 1), pending + chosen)
            if x is None:
                x = self._sobol_point()
                info = {"phase": phase, "fallback": "sobol", "reason": "no distinct candidate"}
                self._fallbacks += 1
            else:
                info = {"phase": phase, "acq_value": val}
                if cfg.exploit_every:
                    info["step"] = "acquisition"
            info.update(fit_seconds=t_fit if j == 0 else 0.0, acq_seconds=time.perf_counter() - t_acq)
            if phase == "tr":
                info.update(tr_length=self._tr_length, tr_restarts=self._tr_restarts)
            if not use_log and cfg.log_objective:
                info["log_objective"] = "off (non-positive objective values)"
            chosen.append(x)
            out.append(x)
            infos.append(info)
        return out, infos

    def _exploit_point(self, model, lb: Tensor, ub: Tensor, starts: list[Tensor], avoid: list[Tensor],
                       known_fns: list[Callable[[Tensor], Tensor]]) -> Tensor | None:
        """argmin of the GP mean of the objective s.t. predicted slacks (mean - beta std) >= 0
        and the known constraints, in ``[lb, ub]``, by SLSQP from ``starts`` (or None)."""
        from scipy.optimize import minimize

        beta = self.cfg.exploit_beta
        cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

        def values(x_np: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            kx = _key(x_np)
            if kx not in cache:
                x = torch.as_tensor(np.array(x_np, dtype=np.float64)).reshape(1, -1).requires_grad_(True)
                post = model.posterior(x.unsqueeze(0))
                mean = post.mean.reshape(-1)
                outs = [mean[0]]
                if mean.shape[0] > 1:
                    cons = mean[1:]
                    if beta:
                        cons = cons - beta * post.variance.reshape(-1)[1:].clamp(min=1e-30).sqrt()
                    outs += list(cons)
                outs += [fn(x).reshape(()) - 1e-9 for fn in known_fns]  # exact: keep a hair inside
                vals = torch.stack(outs)
                grads = torch.stack([torch.autograd.grad(o, x, retain_graph=True)[0].reshape(-1) for o in outs])
                cache[kx] = (vals.detach().numpy().astype(np.float64), grads.detach().numpy().astype(np.float64))
            return cache[kx]

        bounds = list(zip(lb.tolist(), ub.tolist()))
        cons = [{"type": "ineq", "fun": lambda x: values(x)[0][1:], "jac": lambda x: values(x)[1][1:]}]
        best: tuple[float, np.ndarray] | None = None
        for s0 in starts[:3]:
            x0 = torch.minimum(torch.maximum(s0, lb), ub).numpy()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    res = minimize(lambda x: (values(x)[0][0], values(x)[1][0]), x0, jac=True, method="SLSQP",
                                   bounds=bounds, constraints=cons if len(values(x0)[0]) > 1 else [],
                                   options={"maxiter": 100, "ftol": 1e-12})
                except (ValueError, RuntimeError, ArithmeticError):
                    continue
            x = np.clip(res.x, lb.numpy(), ub.numpy())
            v, _ = values(x)
            if len(v) > 1 and v[1:].min() < -1e-9:
                continue
            if best is None or v[0] < best[0]:
                best = (float(v[0]), x)
        if best is None:
            return None
        xt = torch.as_tensor(best[1], dtype=torch.float64)
        if any(float((xt - a).abs().max()) <= 1e-7 for a in avoid) or \
                bool((self.data.u - xt).abs().max(-1).values.le(1e-7).any()):
            return None
        return xt

    def _optimize_acq(self, acq, lb: Tensor, ub: Tensor, extra: list[Tensor], seed: int,
                      avoid: list[Tensor]) -> tuple[Tensor | None, float]:
        from botorch.generation.gen import gen_candidates_scipy

        cfg = self.cfg
        engine = torch.quasirandom.SobolEngine(self.dim, scramble=True, seed=seed)
        raw = lb + (ub - lb) * engine.draw(cfg.raw_samples, dtype=torch.float64)
        if extra:
            raw = torch.cat([raw, torch.minimum(torch.maximum(torch.stack(extra), lb), ub)])
        with torch.no_grad():
            vals = torch.cat([acq(chunk.unsqueeze(-2)) for chunk in raw.split(256)])
        vals = torch.where(torch.isfinite(vals), vals, torch.full_like(vals, -float("inf")))
        top = torch.argsort(vals, descending=True)[: cfg.num_restarts]
        ic = raw[top].unsqueeze(-2)
        # ABNORMAL line searches are common and harmless here; BoTorch re-enables its own warnings
        # with simplefilter("always"), so record them (and drop them) instead of filtering
        with warnings.catch_warnings(record=True):
            warnings.simplefilter("ignore")
            cands, cvals = gen_candidates_scipy(ic, acq, lower_bounds=lb, upper_bounds=ub,
                                                options={"maxiter": cfg.acq_maxiter, "maxls": cfg.acq_maxls})
        cands = cands.detach().reshape(-1, self.dim)
        cvals = cvals.detach().reshape(-1)
        # the raw starts compete too (L-BFGS-B can only improve them, but keep them as a safety net)
        allc = torch.cat([cands, raw[top]])
        allv = torch.cat([cvals, vals[top]])
        allv = torch.where(torch.isfinite(allv), allv, torch.full_like(allv, -float("inf")))
        for i in torch.argsort(allv, descending=True).tolist():
            x = allc[i].clamp(0.0, 1.0)
            if not torch.isfinite(allv[i]):
                break
            if all(float((x - a).abs().max()) > 1e-8 for a in avoid) and \
                    not bool((self.data.u - x).abs().max(-1).values.le(1e-10).any()):
                return x, float(allv[i])
        return None, float("nan")

    # ------------------------------------------------------------------ polish (gradient-aware)
    def _chain(self, x0: tuple[float, ...]) -> SLSQPChain:
        c = self.cfg
        # plain (scaled) objective: with log P* SLSQP heads for f -> 0 (P* -> 0) and stalls; measured
        return SLSQPChain(x0, c.polish_maxiter, c.polish_ftol, c.polish_margin, c.polish_max_evals, False,
                          c.polish_patience)

    def _polish_points(self, k: int, already: list[Tensor]) -> tuple[list[Tensor], list[dict[str, Any]]]:
        cfg = self.cfg
        out: list[Tensor] = []
        infos: list[dict[str, Any]] = []
        keys_already = {_key(a.numpy()) for a in already}
        is_pending = lambda x: _key(x) in self._pending or _key(x) in keys_already  # noqa: E731
        for _ in range(k):
            active = [c for c in self._chains if not c["done"]]
            if not active:
                best = self.data.best_feasible()
                last_end = max((c["end"] for c in self._chains), default=None)
                if best is None or self.n_told < cfg.polish_after:
                    break
                if last_end is not None and self.n_told - last_end < cfg.polish_gap:
                    break
                x0 = self.data.u[best[0]].numpy()
                if _key(x0) in self._chain_keys or any(_key(np.asarray(c["x0"])) == _key(x0) for c in self._chains):
                    break
                self._chains.append({"x0": tuple(x0.tolist()), "done": False, "reason": "", "end": -1})
                active = [self._chains[-1]]
            chain = active[0]
            step = self._chain(chain["x0"]).replay(self.memo, is_pending)
            if step.done:
                chain.update(done=True, reason=step.reason, end=self.n_told)
                continue
            if step.x is None:  # blocked by a pending point
                break
            x = torch.as_tensor(step.x, dtype=torch.float64)
            keys_already.add(_key(step.x))
            self._chain_keys.add(_key(step.x))
            out.append(x)
            infos.append({"phase": "polish", "chain": self._chains.index(chain), "chain_points": step.n_points,
                          "chain_best": step.best})
        return out, infos

    # ------------------------------------------------------------------ tell
    def _tell(self, u: Tensor, outcome: Outcome) -> None:
        phases = [self._pending.pop(_key(row), None) for row in u.numpy()]
        if self.cfg.polish:
            self.memo.add(u, outcome)
        best = self.data.best_feasible()
        new_best = None if best is None else best[1]
        if self.cfg.trust_region and new_best is not None:
            if self._tr_best is not None and any(p == "tr" for p in phases):
                thr = self.cfg.tr_success_threshold * abs(self._tr_best)
                if new_best < self._tr_best - thr:
                    self._tr_success += 1
                    self._tr_failure = 0
                else:
                    self._tr_failure += 1
                    self._tr_success = 0
                fail_tol = self.cfg.tr_failure_tol or math.ceil(max(4.0, float(self.dim)) / self._last_q)
                if self._tr_success >= self.cfg.tr_success_tol:
                    self._tr_length = min(2.0 * self._tr_length, self.cfg.tr_length_max)
                    self._tr_success = 0
                elif self._tr_failure >= fail_tol:
                    self._tr_length /= 2.0
                    self._tr_failure = 0
                if self._tr_length < self.cfg.tr_length_min:
                    if self.cfg.tr_restart == "reset":
                        self._tr_length = self.cfg.tr_length_init
                        self._tr_restarts += 1
                    else:
                        self._tr_length = self.cfg.tr_length_min
        self._tr_best = new_best

    # ------------------------------------------------------------------ state
    def _extra_state(self) -> dict[str, Any]:
        st: dict[str, Any] = {
            "tr": {"length": self._tr_length, "success": self._tr_success, "failure": self._tr_failure,
                   "restarts": self._tr_restarts, "best": self._tr_best, "last_q": self._last_q},
            "pending": [(k, v) for k, v in self._pending.items()], "n_fallback": self._n_fallback,
            "fallbacks": self._fallbacks, "hypers": self._hypers, "n_bo_asks": self._n_bo_asks,
            "chains": [dict(c) for c in self._chains], "chain_keys": sorted(self._chain_keys),
        }
        if self.cfg.polish:
            st["grads"] = _grad_state(self.memo, self.data)
        return st

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        tr = state.get("tr", {})
        self._tr_length = float(tr.get("length", self.cfg.tr_length_init))
        self._tr_success, self._tr_failure = int(tr.get("success", 0)), int(tr.get("failure", 0))
        self._tr_restarts = int(tr.get("restarts", 0))
        self._tr_best = tr.get("best")
        self._last_q = int(tr.get("last_q", 1))
        self._pending = {k: v for k, v in state.get("pending", [])}
        self._n_fallback = int(state.get("n_fallback", 0))
        self._fallbacks = int(state.get("fallbacks", 0))
        self._hypers = state.get("hypers")
        self._n_bo_asks = int(state.get("n_bo_asks", 0))
        self._chains = [dict(c) for c in state.get("chains", [])]
        self._chain_keys = set(state.get("chain_keys", []))
        if self.cfg.polish:
            _load_grad_state(self.memo, self.data, state.get("grads"))


class GradientBayesianOptimizer(BayesianOptimizer):
    """BO with a gradient polish (``polish=True``): see the module docs. ``name = "bo-grad"``."""

    name = "bo-grad"

    def __init__(self, dim: int, n_constraints: int = 0, seed: int = 0,
                 known_constraints: tuple[KnownConstraint, ...] = (), config: BOConfig | None = None,
                 **options: Any) -> None:
        if config is None:
            options = {**_GRAD_DEFAULTS, **options}
        super().__init__(dim, n_constraints, seed, known_constraints, config, **options)


#: defaults of the gradient-aware variant (on top of BOConfig's)
_GRAD_DEFAULTS: dict[str, Any] = {"polish": True}
