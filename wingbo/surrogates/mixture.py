"""Mixture surrogates with Dempster-Shafer weights (toolbox ``DempsterFor2models.m`` /
``DempsterFor3models.m``, with ``dempster_rule.m``, ``Dempster_belpl.m``,
``model2combi2_3mod.m`` and ``weights_in_combi.m``; J. Mueller 2012).

Mixtures: ``'MIX_RcKg'`` = cubic RBF + Kriging; ``'MIX_RcKgM'`` = cubic RBF + Kriging + MARS.
Model order is fixed: 1 = RBF, 2 = Kriging, 3 = MARS.

Weights (recomputed on every fit):

1. Cross-validation predictions of each model: leave-one-out while ``m <= 50``; for
   ``m > 50`` random validation groups of size ``10 * (ceil(m / 50) - 1)`` taken in the
   order of a random permutation (the last group holds the left-overs).
2. Four measures per model against the targets: Pearson correlation, the square root of
   the *sum* of squared errors, the maximum and the median absolute error.
3. Evidence: correlations shifted by their minimum and divided by the maximum shifted value
   if any is negative, zeros set to 1e-6, normalised; errors as ``(1/e) / sum(1/e)``.
4. Dempster's rule (conflict normalisation ``1 / (1 - K)``) combines the bodies of
   evidence; belief, plausibility and pignistic probability follow.
5. Second stage: mixtures of the cross-validation predictions are formed from the first
   stage (all 2-model subsets and, for three models, the 3-model set), the measures are
   recomputed for pure models and mixtures, combined again over all focal sets, and the
   pignistic probabilities of the singletons, normalised, are the weights.

Faithful quirks (default, ``corrected=False``) of the two-model code:
(a) its second stage scores the mixture ``b * y_rbf + b * y_kriging`` with ``b`` the
    largest first-stage belief (the same coefficient on both models);
(b) its final weights are read off the table sorted by plausibility (rows 2-3) and applied
    in the fixed order [RBF, Kriging], so RBF always gets weight >= 0.5.
And of the three-model code: the final weights are searched for from the third row of
the plausibility-sorted table on (``weights_in_combi``: ``for jj = 3:...``) and only for
the models in the top-plausibility focal set; in practice the two top rows are the full
set and a pair, so this only matters in degenerate ties. ``corrected=True`` forms the
two-model mixture with the normalised pignistic weights, reads every final weight off its
own singleton, and uses all models.

``evidence``: ``'toolbox'`` (the default of ``CANDOptimizer``): the toolbox loop
``for yy = 2:numberOfModels`` combines only the first ``K`` measures (correlation + RMSE
for two models; + max error for three) and never uses the others -- read from the 2012
source (``DempsterFor2models.m``); or ``'all'``: the four measures, as the project's
CAND description states. ``ds_weights`` itself defaults to ``'all'``.

Guards where the toolbox would produce NaN weights (documented deviations): a NaN
correlation (constant predictions) counts as 0; when some but not all errors are exactly
0, the models with zero error share the evidence (the limit of ``1/e``); non-finite
cross-validation predictions are replaced by the mean target; a degenerate final weight
vector (sum 0 or NaN) becomes uniform.

The cross-validation refits are batched across folds for the RBF and Kriging (one batched
solve / one batched likelihood optimisation per training-set size); MARS is refitted fold
by fold (its greedy passes do not batch across folds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import torch
from torch import Tensor

from wingbo._util.threads import torch_threads
from wingbo.errors import ConfigError
from wingbo.surrogates.base import Prediction, Surrogate, SurrogateConfig, check_config_fields
from wingbo.surrogates.kriging import fit_kriging, kriging_from_state, kriging_state, predict_kriging
from wingbo.surrogates.mars import AdditiveMARS, mars_from_state, mars_state
from wingbo.surrogates.rbf import fit_cubic_rbf, predict_cubic_rbf

__all__ = ["MIXTURES", "MixtureConfig", "MixtureSurrogate", "cv_folds", "cv_predictions", "error_measures",
           "ds_weights", "dempster_rule", "belief_table"]

MIXTURES: dict[str, tuple[str, ...]] = {
    "MIX_RcKg": ("rbf", "kriging"),
    "MIX_RcKgM": ("rbf", "kriging", "mars"),
}
EVIDENCE_MODES = ("all", "toolbox")


# ---------------------------------------------------------------------- cross-validation
def cv_folds(m: int, perm: Tensor | None = None) -> list[Tensor]:
    """Validation index sets: ``m`` singletons while ``m <= 50``; otherwise consecutive
    groups of ``10 * (ceil(m / 50) - 1)`` indices of ``perm`` (a permutation of ``0..m-1``,
    required then), the last group holding the left-overs."""
    if m <= 50:
        return [torch.tensor([i]) for i in range(m)]
    if perm is None or perm.numel() != m:
        raise ValueError(f"cv_folds: m={m} > 50 needs a permutation of length {m}")
    g = 10 * (math.ceil(m / 50) - 1)
    return [perm[j * g:(j + 1) * g] for j in range(math.ceil(m / g))]


def cv_predictions(X: Tensor, y: Tensor, models: Sequence[str], folds: Sequence[Tensor],
                   kriging_max_iter: int = 200) -> Tensor:
    """Cross-validation predictions ``m x K`` (column k: model ``models[k]`` refitted
    without each fold and evaluated on it). X: ``m x d``; y: ``m``."""
    m = X.shape[0]
    out = torch.full((m, len(models)), float("nan"), dtype=torch.float64)
    groups: dict[int, list[Tensor]] = {}
    for f in folds:
        groups.setdefault(m - f.numel(), []).append(f)
    for _, fs in groups.items():
        val = torch.stack(fs)  # G x n_val
        mask = torch.ones(len(fs), m, dtype=torch.bool)
        mask[torch.arange(len(fs))[:, None], val] = False
        train = torch.stack([torch.nonzero(row).squeeze(-1) for row in mask])  # G x n_tr
        Xtr, ytr, Xval = X[train], y[train], X[val]
        for k, name in enumerate(models):
            if name == "rbf":
                lam, gamma = fit_cubic_rbf(Xtr, ytr)
                pred = predict_cubic_rbf(Xval, Xtr, lam, gamma)
            elif name == "kriging":
                km = fit_kriging(Xtr, ytr, max_iter=kriging_max_iter)
                pred = predict_kriging(km, Xval)
            elif name == "mars":
                pred = torch.stack([AdditiveMARS.fit(Xtr[g], ytr[g]).predict(Xval[g]) for g in range(len(fs))])
            else:
                raise ValueError(f"unknown model {name!r}")
            out[val.reshape(-1), k] = pred.reshape(-1)
    bad = ~torch.isfinite(out)
    if bad.any():
        out = torch.where(bad, y.mean(), out)
    return out


# ---------------------------------------------------------------------- measures / evidence
def _median(x: Tensor, dim: int = 0) -> Tensor:
    """MATLAB's median (mean of the two middle values for an even count)."""
    return torch.quantile(x, 0.5, dim=dim)


