"""A check of bo's ruggedness test (``BOConfig.local_search_rugged_noise``) on a rugged problem
outside the suite: 10-D Rastrigin on [-5.12, 5.12]^10 with the two constraints of SCBO's
Ackley-10 (sum x <= 0, ||x||_2 <= 5; the optimum, 0 at x = 0, is feasible). bo with the test on
(the default) and off, on the same seeds; prints per seed the best feasible value at 70 and 100
evaluations, the test's shares and the first chain's evaluation.

    python experiments/rugged_check_rastrigin.py --seeds 0,1,2,3,4           # both variants
    python experiments/rugged_check_rastrigin.py --variant off --seeds 0,1   # one

Measured 2026-12-18: about 4.5 min per run with two runs at a time.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile

import numpy as np
import torch

from wingbo.optim.registry import make_optimizer
from wingbo.problems.base import FunctionProblem
from wingbo.records import read_run
from wingbo.runner import run

DIM = 10


def rastrigin_problem() -> FunctionProblem:
    """10 d + sum (x^2 - 10 cos 2 pi x), slacks -sum x >= 0 and 5 - ||x|| >= 0."""

    def fn(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f = 10 * x.shape[1] + (x ** 2 - 10 * torch.cos(2 * math.pi * x)).sum(-1)
        return f, torch.stack([-x.sum(-1), 5 - x.norm(dim=-1)], -1)

    return FunctionProblem(fn, lower=[-5.12] * DIM, upper=[5.12] * DIM, constraint_names=["sum", "norm"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--variant", choices=["on", "off", "both"], default="both")
    parser.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated seeds")
    parser.add_argument("--budget", type=int, default=100)
    args = parser.parse_args()
    problem = rastrigin_problem()
    variants = ["on", "off"] if args.variant == "both" else [args.variant]
    for variant in variants:
        options = {} if variant == "on" else {"local_search_rugged_noise": None}
        for seed in (int(s) for s in args.seeds.split(",")):
            with tempfile.TemporaryDirectory() as run_dir:
                run(problem, make_optimizer("bo", problem, seed=seed, **options), args.budget, run_dir,
                    progress=False, fsync=False)
                df = read_run(run_dir)
            best = np.minimum.accumulate(np.where(df["feasible"], df["objective"], np.inf))
            infos = [json.loads(a) for a in df["ask_info"]]
            shares = [round(a["rugged_noise"], 5) for a in infos if a.get("rugged_noise") is not None]
            first_local = next((i for i, a in enumerate(infos) if a.get("phase") == "local"), None)
            at70 = f"best at 70 {best[69]:.3f}, " if len(best) >= 70 else ""
            print(f"{variant} seed {seed}: {at70}best at {len(best)} {best[-1]:.3f}; shares {shares[:4]}; "
                  f"first chain point {first_local}", flush=True)


if __name__ == "__main__":
    main()
