"""bo's "mean constraint" infill (``constraint_infill = "mean"``, egobox's default strategy): once a
feasible point is known, log EI of the objective alone, maximised subject to each modelled slack's
posterior mean >= 0 (``acquisition.posterior_mean_slacks`` as ``optimize_acquisition``'s ``hard``)."""

from __future__ import annotations

import json

import pytest
import torch

from tests.optim.test_bo import FAST
from tests.optim.test_bo_exploit import _quadratic
from wingbo.optim.bo import BOConfig
from wingbo.optim.bo.acquisition import posterior_mean_slacks
from wingbo.optim.registry import make_optimizer
from wingbo.records import read_run
from wingbo.runner import run


def test_constraint_infill_is_validated_and_off_by_default():
    with pytest.raises(ValueError, match=r"constraint_infill must be one of \('probability', 'mean'\), got 'pof'"):
        BOConfig(constraint_infill="pof")
    assert BOConfig().constraint_infill == "probability"


def _run(tmp_path, monkeypatch, n: int, **options):
    """A bo run on the quadratic (one modelled constraint) with every ``optimize_acquisition`` call
    recorded as (acquisition, its hard constraints, the returned point), and the run's BO ask
    infos."""
    import wingbo.optim.bo.optimizer as bo_module

    problem = _quadratic()
    opt = make_optimizer("bo", problem, seed=0, n_init=8, **FAST, **options)
    real, calls = bo_module.optimize_acquisition, []

    def recording(acq, lb, ub, starts, seed, avoid, observed, cfg, hard=()):
        x, val = real(acq, lb, ub, starts, seed, avoid, observed, cfg, hard)
        calls.append((acq, list(hard), x))
        return x, val

    monkeypatch.setattr(bo_module, "optimize_acquisition", recording)
    run(problem, opt, n, tmp_path / "r", progress=False, fsync=False)
    df = read_run(tmp_path / "r")
    return calls, [json.loads(a) for a, phase in zip(df["ask_info"], df["phase"]) if phase != "init"]


@pytest.mark.slow  # a short bo run
def test_the_proposals_satisfy_the_predicted_constraint(tmp_path, monkeypatch):
    calls, infos = _run(tmp_path, monkeypatch, 16, constraint_infill="mean", exploit_every=0)
    acq_infos = [i for i in infos if i.get("step", "acquisition") == "acquisition" and i["phase"] != "feasibility"]
    assert acq_infos and all(i["infill"] == "mean" for i in acq_infos)
    mean_calls = [c for c in calls if c[1]]  # the quadratic has no known constraint: hard = the mean slack
    assert len(mean_calls) == len(acq_infos)
    for _, hard, x in mean_calls:
        assert len(hard) == 1 and x is not None
        with torch.no_grad():
            assert float(hard[0](x.unsqueeze(0))) >= 0.0
    # the feasibility asks (none feasible yet) keep the probability of feasibility: no hard constraint
    assert all(not c[1] for c in calls[: len(calls) - len(mean_calls)])


@pytest.mark.slow
def test_with_no_candidate_predicted_feasible_the_ask_falls_back_to_the_probability(tmp_path, monkeypatch):
    import wingbo.optim.bo.optimizer as bo_module

    nowhere = [lambda X: -torch.ones(X.shape[:-1], dtype=X.dtype)]
    monkeypatch.setattr(bo_module, "posterior_mean_slacks", lambda model, n: nowhere)
    calls, infos = _run(tmp_path, monkeypatch, 14, constraint_infill="mean", exploit_every=0)
    tried = [i for i in infos if "infill" in i]
    assert tried and {i["infill"] for i in tried} == {"probability (no candidate predicted feasible)"}
    assert all("fallback" not in i for i in tried)  # the probability's maximiser, not a Sobol point
    # each such ask: the mean-constrained try (no point) and then the unconstrained one
    pairs = [(calls[k], calls[k + 1]) for k in range(len(calls) - 1) if calls[k][1]]
    assert len(pairs) == len(tried) and all(a[2] is None and not b[1] and b[2] is not None for a, b in pairs)


def test_posterior_mean_slacks_are_the_gps_mean_outputs():
    from wingbo.optim.bo.model import fit_gp

    torch.manual_seed(0)
    X = torch.rand(12, 3, dtype=torch.float64)
    Y = torch.stack([X.sum(-1), 1.0 - X[:, 0] - X[:, 1], X[:, 2] - 0.3], -1)
    model = fit_gp(X, Y, BOConfig(fit_maxiter=40))
    fns = posterior_mean_slacks(model, 2)
    assert len(fns) == 2
    T = torch.rand(5, 3, dtype=torch.float64)
    with torch.no_grad():
        mean = model.posterior(T).mean  # 5 x 3
        for j, fn in enumerate(fns, start=1):
            torch.testing.assert_close(fn(T), mean[:, j], rtol=1e-8, atol=1e-10)
            # any leading shape: b x q x d -> b x q
            torch.testing.assert_close(fn(T.reshape(5, 1, 3)), mean[:, j].reshape(5, 1), rtol=1e-8, atol=1e-10)
    # differentiable in X (SLSQP takes its gradients)
    x = T[:1].clone().requires_grad_(True)
    fns[0](x).sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()
