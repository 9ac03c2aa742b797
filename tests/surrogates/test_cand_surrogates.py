"""Surrogates of the CAND baseline: cubic RBF, DACE Kriging, additive MARS, Dempster-Shafer
mixtures (spec CAND_BASELINE.md, "Surrogates")."""

import math

import pytest
import torch

from wingbo.surrogates import (AdditiveMARS, CubicRBF, MixtureSurrogate, cv_folds, cv_predictions,
                                     ds_weights, error_measures, fit_cubic_rbf, fit_kriging,
                                     predict_cubic_rbf, predict_kriging)
from wingbo.surrogates.kriging import THETA_BOUNDS
from wingbo.surrogates.mars import hinge_cubic
from wingbo.surrogates.mixture import belief_table, dempster_rule

torch.set_num_threads(1)


def _rand(*shape, seed=0):
    return torch.rand(*shape, dtype=torch.float64, generator=torch.Generator().manual_seed(seed))


def _smooth(x):
    return torch.sin(3 * x[..., 0]) + (x[..., 1:] ** 2).sum(-1)


def _linear(x):
    return 1.5 - 2.0 * x[..., 0] + 0.5 * x[..., 1:].sum(-1)


# ---------------------------------------------------------------------- RBF
def test_rbf_interpolates_and_reproduces_linear():
    # raw, unscaled inputs with very different ranges (as in the hover box: mm, Hz, deg)
    X = _rand(25, 3) * torch.tensor([100.0, 30.0, 5.0], dtype=torch.float64)
    y = _smooth(X / 50)
    rbf = CubicRBF.fit(X, y)
    assert (rbf.predict(X) - y).abs().max() < 1e-8 * y.abs().max()
    rbf = CubicRBF.fit(X, _linear(X))
    Xt = _rand(200, 3, seed=1) * torch.tensor([100.0, 30.0, 5.0], dtype=torch.float64)
    assert (rbf.predict(Xt) - _linear(Xt)).abs().max() < 1e-8
    assert rbf.lam.abs().max() < 1e-10  # linear data: the radial part vanishes


def test_rbf_batched_matches_single_and_survives_duplicates():
    X = _rand(4, 12, 2)
    y = _smooth(X)
    lam, gamma = fit_cubic_rbf(X, y)
    for b in range(4):
        l1, g1 = fit_cubic_rbf(X[b], y[b])
        assert torch.allclose(lam[b], l1, atol=1e-9) and torch.allclose(gamma[b], g1, atol=1e-9)
    Xq = _rand(4, 5, 2, seed=3)
    assert predict_cubic_rbf(Xq, X, lam, gamma).shape == (4, 5)
    Xd = torch.cat([X[0], X[0, :1]])  # duplicate site: singular system -> least squares, finite
    yd = torch.cat([y[0], y[0, :1]])
    assert torch.isfinite(CubicRBF.fit(Xd, yd).predict(Xq[0])).all()


# ---------------------------------------------------------------------- Kriging
def test_kriging_interpolates_and_theta_in_bounds():
    X = _rand(30, 3, seed=4) * torch.tensor([100.0, 30.0, 5.0], dtype=torch.float64)
    y = _smooth(X / torch.tensor([100.0, 30.0, 5.0], dtype=torch.float64))
    km = fit_kriging(X, y)
    assert (km.predict(X)[0] - y).abs().max() < 1e-6 * y.abs().max()
    assert (km.theta >= THETA_BOUNDS[0] - 1e-12).all() and (km.theta <= THETA_BOUNDS[1] + 1e-12).all()
    assert math.isclose(float(km.nugget[0]), (10 + 30) * torch.finfo(torch.float64).eps)


def test_kriging_recovers_linear_trend():
    X = _rand(20, 3, seed=5) * 10
    km = fit_kriging(X, _linear(X))
    Xt = _rand(50, 3, seed=6) * 10
    assert (km.predict(Xt)[0] - _linear(Xt)).abs().max() < 1e-6
    assert km.gamma.abs().max() < 1e-6  # all of it is in the regression trend


def test_kriging_mle_improves_on_start_and_batch_matches_single():
    X = _rand(3, 18, 2, seed=7)
    y = _smooth(X * 2)
    batch = fit_kriging(X, y)
    start = fit_kriging(X, y, bounds=(1.0, 1.0))  # theta = 1 everywhere (the DACE start)
    assert torch.allclose(start.theta, torch.ones_like(start.theta))
    assert (batch.objective <= start.objective + 1e-12).all()
    Xq = _rand(3, 10, 2, seed=8)
    pred = predict_kriging(batch, Xq)
    for b in range(3):
        single = fit_kriging(X[b], y[b])
        assert abs(float(single.objective[0]) - float(batch.objective[b])) < 1e-5
        assert torch.allclose(single.predict(Xq[b])[0], pred[b], atol=1e-3)


