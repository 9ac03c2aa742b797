"""``wingbo speed`` (evaluator speed and accuracy) and its old name ``wingbo bench``."""

from __future__ import annotations

import json

from wingbo.cli import main
from wingbo.physics import Resolution


def test_accuracy_is_measured_against_a_finer_resolution():
    from wingbo.jobs.speed import accuracy

    coarse = accuracy(Resolution(n_span=4, n_time=8), Resolution(n_span=8, n_time=16), n=4)
    same = accuracy(Resolution(n_span=8, n_time=16), Resolution(n_span=8, n_time=16), n=4)
    assert coarse["n"] == 4 and coarse["max_rel_err_power"] > 0
    assert same["max_rel_err_lift"] == 0 and same["max_rel_err_power"] == 0


def test_bench_is_an_alias_that_names_speed_then_runs_it(tmp_path, capsys, monkeypatch):
    import wingbo.jobs.speed as speed

    calls = []
    monkeypatch.setattr(speed, "run_speed", lambda **kw: calls.append(kw) or {"device": kw["device"]})
    path = tmp_path / "b.json"
    assert main(["bench", "--quick", "--no-progress", "--json", str(path)]) == 0
    err = capsys.readouterr().err
    assert err == "wingbo bench: note: the command is now 'wingbo speed' (same options); running it\n"
    assert calls == [{"device": "cpu", "quick": True, "progress": False}]
    assert json.loads(path.read_text()) == {"device": "cpu"}
    assert main(["speed", "--quick", "--no-progress"]) == 0
    assert capsys.readouterr().err == ""
