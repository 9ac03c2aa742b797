"""Guards of the command line and the library: each bad input is one line and exit 2 (or the
domain error), before any long work and without touching what is on disk."""

from __future__ import annotations

import json
import os

import pytest
import torch

from wingbo.cli import main
from wingbo.errors import ConfigError, ResourceError
from wingbo.physics.evaluator import Resolution, UBETEvaluator, UBETResult
from wingbo.space import COLUMNS, PAPER_OPTIMUM

FAST = ["--n-span", "4", "--n-time", "8"]


def one_line(capsys, argv, rc=2):
    got = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert got == rc, err
    lines = err.strip().splitlines()
    assert lines and "Traceback" not in err
    return lines


# ----------------------------------------------------------------------------- the evaluator
def test_a_resolution_that_would_exhaust_memory_is_refused_before_allocation(capsys):
    [line] = one_line(capsys, ["evaluate", "--n-span", "100000", "--n-time", "100000"])
    assert line.startswith("wingbo evaluate: error: resolution 100000 x 100000 (gauss) needs about ")
    assert "GiB for a single design, over the limit of 8 GiB" in line
    with pytest.raises(ResourceError, match="over the limit of 0.001 GiB"):
        UBETEvaluator(Resolution(n_span=64, n_time=400), max_memory_gb=0.001)


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_a_large_batch_is_chunked_under_the_memory_limit_with_the_same_values():
    x = torch.tensor([PAPER_OPTIMUM] * 5, dtype=torch.float64) * torch.linspace(0.97, 1.03, 5).unsqueeze(-1)
    small = UBETEvaluator(max_memory_gb=2.5e-4)  # room for 2 designs per chunk
    assert small._chunk(torch.float64) == 2
    torch.testing.assert_close(small.evaluate(x).power, UBETEvaluator().evaluate(x).power, rtol=1e-14, atol=0)
    with pytest.raises(ResourceError, match=r"histories of 5 design\(s\)"):
        small.histories(x, n_time=200)


def test_an_empty_batch_gives_empty_results_of_the_right_shape():
    r = UBETEvaluator().evaluate(torch.empty(0, 8, dtype=torch.float64))
    assert isinstance(r, UBETResult) and r.lift.shape == (0,) and r.power.dtype == torch.float64
    assert UBETEvaluator().evaluate(torch.empty(3, 0, 8)).power.shape == (3, 0)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_precision_is_refused_with_the_reason(dtype):
    with pytest.raises(TypeError, match=r"half precision puts the lift about 3 % off; pass float32 or float64"):
        UBETEvaluator().evaluate(torch.tensor([PAPER_OPTIMUM], dtype=dtype))


def test_wrong_arguments_raise_the_domain_error():
    with pytest.raises(ConfigError, match=r"^resolution must be a wingbo Resolution .*got 'x'$"):
        UBETEvaluator(resolution="x")
    from wingbo.optim.registry import make_optimizer
    from wingbo.problems.hover import HoverProblem

    with pytest.raises(ConfigError, match=r"^make_optimizer\('bo', \.\.\.\): problem must be a wingbo Problem"):
        make_optimizer("bo", None)
    with pytest.raises(ConfigError, match=r"seed must be a non-negative integer, got 1.5 \(a seed is never rounded\)"):
        make_optimizer("sobol", HoverProblem(), seed=1.5)
    assert make_optimizer("sobol", HoverProblem(), seed=2.0).seed == 2


# ----------------------------------------------------------------------------- input files
def test_a_json_design_with_a_key_twice_is_refused(tmp_path, capsys):
    body = ", ".join(f'"{c}": {v}' for c, v in zip(COLUMNS, PAPER_OPTIMUM))
    path = tmp_path / "d.json"
    path.write_text("[{" + body + ', "f_hz": 9.0}]')
    [line] = one_line(capsys, ["evaluate", "--input", path, *FAST])
    assert line == f"wingbo evaluate: error: {path}: cannot read as json: key 'f_hz' appears twice in one object " \
                   "(each key must appear once)"
    path.write_text("[{" + body + "}]")
    assert main(["evaluate", "--input", str(path), *FAST]) == 0


def test_output_equal_to_input_is_refused_and_the_input_kept(tmp_path, capsys):
    path = tmp_path / "d.csv"
    path.write_text(",".join(COLUMNS) + "\n" + ",".join(map(str, PAPER_OPTIMUM)) + "\n")
    before = path.read_bytes()
    [line] = one_line(capsys, ["evaluate", "--input", path, "--output", tmp_path / "." / "d.csv", *FAST])
    assert line == f"wingbo evaluate: error: --output {tmp_path / '.' / 'd.csv'} is the input file {path}; write " \
                   "the results to another file"
    assert path.read_bytes() == before


def test_an_output_file_in_a_missing_folder_is_refused_before_the_work(tmp_path, capsys):
    lines = one_line(capsys, ["bench", "--quick", "--json", tmp_path / "missing" / "b.json"])
    assert lines == ["wingbo bench: note: the command is now 'wingbo speed' (same options); running it",
                     f"wingbo bench: error: --json {tmp_path / 'missing' / 'b.json'}: the folder "
                     f"{tmp_path / 'missing'} does not exist; create it first or choose another path (checked "
                     "before the work starts)"]
    [line] = one_line(capsys, ["speed", "--json", tmp_path / "missing" / "b.json"])
    assert line.startswith("wingbo speed: error: --json")


