"""Ctrl-C at any moment of a command, imports included: one line, exit status 130, no traceback.

The interrupt is raised at a point the test controls (an import hook that raises
``KeyboardInterrupt`` when a given module is imported), not by a timed signal.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from wingbo.cli import main

pytestmark = pytest.mark.slow  # each case starts a Python process: the full tier only

#: raise KeyboardInterrupt when MODULE is first imported (as Ctrl-C during that import would)
HOOK = textwrap.dedent("""
    import sys
    class _CtrlC:
        def find_spec(self, name, path=None, target=None):
            if name == {module!r}:
                raise KeyboardInterrupt
            return None
    sys.meta_path.insert(0, _CtrlC())
""")


def python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)


def assert_one_interrupted_line(p: subprocess.CompletedProcess) -> None:
    assert p.returncode == 130, (p.returncode, p.stderr[-2000:])
    assert "Traceback" not in p.stderr, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].endswith("interrupted"), p.stderr


@pytest.mark.parametrize("module", ["torch", "pandas", "wingbo.physics"])
def test_the_command_interrupted_while_importing(module):
    # ``python -m wingbo.cli evaluate ...``, interrupted while it imports ``module``
    p = python(HOOK.format(module=module) + "sys.argv = ['wingbo', 'evaluate', '--n-span', '4', '--n-time', '8']\n"
               "import runpy\nrunpy.run_module('wingbo.cli', run_name='__main__')\n")
    assert_one_interrupted_line(p)
    assert p.stderr.strip() in ("wingbo: interrupted", "wingbo evaluate: interrupted")


def test_the_installed_entry_point_interrupted_in_a_command_module(monkeypatch, capsys):
    import importlib

    real = importlib.import_module

    def ctrl_c(name, *a, **kw):
        if name == "wingbo.cli.optimize":
            raise KeyboardInterrupt
        return real(name, *a, **kw)

    monkeypatch.setattr(importlib, "import_module", ctrl_c)
    assert main(["optimize", "--budget", "3"]) == 130
    assert capsys.readouterr().err == "wingbo: interrupted\n"


def test_a_comparison_worker_interrupted_while_importing():
    from wingbo.jobs.grid.workers import WORKER_CODE

    p = python(HOOK.format(module="wingbo.jobs.grid.workers") + WORKER_CODE)
    assert p.returncode == 130 and p.stderr == "", p.stderr  # silent: the driver says "interrupted"
