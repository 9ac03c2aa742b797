"""Reproduce the paper's Table 2 values and Figures 8-11 (thin wrapper of ``wingbo reproduce``).

    python experiments/reproduce_paper.py                  # -> results/reproduction/
    python experiments/reproduce_paper.py --out DIR --quick

Every option of ``wingbo reproduce --help`` works here too.
"""

from __future__ import annotations

import sys

from wingbo.cli import main

if __name__ == "__main__":
    sys.exit(main(["reproduce", *sys.argv[1:]]))