@pytest.mark.parametrize("case", ["bytes", "folder", "empty"])
@pytest.mark.parametrize("command", ["compare", "benchmark"])
def test_a_config_that_is_not_a_config_is_one_line(tmp_path, capsys, case, command):
    path = tmp_path / "c.toml"
    if case == "bytes":
        path.write_bytes(bytes(range(256)) * 4)
    elif case == "folder":
        path.mkdir()
    else:
        path.write_text("# nothing\n")
    [line] = one_line(capsys, [command, "--config", path, "--out", tmp_path / "out"])
    want = {"bytes": "not a text (TOML) file", "folder": "is a folder, not a config file",
            "empty": "the config file holds no settings (empty); write the settings, or leave --config out for "
                     "the default"}[case]
    assert line == f"wingbo {command}: error: {path}: {want}"
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("case", ["duplicate", "not-json", "no-design", "meaningless", "missing"])
def test_reproduce_checks_the_best_design_file_first_and_creates_nothing(tmp_path, capsys, case):
    path = tmp_path / "bad.json"
    design = dict(zip(COLUMNS, PAPER_OPTIMUM))
    if case == "duplicate":
        path.write_text('{"design": {"r0_mm": 1, ' + json.dumps(design)[1:] + "}")
    elif case == "not-json":
        path.write_text("{design")
    elif case == "no-design":
        path.write_text('{"p_star_w_per_g": 1.0}')
    elif case == "meaningless":
        path.write_text(json.dumps({"design": {**design, "theta_tip_deg": 120.0}}))
    out = tmp_path / "out"
    [line] = one_line(capsys, ["reproduce", "--quick", "--no-progress", "--best-design", path, "--out", out])
    assert line.startswith(f"wingbo reproduce: error: --best-design {path}: ")
    assert {"duplicate": "key 'r0_mm' appears twice", "not-json": "not valid JSON", "no-design": "no design found",
            "meaningless": "theta_tip_deg", "missing": "no such best-design file"}[case] in line
    assert not out.exists()


def test_the_common_flags_agree_across_commands():
    from wingbo.cli.main import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    flags = {name: {o for a in p._actions for o in a.option_strings} for name, p in sub.items()}
    for name in ("evaluate", "optimize", "dataset", "reproduce", "compare", "benchmark", "speed"):
        assert "--no-progress" in flags[name], name
    for name in ("evaluate", "optimize", "dataset", "speed"):
        assert "--device" in flags[name], name
    for name in ("optimize", "dataset"):
        assert "--seed" in flags[name], name
    for name in ("reproduce", "compare", "benchmark", "dataset"):
        assert "--out" in flags[name], name


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_runs_flags_a_gap_in_eval_index(tmp_path, capsys):
    from wingbo.optim.baselines import RandomSearch
    from wingbo.problems.base import FunctionProblem
    from wingbo.records import PARTS_DIR
    from wingbo.runner import RunOptions, run

    p = FunctionProblem(lambda x: ((x - 0.2).pow(2).sum(-1), (1 - x.sum(-1)).unsqueeze(-1)), lower=[0, 0],
                        upper=[1, 1], constraint_names=["c"], name="toy")
    d = tmp_path / "r"
    run(p, RandomSearch.from_problem(p, seed=0), 8, d, progress=False, fsync=False, options=RunOptions(compact=False))
    for i in (3, 4):
        os.unlink(d / PARTS_DIR / f"{i:08d}-{i:08d}.parquet")
    assert main(["runs", str(d)]) == 0
    out, err = capsys.readouterr()
    assert err == (f"wingbo runs: warning: {d}: evaluation(s) 3-4 missing (a gap in eval_index); to keep its "
                   f"consistent records and resume: wingbo runs repair {d}\n")
    assert "(gap: 3-4)" in out
    assert main(["runs", "--strict", str(d)]) == 2


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_resuming_with_the_default_resolution_given_explicitly_is_accepted(tmp_path, capsys):
    d = tmp_path / "r"
    base = ["optimize", "--method", "sobol", "--no-progress", "--quiet", "--run-dir", str(d)]
    assert main([*base, "--budget", "2"]) == 0
    assert main([*base, "--budget", "3", "--n-span", "6", "--n-time", "20"]) == 0  # the defaults, spelled out
    [line] = one_line(capsys, [*base, "--budget", "4", "--n-span", "7"])
    assert line.startswith(f"wingbo optimize: error: {d} was run with --n-span the default 6, not 7")


def test_a_large_table_is_evaluated_in_chunks_under_a_bar_with_the_same_values(monkeypatch, capsys):
    import numpy as np
    import pandas as pd

    import wingbo.cli.evaluate as ev
    from wingbo.problems.hover import HoverProblem

    monkeypatch.setattr(ev, "PROGRESS_CHUNK", 3)
    problem = HoverProblem()
    d = pd.DataFrame([list(PAPER_OPTIMUM)] * 7, columns=list(COLUMNS)) * np.linspace(0.98, 1.02, 7)[:, None]
    pd.testing.assert_frame_equal(ev.evaluate_table(problem, d, progress=True), ev.evaluate_table(problem, d))
    assert "wingbo evaluate:" in capsys.readouterr().err


def test_a_run_killed_before_its_metadata_leaves_only_the_lock_and_starts_again(tmp_path, capsys):
    d = tmp_path / "r"
    d.mkdir()
    (d / ".lock").write_text("")  # a kill between taking the lock and writing run.json
    assert main(["optimize", "--method", "sobol", "--budget", "2", "--no-progress", "--quiet", "--run-dir", str(d),
                 *FAST]) == 0
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    [line] = one_line(capsys, ["optimize", "--method", "sobol", "--run-dir", tmp_path / "other", *FAST])
    assert "exists, is not empty and is not a wingbo run directory" in line
