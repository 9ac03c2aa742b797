"""How far the GP with derivative observations scales: time of one exact marginal-likelihood
evaluation (forward + backward) and memory of its dense n (d + 1) kernel, for d = 8.

    python experiments/gradient_gp_cost.py --sizes 25 50 100 200 300
"""

from __future__ import annotations

import argparse
import time

import torch

from wingbo.surrogates.gp import GradientGPSurrogate, exact_gp_settings


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--sizes", nargs="+", type=int, default=[25, 50, 100, 200])
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    import gpytorch

    print("| n | kernel size n (d + 1) | kernel MB (float64) | one likelihood evaluation + gradient [s] |")
    print("| ---: | ---: | ---: | ---: |")
    for n in args.sizes:
        g = torch.Generator().manual_seed(0)
        X = torch.rand(n, 8, dtype=torch.float64, generator=g)
        T = torch.randn(n, 9, dtype=torch.float64, generator=g)
        m = GradientGPSurrogate()._build(X, T)
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(m.likelihood, m)
        m.train()
        times = []
        with exact_gp_settings():
            for _ in range(3):
                t = time.perf_counter()
                loss = -mll(m(X), T)
                loss.backward()
                times.append(time.perf_counter() - t)
        size = n * 9
        print(f"| {n} | {size} | {size * size * 8 / 1e6:.1f} | {min(times):.3f} |", flush=True)


if __name__ == "__main__":
    main()
