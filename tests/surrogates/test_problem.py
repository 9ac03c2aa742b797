"""``SurrogateProblem``: any optimiser on a trained surrogate, through the runner and records."""

from __future__ import annotations

import numpy as np
import torch

from wingbo.optim.registry import make_optimizer
from wingbo.records import read_metadata, read_run
from wingbo.runner import run
from wingbo.surrogates import HoverSurrogate, make_surrogate
from wingbo.surrogates.data import read_hover_data
from wingbo.surrogates.problem import SurrogateProblem


def _problem(tiny_dataset, name="mlp"):
    data = read_hover_data(tiny_dataset)
    opts = {"hidden": (16, 16), "ensemble": 2, "max_steps": 50, "lbfgs_steps": 3} if name == "mlp" else {}
    return SurrogateProblem(HoverSurrogate(make_surrogate(name, **opts), data.spec).fit(data))


def test_outcomes_and_gradients(tiny_dataset):
    sp = _problem(tiny_dataset)
    u = torch.rand(5, 8, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    out = sp.evaluate(u, with_gradients=True)
    h = sp.surrogate.predict(u)
    assert torch.allclose(out.objective, h.p_star.detach()) and out.slacks.shape == (5, 2)
    assert torch.allclose(out.slacks[:, 1], sp.surrogate.problem.reynolds_slack_unit(u))
    assert out.objective_grad.shape == (5, 8) and out.slack_grad.shape == (5, 2, 8)
    e = torch.zeros(8, dtype=torch.float64)
    e[3] = 1e-6
    fd = (sp.evaluate(u + e).objective - sp.evaluate(u - e).objective) / 2e-6
    assert torch.allclose(out.objective_grad[:, 3], fd, rtol=1e-4, atol=1e-9)
    assert set(out.extras) >= {"lift_g", "power_w", "p_star_w_per_g", "lift_std_g"}


def test_an_optimiser_runs_on_it_through_the_runner(tiny_dataset, tmp_path):
    sp = _problem(tiny_dataset, "rbf")
    opt = make_optimizer("sobol", sp, seed=0)
    run(sp, opt, budget=12, run_dir=tmp_path / "run", progress=False, fsync=False, batch_size=4)
    df = read_run(tmp_path / "run")
    meta = read_metadata(tmp_path / "run")
    assert len(df) == 12 and np.allclose(df["objective"], df["p_star_w_per_g"])
    assert meta["problem"]["name"] == "hover-surrogate-rbf"
    assert meta["problem"]["surrogate"]["model"] == "rbf" and meta["problem"]["surrogate"]["data"]["n"] == 128