# ---------------------------------------------------------------------- MARS
def test_mars_recovers_hinge():
    X = _rand(80, 3, seed=9)
    y = 0.5 + 3.0 * torch.clamp(X[:, 0] - 0.4, min=0.0)
    Xt = _rand(300, 3, seed=10)
    yt = 0.5 + 3.0 * torch.clamp(Xt[:, 0] - 0.4, min=0.0)  # range of y: 1.8
    lin = AdditiveMARS.fit(X, y, cubic=False)
    assert {j for j, _, _ in lin.basis} == {0}  # only the active variable
    assert all(abs(t - 0.4) < 0.05 for _, t, _ in lin.basis)  # knot at a data value near 0.4
    assert (lin.predict(Xt) - yt).abs().max() < 0.01
    m = AdditiveMARS.fit(X, y)  # default: piecewise-cubic smoothing of the final model
    assert 1 <= len(m.basis) <= 20 and len(m.coefs) == len(m.basis) + 1
    assert [b[:2] for b in m.basis] == [b[:2] for b in lin.basis]
    assert all(t1 < t < t2 for (_, t, _), t1, t2 in zip(m.basis, m.t1, m.t2))
    err = m.predict(Xt) - yt
    assert err.abs().max() < 0.15 and err.pow(2).mean().sqrt() < 0.05  # the cubic rounds the kink


def test_mars_additive_two_hinges_and_limits():
    X = _rand(120, 4, seed=11)
    y = torch.clamp(X[:, 0] - 0.3, min=0.0) * 2 + torch.clamp(0.6 - X[:, 2], min=0.0) * 4
    m = AdditiveMARS.fit(X, y)
    assert {j for j, _, _ in m.basis} == {0, 2}
    Xt = _rand(300, 4, seed=12)
    yt = torch.clamp(Xt[:, 0] - 0.3, min=0.0) * 2 + torch.clamp(0.6 - Xt[:, 2], min=0.0) * 4
    assert (m.predict(Xt) - yt).pow(2).mean().sqrt() < 0.08
    assert (AdditiveMARS.fit(X, y, cubic=False).predict(Xt) - yt).pow(2).mean().sqrt() < 0.02
    # at most 21 functions in the forward pass: never more than 20 hinges survive
    Xn = _rand(200, 8, seed=13)
    mn = AdditiveMARS.fit(Xn, torch.sin(20 * Xn).sum(-1))
    assert len(mn.basis) <= 20
    # too few points for the end-span rule (2 * endSpan >= n): constant model
    mc = AdditiveMARS.fit(Xn[:15], Xn[:15, 0])
    assert mc.basis == [] and torch.allclose(mc.predict(Xn[:3]), Xn[:15, 0].mean().expand(3))


def test_cubic_hinge_is_c1_and_matches_hinge_outside():
    t1, t, t2 = 0.2, 0.5, 0.7
    x = torch.linspace(0, 1, 2001, dtype=torch.float64)
    for s in (+1, -1):
        h = hinge_cubic(x, t, s, t1, t2, 0.0, 1.0)
        lin = torch.clamp(x - t if s > 0 else t - x, min=0.0)
        outside = (x <= t1) | (x >= t2)
        assert torch.allclose(h[outside], lin[outside], atol=1e-12)
        dh = torch.diff(h) / torch.diff(x)
        assert torch.diff(dh).abs().max() < 0.01  # no kinks (C1)


# ---------------------------------------------------------------------- cross-validation
def test_cv_folds_loo_and_groups():
    assert [f.tolist() for f in cv_folds(5)] == [[0], [1], [2], [3], [4]]
    assert len(cv_folds(50)) == 50  # leave-one-out while m <= 50
    perm = torch.randperm(200, generator=torch.Generator().manual_seed(0))
    folds = cv_folds(200, perm)
    # spec: groups of 10 * (ceil(m / 50) - 1) = 30 for m = 200 -> 6 groups of 30 + 20 left-overs
    assert [len(f) for f in folds] == [30] * 6 + [20]
    assert sorted(torch.cat(folds).tolist()) == list(range(200))
    assert [len(f) for f in cv_folds(51, torch.arange(51))] == [10] * 5 + [1]
    with pytest.raises(ValueError):
        cv_folds(60)


def test_cv_predictions_are_refits_without_the_fold():
    X = _rand(12, 2, seed=14)
    y = _smooth(X)
    cv = cv_predictions(X, y, ("rbf",), cv_folds(12))
    for i in (0, 5, 11):
        keep = [k for k in range(12) if k != i]
        ref = CubicRBF.fit(X[keep], y[keep]).predict(X[i:i + 1])
        assert torch.allclose(cv[i, 0], ref[0], atol=1e-10)


