"""bo's constrained Thompson sampling (``acquisition = "ts"``, ``acquisition.thompson_point``):
SCBO's candidate perturbation and selection rule, and bo's phases around it."""

from __future__ import annotations

import json

import pytest
import torch

from tests.optim.test_bo import FAST
from tests.optim.test_bo_exploit import _quadratic
from wingbo.optim.bo import BOConfig
from wingbo.optim.bo.acquisition import thompson_point
from wingbo.optim.registry import make_optimizer
from wingbo.records import read_run
from wingbo.runner import run


class _Sampled:
    """A stand-in model whose one posterior "sample" at ``X`` (``n x d``) is a fixed function:
    objective ``sum(x)``, slack ``x0 - offset``; it records the candidates it was shown."""

    def __init__(self, offset: float) -> None:
        self.offset, self.seen = offset, None

    def posterior(self, X):
        self.seen = X.clone()
        Y = torch.stack([X.sum(-1), X[:, 0] - self.offset], -1)
        return type("P", (), {"rsample": lambda _self, shape: Y.expand(*shape, *Y.shape)})()


def test_the_candidates_are_scbo_perturbations_of_the_centre_inside_the_box():
    d, n = 40, 500
    lb, ub = torch.full((d,), 0.2, dtype=torch.float64), torch.full((d,), 0.6, dtype=torch.float64)
    center = torch.full((d,), 0.4, dtype=torch.float64)
    model = _Sampled(offset=-1.0)  # every candidate feasible
    thompson_point(model, lb, ub, center, [1.0], [], [], [], torch.empty(0, d, dtype=torch.float64), 3, n)
    X = model.seen
    assert X.shape == (n, d) and bool(((X >= lb) & (X <= ub)).all())
    moved = (X - center).abs() > 0
    assert bool(moved.any(-1).all())  # at least one coordinate perturbed in each candidate
    # each coordinate perturbed with probability min(1, 20 / d) = 0.5
    assert float(moved.double().mean()) == pytest.approx(0.5, abs=0.03)


def test_it_picks_the_lowest_sampled_objective_among_the_sampled_feasible_candidates():
    d = 3
    lb, ub = torch.zeros(d, dtype=torch.float64), torch.ones(d, dtype=torch.float64)
    model = _Sampled(offset=0.5)
    x, val = thompson_point(model, lb, ub, None, [1.0], [], [], [], torch.empty(0, d, dtype=torch.float64), 0, 256)
    X = model.seen
    ok = X[:, 0] >= 0.5
    assert bool(ok.any()) and not bool(ok.all())
    best = X[ok][torch.argmin(X[ok].sum(-1))]
    assert torch.equal(x, best) and val == pytest.approx(float(best.sum()))
    # a known constraint's exact slack counts as well: x1 <= 0.3
    known = [lambda Z: 0.3 - Z[:, 1]]
    x2, _ = thompson_point(model, lb, ub, None, [1.0], known, [1.0], [], torch.empty(0, d, dtype=torch.float64), 0, 256)
    ok2 = ok & (X[:, 1] <= 0.3)
    assert torch.equal(x2, X[ok2][torch.argmin(X[ok2].sum(-1))])


def test_without_a_sampled_feasible_candidate_it_picks_the_least_violation_and_skips_told_points():
    d = 2
    lb, ub = torch.zeros(d, dtype=torch.float64), torch.ones(d, dtype=torch.float64)
    model = _Sampled(offset=2.0)  # x0 - 2 < 0 everywhere
    x, _ = thompson_point(model, lb, ub, None, [0.5], [], [], [], torch.empty(0, d, dtype=torch.float64), 1, 128)
    X = model.seen
    assert torch.equal(x, X[torch.argmax(X[:, 0])])  # the largest x0: the least violation
    # the same draw with that point told: it is not a candidate any more
    x2, _ = thompson_point(model, lb, ub, None, [0.5], [], [], [], x.reshape(1, d), 1, 128)
    assert not torch.equal(x2, x) and model.seen.shape[0] == 127


def test_ts_is_validated():
    with pytest.raises(ValueError, match=r"^acquisition must be one of \('qlogei', 'qlognei', 'logei', 'ts'\), got 'ucb'$"):
        BOConfig(acquisition="ucb")
    with pytest.raises(ValueError, match=r"^need ts_candidates >= 1, got 0$"):
        BOConfig(acquisition="ts", ts_candidates=0)


@pytest.mark.slow  # two short bo runs
def test_bo_with_ts_samples_the_region_and_keeps_the_other_phases(tmp_path):
    problem = _quadratic()

    def rows(name, **options):
        opt = make_optimizer("bo", problem, seed=0, n_init=8, **FAST, **options)
        run(problem, opt, 24, tmp_path / name, progress=False, fsync=False)
        return read_run(tmp_path / name)

    ts, base = rows("ts", acquisition="ts", ts_candidates=256), rows("logei")
    steps = [json.loads(a).get("step") for a, p in zip(ts.ask_info, ts.phase) if p == "tr"]
    assert steps and set(steps) == {"thompson"}
    # up to its first region ask the run is the default's, point for point (the feasibility phase
    # keeps LogEI's log probability of feasibility)
    first = int((ts.phase == "tr").to_numpy().argmax())
    cols = ["u0", "u1", "u2"]
    assert first >= 8 and (ts[cols].to_numpy()[:first] == base[cols].to_numpy()[:first]).all()
    # and it gets near the constrained optimum (f* = 0.045) within 24 evaluations
    best = ts.objective[ts.feasible].min()
    assert 0.045 <= best < 0.045 + 0.01
    # the same seed gives the same samples
    again = rows("ts2", acquisition="ts", ts_candidates=256)
    assert (again[cols].to_numpy() == ts[cols].to_numpy()).all()
