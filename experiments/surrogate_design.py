"""Surrogates in design: optimise a trained surrogate, verify and polish on the true model.

    python experiments/surrogate_design.py --models mlp-sobolev --sizes 1000 10000

For each (model, n): load the model the benchmark saved (``--save-models``), or fit on the first n designs of the training dataset (made by
experiments/surrogate_learning_curves.py), run multi-start SLSQP on the surrogate (autograd
gradients), evaluate the surrogate's optimum on the true model, polish it there with at most
20 true evaluations, and compare with P*_ref (wingbo/data/reference_optimum.json). Writes
--out/<model>-n<n>-s<seed>.json and --out/report.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from wingbo._util.atomic_files import atomic_write_text
from wingbo.jobs.surrogate_benchmark import BENCHMARK_OPTIONS
from wingbo.jobs.surrogate_benchmark.design import design_on_surrogate, reference_p_star
from wingbo.surrogates import HoverSurrogate, make_surrogate
from wingbo.surrogates.data import read_hover_data


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--train", default="datasets/sobol-1000000-seed0-grad")
    p.add_argument("--out", default="results/surrogate_design")
    p.add_argument("--models", nargs="+", default=["mlp-sobolev"])
    p.add_argument("--sizes", nargs="+", type=int, default=[1000, 3000, 10000])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--polish-evals", type=int, default=20)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--from-benchmark", default="results/surrogates", metavar="DIR",
                   help="reuse the models a benchmark saved (--save-models) in DIR/models/")
    p.add_argument("--fit-missing", action="store_true",
                   help="fit the models the benchmark did not save (heavy: run it under flock)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for model in args.models:
        for n in args.sizes:
            path = out / f"{model}-n{n}-s{args.seed}.json"
            if path.exists():
                continue
            t = time.perf_counter()
            saved = Path(args.from_benchmark) / "models" / f"{model}-n{n}-s{args.seed}.pt"
            if saved.exists():
                hs = HoverSurrogate.load(saved)
            elif not args.fit_missing:
                print(f"{model} n={n}: no saved model {saved} (run the benchmark with --save-models, or --fit-missing)",
                      flush=True)
                continue
            else:
                data = read_hover_data(args.train, n=n, gradients=make_surrogate(model).uses_gradients)
                hs = HoverSurrogate(make_surrogate(model, **{**BENCHMARK_OPTIONS.get(model, {}), "seed": args.seed}),
                                    data.spec).fit(data)
            res = design_on_surrogate(hs, seed=args.seed, polish_evals=args.polish_evals)
            res["fit_seconds"] = hs.model.card["fit_seconds"]
            res["total_seconds"] = time.perf_counter() - t
            atomic_write_text(path, json.dumps(res, indent=1) + "\n")
            print(f"{model} n={n}: surrogate P*={res['surrogate_p_star']:.7f}, true at it "
                  f"{res['true_p_star_at_surrogate_optimum']:.7f} feasible={res['true_feasible_at_surrogate_optimum']}, "
                  f"polished {res['polished_p_star']:.7f} feasible={res['polished_feasible']} "
                  f"({res['true_evaluations']} true evaluations)", flush=True)
    ref = reference_p_star()
    lines = ["# Surrogate-based design", "", f"P*_ref = {ref:.7f} W/g (wingbo/data/reference_optimum.json). "
             "Gap = P* / P*_ref - 1.", "",
             "| model | n | surrogate P* | true P* at its optimum | feasible | gap | polished P* | feasible | gap "
             "| true evals | fit s |", "| --- | ---: | ---: | ---: | --- | ---: | ---: | --- | ---: | ---: | ---: |"]
    for f in sorted(out.glob("*.json"), key=lambda f: (f.name.split("-n")[0], int(f.name.split("-n")[1].split("-")[0]))):
        r = json.loads(f.read_text())
        g1 = r.get("gap_at_surrogate_optimum")
        g2 = r.get("gap_polished")
        lines.append(f"| {r['model']} | {r['n_train']:,} | {r['surrogate_p_star']:.7f} | "
                     f"{r['true_p_star_at_surrogate_optimum']:.7f} | {r['true_feasible_at_surrogate_optimum']} | "
                     f"{100 * g1:+.3f} % | {r['polished_p_star']:.7f} | {r['polished_feasible']} | "
                     + (f"{100 * g2:+.3f} %" if g2 is not None else "-")
                     + f" | {r['true_evaluations']} | {r['fit_seconds']:.0f} |")
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    print(out / "report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
