"""bo's whole-box model step (``global_exploit_every``): on every k-th trust-region ask the GP's
constrained mean optimum over the whole search cube, from the incumbent and the lowest-mean
predicted-feasible Sobol points (``BayesianOptimizer._mean_feasible_lowest``)."""

from __future__ import annotations

import json

import pytest
import torch

from tests.optim.test_bo import FAST
from tests.optim.test_bo_exploit import _quadratic
from wingbo.optim.bo import BOConfig
from wingbo.optim.registry import make_optimizer
from wingbo.records import read_run
from wingbo.runner import run


def test_global_exploit_every_must_be_non_negative():
    msg = r"global_exploit_every and global_exploit_after_restarts must be >= 0, got "
    with pytest.raises(ValueError, match=msg + "-1, 1"):
        BOConfig(global_exploit_every=-1)
    with pytest.raises(ValueError, match=msg + "3, -1"):
        BOConfig(global_exploit_every=3, global_exploit_after_restarts=-1)
    # off by default: it did not win on the suite
    assert (BOConfig().global_exploit_every, BOConfig().global_exploit_after_restarts) == (0, 1)


def _recorded_run(tmp_path, monkeypatch, n: int, **options):
    """A bo run on the quadratic with every call of posterior_mean_optimum recorded: (ask number,
    lb, ub, starts), and the run's ask infos."""
    import wingbo.optim.bo.optimizer as bo_module

    problem = _quadratic()
    opt = make_optimizer("bo", problem, seed=0, n_init=8, **FAST, **options)
    real, calls = bo_module.posterior_mean_optimum, []

    def recording(model, lb, ub, starts, *args):
        calls.append((opt._n_bo_asks, lb.clone(), ub.clone(), [s.clone() for s in starts]))
        return real(model, lb, ub, starts, *args)

    monkeypatch.setattr(bo_module, "posterior_mean_optimum", recording)
    run(problem, opt, n, tmp_path / "r", progress=False, fsync=False)
    df = read_run(tmp_path / "r")
    infos = [json.loads(a) for a, phase in zip(df["ask_info"], df["phase"]) if phase != "init"]
    return opt, calls, infos


@pytest.mark.slow  # a short bo run (as the tests below)
def test_the_step_searches_the_whole_box_on_every_third_region_ask(tmp_path, monkeypatch):
    opt, calls, infos = _recorded_run(tmp_path, monkeypatch, 26, global_exploit_every=3, exploit_every=0,
                                      global_exploit_after_restarts=0)
    # ask numbers (1-based) of the trust-region asks; the step runs on those divisible by 3
    tr_asks = [k + 1 for k, info in enumerate(infos) if info["phase"] == "tr"]
    assert len(tr_asks) >= 9
    assert [c[0] for c in calls] == [k for k in tr_asks if k % 3 == 0]
    one, zero = torch.ones(3, dtype=torch.float64), torch.zeros(3, dtype=torch.float64)
    for _, lb, ub, starts in calls:
        assert torch.equal(lb, zero) and torch.equal(ub, one)  # the whole cube, not the region
        assert 2 <= len(starts) <= 3  # the incumbent and up to two Sobol points
    steps = {k + 1: info.get("step") for k, info in enumerate(infos)}
    # where the model's optimum is new, it is the point; else the acquisition's maximiser
    assert {steps[c[0]] for c in calls} <= {"global-exploit", "acquisition"}
    assert "global-exploit" in {steps[c[0]] for c in calls}
    assert all(s == "acquisition" for k, s in steps.items() if k not in {c[0] for c in calls} and s is not None)


@pytest.mark.slow
def test_by_default_the_step_waits_for_the_regions_first_restart(tmp_path, monkeypatch):
    # a minimum side of 0.3: the region (0.8 at first) restarts after its second halving; no
    # local-search chain after the restart (it would take the asks the step is counted on)
    _, calls, infos = _recorded_run(tmp_path, monkeypatch, 30, global_exploit_every=3, exploit_every=0,
                                    tr_length_min=0.3, converge_tr_length=0.5, local_search="none")
    restarted = [k + 1 for k, info in enumerate(infos) if info["phase"] == "tr" and info["tr_restarts"] >= 1]
    before = [k + 1 for k, info in enumerate(infos) if info["phase"] == "tr" and info["tr_restarts"] == 0]
    assert restarted and any(k % 3 == 0 for k in before)  # asks on both sides of the first restart
    assert [c[0] for c in calls] == [k for k in restarted if k % 3 == 0]


