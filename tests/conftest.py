"""Shared fixtures of the core acceptance suite (small on purpose).

Reference numbers live in the test files themselves, each with the section of docs/model.md
it comes from; nothing here reads any document at run time.
"""

from __future__ import annotations

import pytest
import torch

from wingbo.physics import Resolution, UBETEvaluator
from wingbo.space import PAPER_OPTIMUM


@pytest.fixture(scope="session")
def chi_star() -> torch.Tensor:
    """The paper's Table 2 optimum (docs/model.md §1), ``1 x 8`` float64, display units."""
    return torch.tensor([PAPER_OPTIMUM], dtype=torch.float64)


@pytest.fixture(scope="session")
def converged_evaluator() -> UBETEvaluator:
    return UBETEvaluator(Resolution.converged())


@pytest.fixture(scope="session")
def converged_at_optimum(converged_evaluator, chi_star):
    """``UBETResult`` at chi* with ``Resolution.converged()`` (computed once per session)."""
    return converged_evaluator.evaluate(chi_star)


class PauseHook:
    """The runner's and dataset job's documented test hook (``wingbo._util.pause``): a job in a
    subprocess pauses after a fixed amount of work, so a test signals it at a point it controls
    instead of racing the machine's speed."""

    def __init__(self, folder) -> None:
        self.folder = folder

    def env(self, after: int) -> dict[str, str]:
        """Environment variables that make a job pause after ``after`` units of work."""
        from wingbo._util.pause import PAUSE_AFTER_ENV, PAUSE_DIR_ENV

        return {PAUSE_AFTER_ENV: str(after), PAUSE_DIR_ENV: str(self.folder)}

    def wait(self, proc, n: int = 1, hang_timeout: float = 300.0) -> list[str]:
        """Wait until ``n`` jobs have paused (their marker files exist); fails if ``proc`` ends
        first. ``hang_timeout`` only bounds a hang: the jobs pause after fixed work, whatever
        the machine's speed. Returns the paused jobs' labels."""
        import time

        deadline = time.monotonic() + hang_timeout
        while True:
            labels = sorted(p.name[: -len(".paused")] for p in self.folder.glob("*.paused"))
            if len(labels) >= n:
                return labels
            if proc.poll() is not None:
                out = proc.communicate()
                pytest.fail(f"the process ended (exit status {proc.returncode}) before {n} job(s) paused: {out}")
            if time.monotonic() > deadline:
                pytest.fail(f"no {n} paused job(s) after {hang_timeout} s (hung?)")
            time.sleep(0.02)


@pytest.fixture
def pause_hook(tmp_path) -> PauseHook:
    return PauseHook(tmp_path / "pause")


#: the files that take longest in the full tier, longest first. They are collected first, so that
#: ``--dist loadfile`` (which hands files to the workers in collection order) starts them at once
#: instead of leaving one worker with a long file at the end while the other idles.
LONG_FILES = ("tests/optim/test_contract.py", "tests/test_readme_examples.py", "tests/jobs/test_compare_ray.py",
              "tests/jobs/test_compare.py", "tests/jobs/test_studies.py", "tests/jobs/test_dataset_ray.py",
              "tests/jobs/test_studies_runs.py", "tests/cli/test_readonly.py", "tests/surrogates/test_contract.py",
              "tests/optim/test_peers.py", "tests/jobs/test_benchmark.py")


def pytest_collection_modifyitems(items) -> None:
    """Tests that start a Ray cluster belong to the full tier (``-m "not slow"`` skips them); the
    ``LONG_FILES`` come first (a stable sort: every other test keeps its place)."""
    for item in items:
        if item.get_closest_marker("ray") is not None:
            item.add_marker(pytest.mark.slow)
    rank = {name: k for k, name in enumerate(LONG_FILES)}
    items.sort(key=lambda item: rank.get(item.nodeid.partition("::")[0], len(rank)))