def error_measures(y: Tensor, pred: Tensor) -> dict[str, Tensor]:
    """The four measures of each column of ``pred`` (``m x K``) against ``y`` (``m``):
    ``cc`` Pearson correlation (NaN for a constant column), ``rmse`` sqrt of the *sum* of
    squared errors, ``mae`` maximum absolute error, ``mad`` median absolute error (``K`` each)."""
    e = y[:, None] - pred
    yc = y - y.mean()
    pc = pred - pred.mean(0)
    denom = torch.sqrt((yc ** 2).sum() * (pc ** 2).sum(0))
    cc = torch.where(denom > 0, (yc[:, None] * pc).sum(0) / denom, torch.full_like(denom, float("nan")))
    return {"cc": cc, "rmse": torch.sqrt((e ** 2).sum(0)), "mae": e.abs().max(0).values,
            "mad": _median(e.abs(), dim=0)}


def _cc_evidence(cc: Tensor) -> Tensor:
    if torch.isnan(cc).all():
        return torch.full_like(cc, 1.0 / cc.numel())
    c = torch.nan_to_num(cc, nan=0.0)  # guard: the toolbox would propagate NaN
    if (c < 0).any():
        span = (c - c.min()).max()
        if span == 0:
            return torch.full_like(c, 1.0 / c.numel())
        c = (c - c.min()) / span
    c = torch.where(c == 0, torch.full_like(c, 1e-6), c)
    return c / c.sum()


