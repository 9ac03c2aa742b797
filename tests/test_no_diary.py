"""No work-log wording in the README, the guides or the package: the documentation describes
the software, and the history of how it got there belongs in commit messages.

Flagged: screen numbers ("screen 12"), "session", issue numbers ("issue 8"), commit hashes in
prose, and dates outside the results (the results page, and the README's results table, carry
the date of each figure)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: folders not cleaned yet, to be emptied once their owners' branches are merged: bo's code is
#: being restructured on another branch, which rewrites its docstrings
NOT_YET_CLEANED: tuple[str, ...] = ()

PATTERNS = {
    "a screen number": re.compile(r"\bscreens? \d", re.I),
    "'session'": re.compile(r"\bsessions?\b", re.I),
    "an issue number": re.compile(r"\bissues? #?\d", re.I),
    "a commit hash": re.compile(r"(?<![\w.])(?=[0-9a-f]*\d)(?=(?:[0-9a-f]*[a-f]){2})[0-9a-f]{7,40}(?![\w.])"),
}
DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")
#: pages whose figures carry their dates
DATED_PAGES = ("docs/results.md",)


def files() -> list[Path]:
    out = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "docs").glob("*/*.md"))]
    out += sorted((ROOT / "wingbo").rglob("*.py"))
    return [p for p in out if not any(p.relative_to(ROOT).as_posix().startswith(d) for d in NOT_YET_CLEANED)]


def findings(rel: str, text: str) -> list[str]:
    """The flagged lines of ``text``, the content of the file ``rel`` (relative to the root)."""
    found = []
    for lineno, line in enumerate(text.splitlines(), 1):
        for what, pattern in PATTERNS.items():
            if pattern.search(line):
                found.append(f"{rel}:{lineno}: {what}: {line.strip()[:100]}")
        dated_ok = rel in DATED_PAGES or (rel == "README.md" and line.startswith("|"))
        if DATE.search(line) and not dated_ok:
            found.append(f"{rel}:{lineno}: a date: {line.strip()[:100]}")
    return found


def test_no_work_log_wording():
    found = [f for path in files() for f in findings(path.relative_to(ROOT).as_posix(), path.read_text())]
    assert not found, "work-log wording (describe the software; the history goes in commits):\n" + "\n".join(found)


@pytest.mark.parametrize("text", ["measured in screen 64", "this session's machine", "issue 8's targets",
                                  "fixed in a86c408", "since 2026-12-17"])
def test_the_patterns_catch_the_wording(text):
    assert findings("docs/bo.md", text)
    assert findings("README.md", text)


@pytest.mark.parametrize("text", ["a 0x1f77b4 colour", "u0 .. u7", "6442402994698568e-3", "the issue of a warning",
                                  "decade 1e-6 to 1e-3"])
def test_the_patterns_leave_the_software_alone(text):
    assert not findings("wingbo/space.py", text)


def test_dates_only_as_the_date_of_a_figure():
    row = "| 2.4 % | 2026-12-18 | `wingbo benchmark` |"
    assert not findings("README.md", row) and not findings("docs/results.md", "measured 2026-12-18")
    assert findings("README.md", "Since 2026-12-18 bo ...") and findings("docs/bo.md", row)
