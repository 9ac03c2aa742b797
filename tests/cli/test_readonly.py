"""Read-only destinations: one error line naming the path, exit status 2, existing files untouched.

Permissions must really be denied, which root ignores: as root the commands run as the user
``nobody`` through ``setpriv`` (util-linux); without root they run as they are; where neither
is possible the tests are skipped with the reason.

``nobody`` may not be able to read the clone (a clone under root's home or in a 0700 folder), so
the ``wingbo`` package is copied into the test's own world-readable folder and imported from
there; where ``nobody`` cannot run this Python interpreter with its packages at all, the tests
are skipped with the reason.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # each case starts wingbo as another user: the full tier only

FAST = ["--n-span", "4", "--n-time", "8"]
NOBODY = 65534
PACKAGE = Path(__file__).resolve().parents[2] / "wingbo"


def _prefix() -> list[str]:
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv: permissions cannot be denied here")
    return [setpriv, f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups"]


@pytest.fixture(scope="module")
def installed():
    """A folder every user may traverse, with a copy of the package (``src``), made and checked
    once for the module (each check starts a Python that imports torch)."""
    base = Path(tempfile.mkdtemp(prefix="wingbo-ro-"))
    base.chmod(0o755)
    src = base / "src"
    shutil.copytree(PACKAGE, src / "wingbo", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for p in (src, *src.rglob("*")):
        p.chmod(0o755 if p.is_dir() else 0o644)
    why = _cannot_run(_case(base, "probe")[0])
    if why:
        shutil.rmtree(base, ignore_errors=True)
        pytest.skip(why)
    yield base
    shutil.rmtree(base, ignore_errors=True)


def _case(base: Path, name: str) -> tuple[Path, Path]:
    """``base/name`` with a writable home and a folder ``ro`` of the test's own."""
    case = base / name
    case.mkdir(mode=0o755)
    case.chmod(0o755)
    home = case / "home"
    home.mkdir(mode=0o777)
    home.chmod(0o777)
    ro = case / "ro"
    ro.mkdir()
    return home, ro


@pytest.fixture
def world(installed, request):
    """``(base, home, ro)``: the shared copy of the package and this test's own home and ``ro``."""
    home, ro = _case(installed, request.node.name)
    yield installed, home, ro
    for p in (ro, *ro.rglob("*")):
        if p.is_dir():
            p.chmod(0o755)


def _env(home: Path) -> dict[str, str]:
    return {**os.environ, "HOME": str(home), "MPLCONFIGDIR": str(home / "mpl"), "TMPDIR": str(home),
            "PYTHONPATH": str(home.parent.parent / "src"), "PYTHONDONTWRITEBYTECODE": "1"}


def _cannot_run(home: Path) -> str | None:
    """Why the other user cannot run wingbo from the copy (None when it can)."""
    p = subprocess.run([*_prefix(), sys.executable, "-c", "import torch, pandas, wingbo.cli; print(wingbo.__file__)"],
                       capture_output=True, text=True, env=_env(home), cwd=home, timeout=300)
    if p.returncode != 0 or not p.stdout.strip().startswith(str(home.parent.parent / "src")):
        last = (p.stderr.strip().splitlines() or ["no output"])[-1]
        return (f"the user nobody cannot run {sys.executable} with wingbo's packages (the interpreter or its "
                f"site-packages are not readable by other users): {last}")
    return None


def wingbo(home: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*_prefix(), sys.executable, "-m", "wingbo.cli", *map(str, args)], capture_output=True,
                          text=True, env=_env(home), cwd=home, timeout=300)


def one_error_line(p: subprocess.CompletedProcess, *words: str) -> str:
    assert p.returncode == 2, (p.returncode, p.stderr[-3000:])
    lines = [ln for ln in p.stderr.splitlines() if "error:" in ln]  # (besides a "starting ..." line)
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert all(w in lines[0] for w in words), lines[0]
    return lines[0]


def snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(folder.rglob("*"))}


def freeze(folder: Path) -> None:
    for p in sorted(folder.rglob("*"), reverse=True) + [folder]:
        p.chmod(0o555 if p.is_dir() else 0o444)


def test_optimize_into_a_read_only_folder(world):
    base, home, ro = world
    freeze(ro)
    line = one_error_line(wingbo(home, "optimize", "--method", "sobol", "--budget", "3", "--run-dir", ro / "run",
                                 "--no-progress", *FAST), str(ro / "run"), "cannot create the run directory")
    assert "Permission denied" in line or "Read-only" in line
    one_error_line(wingbo(home, "optimize", "--method", "sobol", "--budget", "3", "--runs-root", ro / "runs",
                          "--no-progress", *FAST), str(ro / "runs"), "cannot create the run directory")
    assert snapshot(ro) == {}


def test_extending_a_read_only_run_touches_nothing(world):
    base, home, ro = world
    ro.chmod(0o777)
    p = wingbo(home, "optimize", "--method", "sobol", "--budget", "3", "--run-dir", ro / "run", "--no-progress",
               *FAST)
    assert p.returncode == 0, p.stderr
    freeze(ro)
    before = snapshot(ro)
    one_error_line(wingbo(home, "optimize", "--run-dir", ro / "run", "--budget", "6", "--no-progress"),
                   str(ro / "run"))
    assert snapshot(ro) == before


def test_dataset_compare_and_evaluate_outputs(world, tmp_path):
    base, home, ro = world
    freeze(ro)
    one_error_line(wingbo(home, "dataset", "--n", "8", "--chunk-size", "8", "--out", ro / "ds", "--no-progress",
                          *FAST), str(ro / "ds"), "cannot create the dataset folder")
    cfg = home / "c.toml"
    cfg.write_text('budget = 2\nseeds = [0]\nmethods = ["random"]\n[problem]\nn_span = 4\nn_time = 8\n')
    one_error_line(wingbo(home, "compare", "--config", cfg, "--out", ro / "cmp", "--no-progress"),
                   str(ro / "cmp"), "cannot create the results folder")
    one_error_line(wingbo(home, "evaluate", "--output", ro / "out.csv", *FAST), str(ro / "out.csv"), "cannot write")
    assert snapshot(ro) == {}
