"""``python -m wingbo.cli`` is the ``wingbo`` command."""

from __future__ import annotations

import runpy
import sys

import pytest


def test_python_m_wingbo_cli_runs_the_command(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["wingbo", "--help"])
    with pytest.raises(SystemExit) as info:
        runpy.run_module("wingbo.cli", run_name="__main__")
    assert info.value.code == 0 and "speed" in capsys.readouterr().out
