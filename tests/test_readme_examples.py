"""The README's Python examples run as written, and print what their comments say.

Each ``python`` block of README.md is executed in a fresh namespace in a temporary folder (the
examples write ``runs/``); the numbers quoted in the blocks' comments are read from the README
itself, so a README that drifts from the code fails here."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[str]:
    """The README's fenced ``python`` blocks, in order."""
    return re.findall(r"^```python\n(.*?)^```", README.read_text(), flags=re.S | re.M)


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


def run_block(block: str, folder: Path, monkeypatch) -> dict:
    monkeypatch.chdir(folder)
    ns: dict = {"__name__": "__readme__"}
    exec(compile(block, "README.md", "exec"), ns)  # noqa: S102 - the README's own example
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
def test_the_optimisation_example(tmp_path, monkeypatch):
    block = block_with('make_optimizer("bo-grad", problem, seed=0)')
    (stop_at,) = quoted(block, r"# stops at evaluation (\d+)")
    (kkt_at,) = quoted(block, r"KKT point \(evaluation (\d+),")
    (best,) = quoted(block, r"# ([\d.]+) W/g")
    branin_best, f_star = quoted(block, r"# best ([\d.]+) \(f\* = ([\d.]+)\)")
    ns = run_block(block, tmp_path, monkeypatch)
    summary = ns["summary"]
    assert summary.n_evaluations == stop_at
    assert summary.stop_reason.startswith(f"converged: the polish ended at a KKT point (evaluation {int(kkt_at)},")
    assert summary.best_objective == pytest.approx(best, rel=1e-5)
    df = ns["df"]
    assert len(df) == 20 and df["objective"][df["feasible"]].min() == pytest.approx(branin_best, abs=1e-4)
    assert branin_best >= f_star  # the disc holds Branin's minimiser (pi, 2.275), f* = 0.397887
    assert ns["light"].spec.mass_g == 20


@pytest.mark.slow
def test_the_botorch_and_optuna_example(tmp_path, monkeypatch):
    pytest.importorskip("optuna", reason="the example uses Optuna (pip install 'wingbo[peers]')")
    block = block_with("HoverTestFunction()")
    (optimum,) = quoted(block, r"# ([\d.]+), the project's reference optimum")
    ns = run_block(block, tmp_path, monkeypatch)
    assert ns["f"].optimal_value == pytest.approx(optimum, rel=1e-5)
    assert ns["y"].shape == (8,) and ns["slack"].shape == (8, 2)
    assert len(ns["study"].trials) == 60
    best = ns["objective"].best_feasible(ns["study"])
    assert best is None or best.value >= optimum  # no feasible trial beats the reference optimum


def test_every_python_block_is_run_here():
    """A new README example needs a test above: every block is one of those three."""
    markers = ("UBETEvaluator().evaluate(x)", 'make_optimizer("bo-grad", problem, seed=0)', "HoverTestFunction()")
    assert [sum(m in b for m in markers) for b in python_blocks()] == [1, 1, 1]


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