def test_the_end_games_step_takes_precedence(tmp_path, monkeypatch):
    # exploit_every = 1 with no side limit: every trust-region ask takes the region's step (one call
    # each, in the region), so the whole-box step never runs
    _, calls, infos = _recorded_run(tmp_path, monkeypatch, 16, global_exploit_every=1, exploit_every=1,
                                    exploit_tr_length=None, global_exploit_after_restarts=0)
    tr_asks = [k + 1 for k, info in enumerate(infos) if info["phase"] == "tr"]
    assert tr_asks and [c[0] for c in calls] == tr_asks
    assert "global-exploit" not in {i.get("step") for i in infos}


@pytest.mark.slow
def test_the_starts_are_the_lowest_mean_predicted_feasible_sobol_points(tmp_path, monkeypatch):
    import wingbo.optim.bo.optimizer as bo_module

    problem = _quadratic()
    opt = make_optimizer("bo", problem, seed=0, n_init=8, **FAST)
    seen = []
    real = bo_module.fit_gp

    def keep(*args, **kwargs):
        seen.append(real(*args, **kwargs))
        return seen[-1]

    monkeypatch.setattr(bo_module, "fit_gp", keep)
    run(problem, opt, 12, tmp_path / "r", progress=False, fsync=False)
    model = seen[-1]
    got = opt._mean_feasible_lowest(model, [], 2, seed=5)
    # brute force over the same points
    pts = torch.quasirandom.SobolEngine(3, scramble=True, seed=5).draw(opt.cfg.raw_samples, dtype=torch.float64)
    with torch.no_grad():
        mean = model.posterior(pts).mean
    ok = mean[:, 1] >= 0
    assert 2 < int(ok.sum()) < pts.shape[0]  # the predicted constraint cuts the box
    lowest = sorted(range(pts.shape[0]), key=lambda i: float(mean[i, 0]) if ok[i] else float("inf"))[:2]
    assert [p.tolist() for p in got] == [pts[i].tolist() for i in lowest]
    # a known constraint that no point satisfies leaves no start
    assert opt._mean_feasible_lowest(model, [lambda X: -torch.ones(X.shape[:-1], dtype=X.dtype)], 2, seed=5) == []


# ---------------------------------------------------------------------------------------- explore_every
def test_explore_every_must_be_non_negative():
    with pytest.raises(ValueError, match=r"explore_every must be >= 0, got -2"):
        BOConfig(explore_every=-2)
    assert BOConfig().explore_every == 0


@pytest.mark.slow
def test_every_third_region_ask_explores_the_box_and_is_not_counted(tmp_path, monkeypatch):
    from wingbo.optim.bo.trust_region import TrustRegion

    real, counted = TrustRegion.update, []

    def recording(self, new_best, told_tr_points, *args, **kwargs):
        counted.append(told_tr_points)
        return real(self, new_best, told_tr_points, *args, **kwargs)

    monkeypatch.setattr(TrustRegion, "update", recording)
    _, calls, infos = _recorded_run(tmp_path, monkeypatch, 26, explore_every=3, exploit_every=0)
    phases = {k + 1: info["phase"] for k, info in enumerate(infos)}
    explored = [k for k, ph in phases.items() if ph == "explore"]
    assert len(explored) >= 3 and all(k % 3 == 0 for k in explored)
    # every third ask after the first feasible point explores; the rest stay in the region
    assert all(ph == "tr" for k, ph in phases.items() if k > explored[0] and k % 3)
    # the tells of the explored points (one point per ask) count neither way
    n_init = 8
    told = counted[n_init:]  # the design's tells come first, one per point
    assert [told[k - 1] for k in explored] == [False] * len(explored)
    assert all(told[k - 1] for k, ph in phases.items() if ph == "tr")
