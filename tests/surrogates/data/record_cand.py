"""Record a CAND run (seed 7) through the runner: ``python record_cand.py OUT.json``.

``cand_reference.json`` was written by this script with the code before the surrogate layer
moved under the ``Surrogate`` interface; ``test_cand_unchanged.py`` reruns it and compares."""

import json
import sys
import tempfile

import torch

from wingbo.optim.registry import make_optimizer
from wingbo.problems.base import FunctionProblem
from wingbo.problems.hover import HoverProblem
from wingbo.records import read_run
from wingbo.runner import run


def _quad(x):
    f = (x[:, 0] - 0.7) ** 2 + (x[:, 1] - 0.2) ** 2 + 0.1 * torch.sin(8 * x[:, 0]) + 0.05 * x[:, 2]
    return f, (1.0 - x[:, 0] - x[:, 1]).unsqueeze(-1)


CASES = {
    "hover": (lambda: HoverProblem(n_span=4, n_time=8), dict(n_init=16, n_candidates_per_dim=20), 56),
    "function": (lambda: FunctionProblem(_quad, lower=[0, 0, 0], upper=[1, 1, 1], constraint_names=["c"], name="quad"),
                 dict(n_init=6, n_candidates_per_dim=50, mixture="MIX_RcKg"), 60),
}


def record_case(name: str, budget: int | None = None) -> dict:
    """The case's run; ``budget`` (None: the case's) shorter gives a prefix of it (CAND's steps do
    not depend on the budget)."""
    make, opts, full = CASES[name]
    budget = full if budget is None else budget
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        p = make()
        opt = make_optimizer("cand", p, seed=7, **opts)
        with tempfile.TemporaryDirectory() as d:
            run(p, opt, budget=budget, run_dir=d + "/r", progress=False, fsync=False)
            df = read_run(d + "/r")
    finally:
        torch.set_num_threads(old)
    ucols = [c for c in df.columns if c[:1] == "u" and c[1:].isdigit()]
    return {"options": opts, "budget": budget, "seed": 7,
            "u": [[float(v).hex() for v in row] for row in df[ucols].to_numpy()],
            "objective": [float(v).hex() for v in df["objective"].to_numpy()]}


if __name__ == "__main__":
    json.dump({name: record_case(name) for name in CASES}, open(sys.argv[1], "w"), indent=0)
