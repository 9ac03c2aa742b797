"""``wingbo compare`` and ``wingbo benchmark``'s exit status from their result (``grid_exit_status``)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from wingbo.cli.common import CommandError, grid_exit_status


def _result(status: str, failed: list[dict]) -> SimpleNamespace:
    return SimpleNamespace(status=status, failed=failed)


def test_completed_interrupted_and_failed_runs():
    assert grid_exit_status(_result("completed", [])) == 0
    assert grid_exit_status(_result("interrupted", [])) == 130
    failed = [{"label": "bo", "seed": 1, "error": "RunConfigError: runs/bo-seed1 holds a different run"},
              {"label": "cand", "seed": 0, "error": "ValueError: x"}]
    with pytest.raises(CommandError) as e:
        grid_exit_status(_result("incomplete", failed))
    assert str(e.value) == ("2 run(s) failed (bo-seed1, cand-seed0): RunConfigError: runs/bo-seed1 holds a "
                            "different run; rerun the same command to resume them")
