"""The documentation site builds in strict mode: a broken link, a missing page or a docstring
that mkdocstrings cannot render fails here (``mkdocs build --strict``, the ``docs`` extra)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_mkdocs_build_strict(tmp_path):
    if importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("mkdocstrings") is None:
        pytest.skip("mkdocs is not installed (pip install -e '.[docs]')")
    site = tmp_path / "site"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert (site / "index.html").is_file()
    home = (site / "index.html").read_text()
    assert "wingbo" in home and "assets/convergence.png" in home
    # the model page's maths is left for KaTeX (arithmatex's generic mode), and KaTeX is vendored
    model = (site / "model.html" if (site / "model.html").exists() else site / "model" / "index.html").read_text()
    assert 'class="arithmatex"' in model
    assert (site / "javascripts" / "katex" / "katex.min.js").is_file()
    # a reference page holds the rendered docstring of an exported name
    api = site / "reference" / ("problems.html" if (site / "reference" / "problems.html").exists() else "problems/index.html")
    assert "HoverProblem" in api.read_text() and "HoverSpec" in api.read_text()
