"""Benchmark optimisers on the problem suite: a thin wrapper of ``wingbo benchmark``.

    python experiments/benchmark.py                    # the default suite -> results/benchmark-default/
    python experiments/benchmark.py --config experiments/configs/benchmark_peers.toml --workers 2
    python experiments/benchmark.py --config experiments/configs/benchmark_full.toml --backend ray --address auto
    python experiments/benchmark.py --list             # problems (with reference optima) and methods
    python experiments/benchmark.py --help

Every option of ``wingbo benchmark`` applies (see docs/benchmark.md). Rerunning the same
command skips finished runs and resumes unfinished ones.
"""

from __future__ import annotations

import sys

from wingbo.cli import main

if __name__ == "__main__":
    sys.exit(main(["benchmark", *sys.argv[1:]]))
