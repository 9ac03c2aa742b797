"""The version lives in one place: ``wingbo.__version__``. pyproject.toml reads it, the command
line prints it, and the changelog's latest release names it."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import wingbo
from wingbo.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_pyproject_reads_the_version_from_the_package():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "wingbo.__version__"}
    assert re.fullmatch(r"\d+\.\d+\.\d+(?:[.-]?\w+)?", wingbo.__version__)


def test_wingbo_version_prints_it(capsys):
    try:
        main(["--version"])
    except SystemExit as exc:  # argparse's version action exits 0
        assert exc.code == 0
    assert capsys.readouterr().out.strip() == f"wingbo {wingbo.__version__}"


def test_the_changelog_names_the_version():
    releases = re.findall(r"^## \[([^\]]+)\]", (ROOT / "CHANGELOG.md").read_text(), flags=re.M)
    assert releases[0] == "Unreleased" and releases[1] == wingbo.__version__
