"""Where the package's reference data lives (``wingbo/data/``: installed with the package)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["DATA_DIR"]

#: ``paper_values.json`` (the paper's reported values), ``reference_optimum.json`` (the model's
#: true optimum) and the reference optima of the problem suites
DATA_DIR = Path(__file__).resolve().parents[1] / "data"