def _error_evidence(e: Tensor) -> Tensor:
    e = torch.nan_to_num(e, nan=float("inf"))
    if (e == 0).all() or torch.isinf(e).all():
        return torch.full_like(e, 1.0 / e.numel())
    if (e == 0).any():  # guard: the limit of (1/e)/sum(1/e) as some errors -> 0
        z = (e == 0).double()
        return z / z.sum()
    inv = 1.0 / e
    return inv / inv.sum()


def _evidences(meas: dict[str, Tensor]) -> list[Tensor]:
    return [_cc_evidence(meas["cc"]), _error_evidence(meas["rmse"]), _error_evidence(meas["mae"]),
            _error_evidence(meas["mad"])]


# ---------------------------------------------------------------------- Dempster-Shafer
BPA = list[tuple[int, float]]  # focal sets as bit masks (bit k = model k), in discovery order


def dempster_rule(comp: BPA, new: BPA) -> BPA:
    """Dempster's rule of combination of two bodies of evidence (toolbox ``dempster_rule``):
    masses of intersecting pairs are multiplied, summed per intersection (kept in the order
    first met) and normalised by ``1 - K``, ``K`` the mass of empty intersections."""
    conflict = sum(a * b for sa, a in comp for sb, b in new
                   if sa & sb == 0 and not (math.isnan(a) or math.isnan(b)))
    dr = 1.0 - conflict
    out: dict[int, float] = {}
    for sa, a in comp:
        for sb, b in new:
            s = sa & sb
            if s == 0:
                continue
            add = a * b / dr if dr != 0 else float("nan")
            if s in out:
                if not math.isnan(add):
                    out[s] += add
            else:
                out[s] = add
    return list(out.items())


@dataclass(frozen=True)
class BeliefRow:
    """One focal set with its mass, belief, plausibility and pignistic probability."""

    mask: int
    mass: float
    bel: float
    pl: float
    betp: float

    @property
    def members(self) -> tuple[int, ...]:
        return tuple(k for k in range(self.mask.bit_length()) if self.mask >> k & 1)


def belief_table(bpa: BPA) -> list[BeliefRow]:
    """Belief, plausibility and pignistic probability of every focal set (toolbox
    ``Dempster_belpl``), sorted by plausibility, largest first (stable, as ``sortrows``)."""
    rows = []
    for sa, _ in bpa:
        bel = sum(mb for sb, mb in bpa if sb & ~sa == 0)
        pl = sum(mb for sb, mb in bpa if sb & sa)
        betp = sum(mb * bin(sa & sb).count("1") / bin(sb).count("1") for sb, mb in bpa if sb & sa)
        rows.append(BeliefRow(sa, dict(bpa)[sa], bel, pl, betp))
    return sorted(rows, key=lambda r: -r.pl)


def _combine(focal: Sequence[int], evidences: Sequence[Tensor], n_measures: int) -> BPA:
    bpa: BPA = [(s, float(v)) for s, v in zip(focal, evidences[0])]
    for ev in evidences[1:n_measures]:
        bpa = dempster_rule(bpa, [(s, float(v)) for s, v in zip(focal, ev)])
    return bpa


def _pairs(k: int) -> list[tuple[int, ...]]:
    """Focal sets of the second stage beyond the singletons, in toolbox order."""
    if k == 2:
        return [(0, 1)]
    if k == 3:
        return [(0, 1), (0, 2), (1, 2), (0, 1, 2)]
    raise ValueError("Dempster-Shafer weights are defined for 2 or 3 models")


