"""The ``egobox`` peer's pass-through of two of egobox's own settings (``infill_optimizer``,
``cstr_infill``): validated, handed to ``egobox.Egor`` as egobox's enum members, and a run
recorded before they existed resumes (``EgoboxOptimizer.options_before_added``)."""

from __future__ import annotations

import json

import pytest

from wingbo.optim.registry import make_optimizer, make_resumed_optimizer, missing_dependency
from wingbo.problems.registry import make_problem
from wingbo.records import RUN_FILE, read_metadata
from wingbo.runner import RunOptions, run

pytestmark = pytest.mark.skipif(missing_dependency("egobox") is not None,
                                reason=str(missing_dependency("egobox")))


def test_the_options_are_validated_and_default_to_egoboxs_own():
    from wingbo.optim.peers.egobox_ego import EgoboxConfig

    with pytest.raises(ValueError, match=r"infill_optimizer must be one of \('cobyla', 'slsqp'\), got 'lbfgs'"):
        EgoboxConfig(infill_optimizer="lbfgs")
    with pytest.raises(ValueError, match=r"cstr_infill must be true or false, got 1"):
        EgoboxConfig(cstr_infill=1)
    import egobox

    # egobox's documented defaults (Egor's docstring): COBYLA, no probability-of-feasibility factor
    assert (EgoboxConfig().infill_optimizer, EgoboxConfig().cstr_infill) == ("cobyla", False)
    assert egobox.InfillOptimizer.COBYLA is not egobox.InfillOptimizer.SLSQP


@pytest.mark.parametrize("options, expected", [({}, ("COBYLA", False)),
                                               ({"infill_optimizer": "slsqp", "cstr_infill": True}, ("SLSQP", True))])
def test_the_options_reach_egor(options, expected, monkeypatch):
    import egobox

    problem = make_problem("tension-compression-string")
    opt = make_optimizer("egobox", problem, seed=0, n_doe=4, **options)
    real, seen = egobox.Egor, []

    def recording(xspecs, **kw):
        seen.append(kw)
        return real(xspecs, **kw)

    monkeypatch.setattr(egobox, "Egor", recording)
    for _ in range(5):  # 4 LHS points, then one egobox suggestion
        u = opt.ask(1)
        opt.tell(u, problem.evaluate(u))
    assert len(seen) == 1
    assert (seen[0]["infill_optimizer"], seen[0]["cstr_infill"]) == (getattr(egobox.InfillOptimizer, expected[0]),
                                                                     expected[1])
    assert opt.last_ask_info.get("phase") == "ego"  # egobox's point, not a fallback


def test_a_run_recorded_before_the_options_existed_resumes(tmp_path):
    problem = make_problem("tension-compression-string")
    run_dir = tmp_path / "r"
    opts = RunOptions(method="egobox")
    run(problem, make_optimizer("egobox", problem, seed=0, n_doe=4), 5, run_dir, progress=False, fsync=False,
        options=opts)
    meta = json.loads((run_dir / RUN_FILE).read_text())
    for key in ("infill_optimizer", "cstr_infill"):  # as a run.json from before 2026-12-17 evening
        del meta["optimizer"][key]
    (run_dir / RUN_FILE).write_text(json.dumps(meta))
    stored = read_metadata(run_dir)["optimizer"]
    opt, pinned = make_resumed_optimizer("egobox", problem, 0, {"n_doe": 4}, stored)
    assert pinned == {}  # this version's values are the before values: nothing to pin
    assert run(problem, opt, 6, run_dir, progress=False, fsync=False, options=opts).n_evaluations == 6
