"""Generate a surrogate-training dataset: a thin wrapper of ``wingbo dataset``.

    python experiments/make_dataset.py --n 100000 --out datasets/sobol-100000-seed0
    python experiments/make_dataset.py --help

Every option of ``wingbo dataset`` applies (see docs/datasets.md).
"""

from __future__ import annotations

import sys

from wingbo.cli import main

if __name__ == "__main__":
    sys.exit(main(["dataset", *sys.argv[1:]]))