def ds_weights(y: Tensor, pred: Tensor, corrected: bool = False, evidence: str = "all") -> tuple[Tensor, dict[str, Any]]:
    """Dempster-Shafer model weights from cross-validation predictions.

    Args:
        y: ``m`` targets (the median-clipped values the models were fitted to).
        pred: ``m x K`` cross-validation predictions, ``K`` in {2, 3}, columns in the fixed
            order [RBF, Kriging(, MARS)].
        corrected: ``False`` reproduces the toolbox quirks (see module docstring).
        evidence: ``'all'`` combines the four measures; ``'toolbox'`` only the first ``K``.

    Returns:
        ``(weights K, info)``; ``info`` holds the stage-1 masses and the final table.
    """
    if evidence not in EVIDENCE_MODES:
        raise ValueError(f"evidence must be one of {EVIDENCE_MODES}, got {evidence!r}")
    K = pred.shape[1]
    n_meas = 4 if evidence == "all" else K
    singles = [1 << k for k in range(K)]

    # ---- stage 1: singletons only
    meas1 = error_measures(y, pred)
    table1 = belief_table(_combine(singles, _evidences(meas1), n_meas))
    betp1 = torch.tensor([next(r.betp for r in table1 if r.mask == s) for s in singles], dtype=torch.float64)

    # ---- mixtures of the CV predictions
    subsets = _pairs(K)
    mix = []
    for sub in subsets:
        if K == 2 and not corrected:
            b = table1[0].bel  # quirk (a): the top belief on both models
            mix.append(b * pred[:, 0] + b * pred[:, 1])
        else:
            w = betp1[list(sub)]
            w = w / w.sum()
            mix.append((pred[:, list(sub)] * w).sum(-1))
    ymix = torch.stack(mix, dim=1)

    # ---- stage 2: pure models and mixtures
    meas_mix = error_measures(y, ymix)
    meas2 = {k: torch.cat([meas1[k], meas_mix[k]]) for k in meas1}
    focal2 = singles + [sum(1 << i for i in sub) for sub in subsets]
    table2 = belief_table(_combine(focal2, _evidences(meas2), n_meas))

    if corrected:
        w = torch.tensor([next(r.betp for r in table2 if r.mask == s) for s in singles], dtype=torch.float64)
        weights = w / w.sum()
    elif K == 2:
        # quirk (b): rows 2-3 of the plausibility-sorted table, applied as [RBF, Kriging]
        w = torch.tensor([table2[1].betp, table2[2].betp], dtype=torch.float64)
        weights = w / w.sum()
    else:
        members = table2[0].members
        w = torch.zeros(K, dtype=torch.float64)
        for k in members:
            found = [r.betp for r in table2[2:] if r.mask == 1 << k]
            w[k] = found[-1] if found else 0.0
        weights = torch.zeros(K, dtype=torch.float64)
        weights[list(members)] = w[list(members)] / w[list(members)].sum()
    if not torch.isfinite(weights).all() or weights.sum() <= 0:
        weights = torch.full((K,), 1.0 / K, dtype=torch.float64)

    info = {"stage1_betp": betp1.tolist(), "measures": {k: v.tolist() for k, v in meas1.items()},
            "stage2": [(r.members, r.mass, r.bel, r.pl, r.betp) for r in table2]}
    return weights, info


# ---------------------------------------------------------------------- the surrogate
@dataclass(frozen=True)
class MixtureConfig(SurrogateConfig):
    """Settings of ``MixtureSurrogate``.

    mixture: ``'MIX_RcKg'`` or ``'MIX_RcKgM'``; corrected: the corrected weights instead of
    the toolbox quirks; evidence: ``'all'`` or ``'toolbox'`` (see the module docstring);
    kriging_max_iter: L-BFGS-B iteration limit per batched Kriging fit; threads: torch
    threads while fitting and predicting (``None``: leave the global setting; default 1, see
    ``wingbo._util.threads.torch_threads``); seed: draws the validation-group permutation
    when ``m > 50`` and ``fit`` is given none.
    """

    mixture: str = "MIX_RcKgM"
    corrected: bool = False
    evidence: str = "all"
    kriging_max_iter: int = 200
    threads: int | None = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.mixture not in MIXTURES:
            raise ConfigError(f"unknown mixture {self.mixture!r}; use one of {sorted(MIXTURES)}")
        if self.evidence not in EVIDENCE_MODES:
            raise ConfigError(f"evidence must be one of {EVIDENCE_MODES}, got {self.evidence!r}")
        check_config_fields(self, positive_ints=("kriging_max_iter",))
        if self.threads is not None:
            check_config_fields(self, positive_ints=("threads",))


