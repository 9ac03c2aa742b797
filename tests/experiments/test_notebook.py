"""experiments/convergence.ipynb: saved without outputs, and it executes on a small comparison
produced here (nbclient, a kernel spec that points at this interpreter)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat", reason="nbformat is in the dev extra (pip install -e '.[dev]')")
nbclient = pytest.importorskip("nbclient", reason="nbclient is in the dev extra (pip install -e '.[dev]')")
pytest.importorskip("ipykernel", reason="ipykernel is in the dev extra (pip install -e '.[dev]')")

from wingbo.jobs.compare import config_from_dict, run_comparison  # noqa: E402

pytestmark = pytest.mark.slow  # executes the notebook on a comparison: the full tier only

NOTEBOOK = Path(__file__).resolve().parents[2] / "experiments" / "convergence.ipynb"
KERNEL = "wingbo-pytest-python"


def test_saved_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.outputs == [] and c.execution_count is None for c in code)
    params = [c for c in code if "parameters" in c.metadata.get("tags", [])]
    assert len(params) == 1 and "RESULTS_DIR" in params[0].source and "SMOKE" in params[0].source


@pytest.fixture()
def kernel_env(tmp_path, monkeypatch):
    """A kernel spec that runs ``sys.executable -m ipykernel_launcher``, found first on JUPYTER_PATH,
    so the notebook runs in this environment whatever other ``python3`` kernels are installed."""
    spec_dir = tmp_path / "jupyter" / "kernels" / KERNEL
    spec_dir.mkdir(parents=True)
    (spec_dir / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "wingbo tests", "language": "python"}))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    return KERNEL


def test_notebook_executes_on_a_small_comparison(tmp_path, kernel_env):
    # 3 methods x 2 seeds; a reference value so that the regret panel is drawn too
    cfg = config_from_dict({"name": "nb", "budget": 12, "batch_size": 3, "seeds": [0, 1], "reference": 0.05,
                            "problem": {"mass_g": 10.0, "n_span": 4, "n_time": 8},
                            "methods": ["sobol", "random", {"name": "sobol-plain", "method": "sobol",
                                                            "options": {"scramble": False}}]})
    out = tmp_path / "cmp"
    assert run_comparison(cfg, out, isolate=False, progress=False, fsync=False).status == "completed"

    nb = nbformat.read(NOTEBOOK, as_version=4)
    params = next(c for c in nb.cells if "parameters" in c.metadata.get("tags", []))
    params.source = f"RESULTS_DIR = {str(out)!r}\nSMOKE = True\n"
    client = nbclient.NotebookClient(nb, kernel_name=kernel_env, timeout=300,
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()

    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if o.output_type == "display_data" and "image/png" in o.data]
    assert len(images) == 4  # convergence, per-seed traces, samples, the exact front
    text = json.dumps([o.get("data", {}).get("text/html", "") for o in outputs])
    streams = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    from wingbo.problems.fronts import reference_front
    from wingbo.problems.hover_spec import HoverSpec

    stored = reference_front(HoverSpec(objectives=("power", "tip_radius")))
    assert f"hypervolume {stored.hypervolume:.6g} at reference point" in streams
    assert "sobol-plain" in text and "P* [W/g]" in text  # the overview and the best-designs table
