"""Every ``wingbo`` command line that the README and the guides show parses with the command
line's own parser, so a renamed command, flag or choice fails here (nothing is run)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from wingbo.cli.main import COMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: commands the pages name that another branch adds (the speed benchmark's new name); the
#: integrator empties this once that branch is merged
PENDING_COMMANDS: frozenset[str] = frozenset()


def command_lines() -> list:
    out = []
    for page in PAGES:
        for block in re.findall(r"^```(?:bash|sh|console)\n(.*?)^```", page.read_text(), flags=re.S | re.M):
            for line in block.replace("\\\n", " ").splitlines():
                for part in line.split("&&"):
                    words = shlex.split(part, comments=True)
                    if words and words[0].endswith("wingbo") and words[0] in ("wingbo", ".venv/bin/wingbo"):
                        out.append(pytest.param(words[1:], id=f"{page.stem}: {' '.join(words[:4])}"))
    return out


def test_the_pages_show_commands():
    assert len(command_lines()) > 30


@pytest.mark.parametrize("argv", command_lines())
def test_the_command_parses(argv):
    if argv and argv[0] in PENDING_COMMANDS and argv[0] not in COMMANDS:
        pytest.skip(f"'wingbo {argv[0]}' comes with another branch")
    try:
        args = build_parser(argv).parse_args(argv)
    except SystemExit as exc:  # argparse's error exit (status 2): the shown command is wrong
        pytest.fail(f"'wingbo {' '.join(argv)}' does not parse (exit {exc.code})")
    assert args.command == argv[0]