class MixtureSurrogate(Surrogate):
    """Weighted mixture of cubic RBF, Kriging (and MARS), weights by Dempster-Shafer theory
    (the CAND baseline's surrogate), one mixture per target column.

    ``fit(X, Y, perm=...)``: ``perm`` (a permutation of ``0..m-1``) defines the validation
    groups when ``m > 50`` (CAND passes its own, drawn from its generator); without it one is
    drawn from ``config.seed``. Inputs are used as given (CAND fits on raw display units).
    After a fit: ``weights`` (``K``, the first target's), ``named_weights``, ``info``.
    """

    name = "mixture"
    config_class = MixtureConfig
    max_n = 300  # m leave-one-out / grouped refits of three models per fit

    def fit(self, X: Tensor, Y: Tensor, dY: Tensor | None = None, *, perm: Tensor | None = None) -> "MixtureSurrogate":
        self._perm = perm
        return super().fit(X, Y, dY)

    @property
    def models(self) -> tuple[str, ...]:
        return MIXTURES[self.config.mixture]

    def _fit(self, X: Tensor, Y: Tensor, dY: Tensor | None) -> None:
        c = self.config
        X = X.to(torch.float64)
        Y = Y.to(torch.float64)
        m = X.shape[0]
        perm = getattr(self, "_perm", None)
        if m > 50 and perm is None:
            perm = torch.randperm(m, generator=torch.Generator().manual_seed(int(c.seed)))
        self._perm = None
        self._X = X
        self._fits = []
        with torch_threads(c.threads):
            folds = cv_folds(m, perm)
            for j in range(Y.shape[1]):
                y = Y[:, j]
                cv = cv_predictions(X, y, self.models, folds, c.kriging_max_iter)
                weights, info = ds_weights(y, cv, c.corrected, c.evidence)
                rbf = fit_cubic_rbf(X, y)
                krig = fit_kriging(X, y, max_iter=c.kriging_max_iter)
                mars = AdditiveMARS.fit(X, y) if "mars" in self.models else None
                self._fits.append((weights, info, rbf, krig, mars))

    @property
    def weights(self) -> Tensor:
        return self._fits[0][0]

    @property
    def info(self) -> dict[str, Any]:
        return self._fits[0][1]

    @property
    def named_weights(self) -> dict[str, float]:
        return {name: float(w) for name, w in zip(self.models, self.weights)}

    def _fit_info(self) -> dict[str, Any]:
        return {"weights": [dict(zip(self.models, f[0].tolist())) for f in self._fits]}

    def predict_each(self, Xq: Tensor, output: int = 0) -> Tensor:
        """``q x d`` -> ``q x K`` predictions of the individual models (target ``output``)."""
        Xq = torch.as_tensor(Xq, dtype=torch.float64)
        _, _, rbf, krig, mars = self._fits[output]
        with torch_threads(self.config.threads):
            cols = [predict_cubic_rbf(Xq, self._X, *rbf), predict_kriging(krig, Xq)[0]]
            if mars is not None:
                cols.append(mars.predict(Xq))
            return torch.stack(cols, dim=1)

    def _predict(self, X: Tensor) -> Prediction:
        """``sum_k w_k model_k(x)`` per target -> ``q x k``."""
        X = X.to(torch.float64)
        return Prediction(torch.stack([self.predict_each(X, j) @ f[0] for j, f in enumerate(self._fits)], dim=1))

    def _model_state(self) -> dict[str, Any]:
        fits = []
        for weights, info, rbf, krig, mars in self._fits:
            fits.append({"weights": weights, "info": info, "rbf": {"lam": rbf[0], "gamma": rbf[1]},
                         "kriging": kriging_state(krig), "mars": None if mars is None else mars_state(mars)})
        return {"X": self._X, "fits": fits}

    def _load_model_state(self, state: Mapping[str, Any]) -> None:
        self._X = state["X"]
        self._fits = [(f["weights"], f["info"], (f["rbf"]["lam"], f["rbf"]["gamma"]), kriging_from_state(f["kriging"]),
                       None if f["mars"] is None else mars_from_state(f["mars"])) for f in state["fits"]]
