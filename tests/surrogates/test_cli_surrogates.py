"""``wingbo surrogates fit / evaluate / benchmark / list`` in-process; bad input handled exactly
like ``wingbo evaluate`` (the same cases, the same error line after the command's name)."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest
import torch

from tests.cli.test_evaluate import BAD_INPUTS, DESIGNS, design_frame, write_designs
from wingbo.cli.main import main
from wingbo.space import COLUMNS
from wingbo.surrogates import HoverSurrogate


def run(capsys, *argv):
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def model_file(tiny_dataset, tmp_path_factory):
    path = tmp_path_factory.mktemp("models") / "gp.pt"
    assert main(["surrogates", "fit", "--dataset", str(tiny_dataset), "--model", "gp", "--n", "64",
                 "--option", "fit_maxiter=8", "--out", str(path)]) == 0
    return path


def test_fit_writes_one_file_with_a_card(model_file, tiny_dataset):
    hs = HoverSurrogate.load(model_file)
    card = hs.model.card
    assert card["model"] == "gp" and card["data"]["n"] == 64 and card["config"]["fit_maxiter"] == 8
    assert card["hover"]["source"] == str(tiny_dataset) and hs.spec.n_span == 4


def test_evaluate_predicts_the_evaluate_columns(capsys, model_file, tmp_path):
    src = write_designs(design_frame(DESIGNS), tmp_path / "designs.csv")
    rc, out, err = run(capsys, "surrogates", "evaluate", "--model", model_file, "--input", src,
                       "--output", tmp_path / "pred.csv")
    assert rc == 0, err
    df = pd.read_csv(tmp_path / "pred.csv")
    for col in list(COLUMNS) + ["in_box", "lift_g", "power_w", "p_star_w_per_g", "slack_lift", "slack_re",
                                "reynolds", "penalized_objective", "feasible", "lift_std_g", "power_std_w"]:
        assert col in df, col
    hs = HoverSurrogate.load(model_file)
    x = torch.tensor(np.array(DESIGNS), dtype=torch.float64)
    h = hs.predict(hs.space.to_unit(x))
    assert np.allclose(df["lift_g"], h.lift_g.detach().numpy(), rtol=1e-12)
    assert np.allclose(df["slack_lift"], 2 * df["lift_g"] / df["weight_g"] - 1, rtol=1e-12)
    rc, out, err = run(capsys, "evaluate", "--input", src, "--output", tmp_path / "true.csv", "--n-span", "4",
                       "--n-time", "8")
    true = pd.read_csv(tmp_path / "true.csv")
    assert np.allclose(df["slack_re"], true["slack_re"], rtol=1e-10) and np.allclose(df["reynolds"], true["reynolds"])
    rc, out, err = run(capsys, "surrogates", "evaluate", "--model", model_file, "--design",
                       ",".join(map(str, DESIGNS[0])))
    assert rc == 0 and "lift_g" in out


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_is_handled_like_wingbo_evaluate(capsys, model_file, tmp_path, case):
    make_input, words = BAD_INPUTS[case]
    lines = {}
    for command in ("evaluate", "surrogates"):
        d = tmp_path / command
        (d / "in").mkdir(parents=True)
        (d / "out").mkdir()
        src = make_input(d / "in")
        argv = (["evaluate", "--n-span", "4", "--n-time", "8"] if command == "evaluate"
                else ["surrogates", "evaluate", "--model", model_file])
        rc, out, err = run(capsys, *argv, "--input", src, "--output", d / "out" / "r.csv")
        errs = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == 2 and len(errs) == 1 and "Traceback" not in err, err
        assert os.listdir(d / "out") == []
        lines[command] = errs[0].split(": error: ", 1)[1].replace(str(d), "DIR")
    assert lines["surrogates"] == lines["evaluate"]
    for w in words:
        assert w in lines["surrogates"]


def test_command_errors_are_one_line(capsys, tmp_path, tiny_dataset, model_file):
    cases = [
        (["surrogates", "fit", "--dataset", tmp_path, "--model", "rbf", "--out", tmp_path / "m.pt"], "not a wingbo dataset"),
        (["surrogates", "fit", "--dataset", tiny_dataset, "--model", "nope", "--out", tmp_path / "m.pt"], "unknown surrogate"),
        (["surrogates", "fit", "--dataset", tiny_dataset, "--model", "rbf", "--out", tmp_path / "no" / "m.pt"],
         "does not exist"),
        (["surrogates", "fit", "--dataset", tiny_dataset, "--model", "mlp", "--option", "ensemble", "--out",
          tmp_path / "m.pt"], "KEY=VALUE"),
        (["surrogates", "evaluate", "--model", tmp_path / "none.pt", "--design", "1,2,3,4,5,6,7,8"], "no such"),
        (["surrogates", "evaluate", "--model", model_file, "--design", "1,2,3"], "8 comma-separated"),
    ]
    if not torch.cuda.is_available():
        cases.append((["surrogates", "fit", "--dataset", tiny_dataset, "--model", "rbf", "--out", tmp_path / "m.pt",
                       "--device", "cuda"], "CUDA is not available"))
    for argv, words in cases:
        rc, out, err = run(capsys, *argv)
        errs = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == 2 and len(errs) == 1 and words in errs[0], (argv, err)
        assert errs[0].startswith("wingbo surrogates: error:")


def test_list(capsys):
    rc, out, _ = run(capsys, "surrogates", "list")
    assert rc == 0 and "mlp-sobolev" in out and "gp-grad" in out and "smt-krg" in out


@pytest.mark.parametrize("spike", [False, True])
def test_fit_reports_the_range_excess_and_warns_in_one_line(capsys, tiny_dataset, tmp_path, monkeypatch, spike):
    from wingbo.surrogates import neural

    if spike:
        monkeypatch.setattr(neural, "_range_excess", lambda net, Y, seed: [3.0])
    rc, out, err = run(capsys, "surrogates", "fit", "--dataset", tiny_dataset, "--model", "mlp", "--n", "64",
                       "--option", "max_steps=20", "ensemble=1", "lbfgs_steps=2", "--no-progress", "--out",
                       tmp_path / "m.pt")
    assert rc == 0 and "range excess " in out
    warning = ("wingbo surrogates: warning: mlp: on 16384 box inputs a prediction lies 3 x the training targets' "
               "range outside that range")
    if spike:
        assert out.splitlines()[0].endswith(", range excess 3")
        lines = [ln for ln in err.splitlines() if not ln.startswith("wingbo surrogates: fitting ")]
        assert lines[0].startswith(warning) and len(lines) == 1
    else:
        assert "warning" not in err
