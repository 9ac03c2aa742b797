"""The Python examples of the README and of the guides (``docs/*.md``) run as written.

Each ``python`` block is executed in a fresh namespace in a temporary folder (the examples
write ``data/runs/``; ``experiments/`` is linked in for the blocks that read its configs). For the
README, the numbers quoted in the blocks' comments are read from the README itself and checked,
so a README that drifts from the code fails here."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"


def python_blocks(page: Path = README) -> list[str]:
    """The fenced ``python`` blocks of ``page`` (default the README), in order."""
    return re.findall(r"^```python\n(.*?)^```", page.read_text(), flags=re.S | re.M)


def block_with(text: str) -> str:
    """The one README block that contains ``text``."""
    found = [b for b in python_blocks() if text in b]
    assert len(found) == 1, f"{len(found)} README blocks contain {text!r}"
    return found[0]


def quoted(block: str, pattern: str) -> list[float]:
    """The numbers a comment of ``block`` quotes, by ``pattern`` (its groups)."""
    m = re.search(pattern, block)
    assert m is not None, f"no comment matching {pattern!r} in the README block"
    return [float(g) for g in m.groups()]


def run_block(block: str, folder: Path, monkeypatch, name: str = "README.md") -> dict:
    monkeypatch.chdir(folder)
    if not (folder / "experiments").exists():
        (folder / "experiments").symlink_to(ROOT / "experiments")
    ns: dict = {"__name__": "__readme__"}
    exec(compile(block, name, "exec"), ns)  # noqa: S102 - the page's own example
    return ns


def test_the_evaluator_example(tmp_path, monkeypatch):
    block = block_with("UBETEvaluator().evaluate(x)")
    lift, power, re_ = quoted(block, r"# ([\d.]+) gf, ([\d.]+) W, ([\d.]+)")
    ns = run_block(block, tmp_path, monkeypatch)
    res = ns["res"]
    assert float(res.lift_g) == pytest.approx(lift, abs=1e-4)
    assert float(res.power) == pytest.approx(power, abs=1e-5)
    assert float(res.reynolds) == pytest.approx(re_, abs=0.1)
    assert ns["x"].grad.shape == (1, 8) and bool(ns["x"].grad.abs().sum() > 0)


@pytest.mark.slow
def test_the_main_job_in_python(tmp_path, monkeypatch):
    block = block_with('make_optimizer("bo-grad", problem, seed=0)')
    (stop_at,) = quoted(block, r"# stops at evaluation (\d+)")
    (kkt_at,) = quoted(block, r"KKT point \(evaluation (\d+),")
    (best,) = quoted(block, r"# ([\d.]+) W/g")
    ns = run_block(block, tmp_path, monkeypatch)
    summary = ns["summary"]
    assert summary.n_evaluations == stop_at
    assert summary.stop_reason.startswith(f"converged: the polish ended at a KKT point (evaluation {int(kkt_at)},")
    assert summary.best_objective == pytest.approx(best, rel=1e-5)
    assert ns["light"].spec.mass_g == 20


def test_the_main_job_prints_what_the_readme_shows():
    """The README's transcript of ``wingbo optimize`` agrees with its Python block and with the
    stored reference optimum (the slow test above runs the optimisation itself)."""
    from wingbo.jobs.reproduce import load_reference_optimum

    _, p_star_ref, _ = load_reference_optimum(ROOT / "wingbo" / "data" / "reference_optimum.json")
    text = README.read_text()
    block = block_with('make_optimizer("bo-grad", problem, seed=0)')
    (stop_at,) = quoted(block, r"# stops at evaluation (\d+)")
    (best,) = quoted(block, r"# ([\d.]+) W/g")
    assert f": {int(stop_at)} of 100 evaluations (completed)" in text
    m = re.search(r"^p_star_w_per_g +([\d.]+) +([\d.]+)$", text, flags=re.M)
    assert m is not None and float(m.group(1)) == best
    assert float(m.group(2)) == pytest.approx(0.0329955, abs=1e-7)  # the paper's Table 2 design, this model
    assert p_star_ref == pytest.approx(best, rel=1e-4)  # the file: the converged resolution's value


@pytest.mark.slow
def test_the_own_function_example(tmp_path, monkeypatch):
    block = block_with("def branin_in_a_disc(x):")
    branin_best, f_star = quoted(block, r"# best ([\d.]+) \(f\* = ([\d.]+)\)")
    ns = run_block(block, tmp_path, monkeypatch)
    df = ns["df"]
    assert len(df) == 20 and df["objective"][df["feasible"]].min() == pytest.approx(branin_best, abs=1e-4)
    assert branin_best >= f_star  # the disc holds Branin's minimiser (pi, 2.275), f* = 0.397887


def test_every_python_block_is_run_here():
    """A new README example needs a test above: every block is one of those three."""
    markers = ("UBETEvaluator().evaluate(x)", 'make_optimizer("bo-grad", problem, seed=0)', "def branin_in_a_disc(x):")
    assert sorted(sum(m in b for m in markers) for b in python_blocks()) == [1, 1, 1]


def test_the_readme_toml_blocks_are_valid_benchmark_method_entries():
    """Each fenced ``toml`` block of README.md and of every ``docs/*.md`` (docs/bo.md holds the
    method entries of bo's options) parses, and its ``methods`` build on a suite problem (the
    benchmark's own option check), so a renamed option fails here."""
    import tomllib

    from wingbo.jobs.benchmark.config import benchmark_config_from_dict, check_benchmark

    pages = [README, *sorted((README.parent / "docs").glob("*.md"))]
    blocks = [block for page in pages
              for block in re.findall(r"^```toml\n(.*?)^```", page.read_text(), flags=re.S | re.M)]
    assert blocks
    for block in blocks:
        doc = tomllib.loads(block)
        config = benchmark_config_from_dict({"problems": ["ackley-10d"], "methods": doc["methods"], "budget": 5})
        check_benchmark(config)
        assert len(config.methods) == len(doc["methods"])


# --- the guides' Python blocks -------------------------------------------------------------------

#: (page, text in the block) -> why the block is in the slow tier (it runs an optimisation, a
#: Ray cluster, a notebook kernel or a network fit); every other block runs in the quick tier
SLOW_BLOCKS = {
    ("records_and_runner.md", 'make_optimizer("bo-grad", problem, seed=0)'): "a bo-grad run to convergence",
    ("compare.md", "RayEvaluator("): "a local Ray cluster",
    ("notebook.md", "nbclient.NotebookClient"): "a comparison and a notebook kernel",
    ("surrogates.md", "HoverSurrogate("): "a dataset and two model fits",
    ("problems.md", "OptunaObjective()"): "60 Optuna trials of the model",
    ("mobo.md", 'make_optimizer("mobo-grad", problem, seed=0)'): "a mobo-grad run of 30 evaluations",
}
#: page -> the packages its blocks import that an extra provides (skipped with the reason without it)
EXTRAS = {"notebook.md": ("nbclient", "nbformat"), "compare.md": ("ray",)}


def guide_blocks() -> list:
    params = []
    for page in sorted(DOCS.glob("*.md")):
        for k, block in enumerate(python_blocks(page)):
            slow = [why for (name, text), why in SLOW_BLOCKS.items() if name == page.name and text in block]
            marks = [pytest.mark.slow] if slow else []
            params.append(pytest.param(page.name, block, id=f"{page.stem}-{k}", marks=marks))
    return params


@pytest.mark.parametrize("page,block", guide_blocks())
def test_the_guides_python_blocks_run(page, block, tmp_path, monkeypatch):
    for module in EXTRAS.get(page, ()):
        if module in block:
            pytest.importorskip(module, reason=f"docs/{page} needs {module} (an optional extra)")
    if "optuna" in block:
        pytest.importorskip("optuna", reason="the example uses Optuna (pip install 'wingbo[peers]')")
    run_block(block, tmp_path, monkeypatch, name=f"docs/{page}")


def test_the_slow_blocks_exist():
    """Every entry of SLOW_BLOCKS names a block that is there (a renamed page or block fails here)."""
    for name, text in SLOW_BLOCKS:
        assert any(text in b for b in python_blocks(DOCS / name)), (name, text)
