"""A tiny learning-curve run of the surrogate benchmark (resumable per cell, report and figures),
and surrogate-based design on a trained surrogate."""

from __future__ import annotations

import json

import pytest

from wingbo.errors import ConfigError
from wingbo.jobs.surrogate_benchmark import (SurrogateBenchmarkConfig, cell_path, collect, planned_cells,
                                             run_benchmark, write_report)

# lbfgs_steps 3: the finish is tested in test_neural.py; here it would be most of the time
OPTIONS = {"mlp": {"hidden": (16, 16), "ensemble": 2, "max_steps": 50, "lbfgs_steps": 3}, "kriging": {"max_iter": 20}}


def _cfg(train, test, **kw):
    return SurrogateBenchmarkConfig(train=str(train), test=str(test), boundary=str(test), band=0.5, test_n=100,
                                    models=("rbf", "kriging", "mlp"), sizes=(20, 40, 200), seeds=(0,),
                                    options=OPTIONS, max_n={"kriging": 20}, **kw)


@pytest.mark.slow
def test_tiny_learning_curve_resumes_and_reports(tiny_dataset, tiny_test_dataset, tmp_path):
    cfg = _cfg(tiny_dataset, tiny_test_dataset)
    plan = planned_cells(cfg, n_available=128)
    skipped = {(c.model, c.n): c.skip for c in plan if c.skip}
    assert "limit" in skipped[("kriging", 40)] and "only 128 rows" in skipped[("rbf", 200)]
    done = run_benchmark(cfg, tmp_path, progress=False)
    assert sorted((r["model"], r["n"]) for r in done) == [("kriging", 20), ("mlp", 20), ("mlp", 40), ("rbf", 20),
                                                          ("rbf", 40)]
    rec = json.loads(cell_path(tmp_path, "rbf", 40, 0).read_text())
    for split in ("box", "boundary"):
        m = rec["metrics"][split]
        assert set(m["lift"]) >= {"median_rel", "p95_rel", "rmse", "r2"} and 0 <= m["feasibility_accuracy"] <= 1
    assert rec["metrics"]["box"]["slack_re_max_abs_error"] < 1e-9  # the Reynolds slack is exact
    assert rec["fit_seconds"] >= 0 and rec["predict_designs_per_s"] > 0
    assert run_benchmark(cfg, tmp_path, progress=False) == []  # every cell is on disk: nothing to do
    cell_path(tmp_path, "mlp", 40, 0).unlink()
    assert [(r["model"], r["n"]) for r in run_benchmark(cfg, tmp_path, progress=False)] == [("mlp", 40)]
    report = write_report(tmp_path, [(c.model, c.n, c.skip) for c in plan if c.skip])
    text = report.read_text()
    assert "| rbf | 40 |" in text and "Not run" in text and "kriging: n = 40, 200" in text
    assert (tmp_path / "learning_curves_box_median_rel.png").stat().st_size > 0
    assert len(collect(tmp_path)) == 5


def test_config_errors(tiny_dataset):
    with pytest.raises(ConfigError, match="unknown model"):
        SurrogateBenchmarkConfig(train="a", test="b", models=("nope",))
    with pytest.raises(ConfigError):
        SurrogateBenchmarkConfig(train="a", test="b", sizes=(1,))


@pytest.mark.slow
def test_design_on_a_surrogate_is_verified_on_the_true_model(tiny_dataset):
    from wingbo.jobs.surrogate_benchmark.design import design_on_surrogate
    from wingbo.surrogates import HoverSurrogate, make_surrogate
    from wingbo.surrogates.data import read_hover_data

    data = read_hover_data(tiny_dataset)
    hs = HoverSurrogate(make_surrogate("rbf"), data.spec).fit(data)
    out = design_on_surrogate(hs, n_sobol=256, n_starts=2, polish_evals=8)
    assert out["true_evaluations"] <= 8 and out["p_star_ref"] is None  # a coarse problem: no reference
    assert out["surrogate_p_star"] > 0 and len(out["polished_u"]) == 8


def test_tiny_learning_curve_quick(tiny_dataset, tiny_test_dataset, tmp_path):
    """The quick tier's learning curve: one fast model, two sizes, the Markdown table (no figures)."""
    from wingbo.jobs.surrogate_benchmark import markdown_report

    cfg = SurrogateBenchmarkConfig(train=str(tiny_dataset), test=str(tiny_test_dataset), test_n=64,
                                   models=("rbf",), sizes=(30, 60))
    assert [r["n"] for r in run_benchmark(cfg, tmp_path, progress=False)] == [30, 60]
    assert run_benchmark(cfg, tmp_path, progress=False) == []
    text = markdown_report(collect(tmp_path))
    assert "| rbf | 30 |" in text and "| rbf | 60 |" in text


def test_the_benchmark_runs_the_fit_defaults_of_the_neural_models_and_the_gp():
    from wingbo.jobs.surrogate_benchmark import SurrogateBenchmarkConfig

    cfg = SurrogateBenchmarkConfig(train="t", test="s")
    for name in ("mlp", "mlp-sobolev", "gp"):
        assert cfg.model_options(name) == {"device": "cpu"}, name
