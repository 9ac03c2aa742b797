"""The surrogate benchmark of docs/surrogates.md: datasets, learning curves, report.

    python experiments/surrogate_learning_curves.py                                        # everything
    python experiments/surrogate_learning_curves.py --models mlp gp --sizes 100 1000       # a subset
    python experiments/surrogate_learning_curves.py --datasets-only

1. Makes the three datasets with the dataset job where they are missing (resumable):
   the training set (10^6 scrambled-Sobol designs with autograd gradients, seed 0), the box
   test set (20,000 uniform designs, seed 101) and a pool (400,000 uniform designs, seed 102)
   whose designs with |slack_lift| <= 0.05 are the near-boundary test set.
2. Runs every (model, n, seed) cell not yet in --out (``wingbo surrogates benchmark``), each
   model on the defaults of ``wingbo surrogates fit`` (the neural models and the GP within
   their time budgets by n), so that the curves are what a user gets.
3. Writes --out/report.md, results.csv and the learning-curve figures.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wingbo.jobs.dataset import DatasetConfig, make_dataset
from wingbo.jobs.surrogate_benchmark import DEFAULT_MODELS, SIZES, SurrogateBenchmarkConfig, planned_cells, \
    run_benchmark, write_report

DATASETS = {
    "train": ("datasets/sobol-1000000-seed0-grad", DatasetConfig(n=1_000_000, sampler="sobol", seed=0, gradients=True,
                                                                 chunk_size=65536)),
    "test": ("datasets/test-box-uniform-20000-seed101", DatasetConfig(n=20_000, sampler="uniform", seed=101)),
    "pool": ("datasets/pool-uniform-400000-seed102", DatasetConfig(n=400_000, sampler="uniform", seed=102)),
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="results/surrogates")
    p.add_argument("--models", nargs="+", default=list(DEFAULT_MODELS))
    p.add_argument("--sizes", nargs="+", type=int, default=list(SIZES))
    p.add_argument("--seeds", nargs="+", type=int, default=[0])
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: each model's own, as in "
                                                            "`wingbo surrogates fit`)")
    p.add_argument("--datasets-only", action="store_true")
    args = p.parse_args(argv)
    for name, (folder, cfg) in DATASETS.items():
        if not (Path(folder) / "dataset_card.json").exists() or "complete" not in (Path(folder) /
                                                                                 "dataset_card.json").read_text():
            print(f"making the {name} dataset {folder}", file=sys.stderr)
            make_dataset(cfg, folder, progress=True)
    if args.datasets_only:
        return 0
    cfg = SurrogateBenchmarkConfig(train=DATASETS["train"][0], test=DATASETS["test"][0], boundary=DATASETS["pool"][0],
                                   models=tuple(args.models), sizes=tuple(args.sizes), seeds=tuple(args.seeds),
                                   threads=args.threads)
    run_benchmark(cfg, args.out, progress=True)
    full = SurrogateBenchmarkConfig(train=cfg.train, test=cfg.test, models=DEFAULT_MODELS, sizes=SIZES, seeds=cfg.seeds)
    print(write_report(args.out, [(c.model, c.n, c.skip) for c in planned_cells(full) if c.skip]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
