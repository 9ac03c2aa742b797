"""Compare optimisers on the hover problem: a thin wrapper of ``wingbo compare``.

    python experiments/compare_optimizers.py                 # the default comparison -> results/compare-default/
    python experiments/compare_optimizers.py --config experiments/configs/compare_tiny.toml --out /tmp/tiny
    python experiments/compare_optimizers.py --backend ray --workers 2        # one Ray task per run
    python experiments/compare_optimizers.py --help

Every option of ``wingbo compare`` applies (see docs/compare.md). Rerunning the same command
skips finished runs and resumes unfinished ones.
"""

from __future__ import annotations

import sys

from wingbo.cli import main

if __name__ == "__main__":
    sys.exit(main(["compare", *sys.argv[1:]]))