def test_error_measures_definitions():
    y = torch.tensor([0.0, 1.0, 2.0, 3.0], dtype=torch.float64)
    p = torch.stack([y + torch.tensor([0.5, -0.5, 1.0, 0.0], dtype=torch.float64), torch.full((4,), 1.5)], 1)
    meas = error_measures(y, p)
    assert math.isclose(float(meas["rmse"][0]), math.sqrt(0.25 + 0.25 + 1.0))  # sqrt of the SUM
    assert math.isclose(float(meas["mae"][0]), 1.0)
    assert math.isclose(float(meas["mad"][0]), 0.5)  # median of (0.5, 0.5, 1, 0), MATLAB style
    assert math.isnan(float(meas["cc"][1]))  # constant prediction


# ---------------------------------------------------------------------- Dempster-Shafer
def test_dempster_rule_and_belief_table():
    a = [(0b01, 0.6), (0b10, 0.4)]
    b = [(0b01, 0.3), (0b10, 0.7)]
    out = dict(dempster_rule(a, b))
    k = 0.6 * 0.7 + 0.4 * 0.3  # conflict
    assert math.isclose(out[0b01], 0.18 / (1 - k)) and math.isclose(out[0b10], 0.28 / (1 - k))
    table = belief_table([(0b01, 0.2), (0b10, 0.3), (0b11, 0.5)])
    assert [r.mask for r in table] == [0b11, 0b10, 0b01]  # sorted by plausibility
    r1 = next(r for r in table if r.mask == 0b01)
    assert math.isclose(r1.bel, 0.2) and math.isclose(r1.pl, 0.7) and math.isclose(r1.betp, 0.45)
    assert r1.bel <= r1.betp <= r1.pl


def _cv_case(seed, k, noise):
    g = torch.Generator().manual_seed(seed)
    y = torch.randn(30, generator=g, dtype=torch.float64)
    cols = [y + s * torch.randn(30, generator=g, dtype=torch.float64) for s in noise[:k]]
    return y, torch.stack(cols, 1)


@pytest.mark.parametrize("k", [2, 3])
@pytest.mark.parametrize("corrected", [False, True])
@pytest.mark.parametrize("evidence", ["all", "toolbox"])
def test_ds_weights_sum_to_one(k, corrected, evidence):
    for seed in range(5):
        y, p = _cv_case(seed, k, (0.1, 0.5, 1.0))
        w, _ = ds_weights(y, p, corrected=corrected, evidence=evidence)
        assert w.shape == (k,) and (w >= 0).all() and math.isclose(float(w.sum()), 1.0)


def test_two_model_quirk_gives_rbf_at_least_half():
    for seed in range(10):
        # RBF (column 0) much worse than Kriging (column 1)
        y, p = _cv_case(seed, 2, (2.0, 0.05))
        w, _ = ds_weights(y, p)  # faithful: weights sorted by plausibility, applied as [RBF, Kriging]
        assert w[0] >= 0.5
        wc, _ = ds_weights(y, p, corrected=True)  # corrected: the better model gets the larger weight
        assert wc[1] > 0.5 > wc[0]


def test_three_model_weights_follow_accuracy():
    y, p = _cv_case(0, 3, (1.0, 0.05, 0.5))  # Kriging best, then MARS, then RBF
    w, info = ds_weights(y, p)
    assert w[1] > w[2] > w[0]
    assert len(info["stage2"]) == 7  # 3 singletons, 3 pairs, the full set


def test_evidence_modes_differ():
    # a model that is good in correlation/RMSE but has one large outlier (max error) and a
    # poor median error: 'toolbox' (first K measures only) ignores the last measures
    g = torch.Generator().manual_seed(3)
    y = torch.randn(40, generator=g, dtype=torch.float64)
    a = y + 0.3 * torch.randn(40, generator=g, dtype=torch.float64)
    b = y + 0.05 * torch.randn(40, generator=g, dtype=torch.float64)
    b[0] += 5.0
    w_all, _ = ds_weights(y, torch.stack([a, b], 1), corrected=True, evidence="all")
    w_tb, _ = ds_weights(y, torch.stack([a, b], 1), corrected=True, evidence="toolbox")
    assert not torch.allclose(w_all, w_tb)


def test_mixture_surrogate_fits_and_predicts():
    X = _rand(20, 2, seed=15) * torch.tensor([10.0, 2.0], dtype=torch.float64)
    y = _smooth(X / torch.tensor([10.0, 2.0], dtype=torch.float64))
    for name, k in (("MIX_RcKg", 2), ("MIX_RcKgM", 3)):
        ms = MixtureSurrogate(mixture=name).fit(X, y)
        assert ms.weights.shape == (k,) and math.isclose(float(ms.weights.sum()), 1.0)
        Xq = _rand(7, 2, seed=16) * torch.tensor([10.0, 2.0], dtype=torch.float64)
        each = ms.predict_each(Xq)
        assert each.shape == (7, k)
        assert torch.allclose(ms.predict(Xq).mean[:, 0], each @ ms.weights)
    with pytest.raises(ValueError):
        MixtureSurrogate(mixture="MIX_bogus")
