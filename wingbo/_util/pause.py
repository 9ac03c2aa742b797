"""A documented test hook: pause a long job at a point the caller controls.

Tests that interrupt or kill a job (Ctrl-C of ``wingbo compare``, SIGKILL of a run or a
dataset, killing a Ray driver) must not race the machine's speed: a job that finishes
before the signal arrives makes the test fail at random. With the two environment
variables below set, the job stops after a fixed amount of work and waits, so the test
signals a job that is certainly still running, after exactly that much work::

    WINGBO_PAUSE_AFTER=6            pause after 6 units of work of one job in this process
                                    (runner: recorded evaluations; dataset: written chunks)
    WINGBO_PAUSE_DIR=/some/folder   where the job writes ``<label>.paused`` when it pauses

While paused, the job sleeps until the file ``release`` appears in that folder (then it
goes on) or a signal ends it (Ctrl-C raises ``KeyboardInterrupt`` in the sleep, as
anywhere else). Unset, the hook costs one dictionary lookup per job. Nothing else in
wingbo reads these variables.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

__all__ = ["PausePoint", "PAUSE_AFTER_ENV", "PAUSE_DIR_ENV", "PAUSE_ENV_VARS"]

PAUSE_AFTER_ENV = "WINGBO_PAUSE_AFTER"
PAUSE_DIR_ENV = "WINGBO_PAUSE_DIR"
#: the variables a job that starts workers elsewhere (Ray tasks) passes on to them
PAUSE_ENV_VARS = (PAUSE_AFTER_ENV, PAUSE_DIR_ENV)


class PausePoint:
    """Counts units of work of one job; pauses once, after ``WINGBO_PAUSE_AFTER`` of them.

    label: names the marker file (``<label>.paused``), e.g. the run directory's name.
    """

    def __init__(self, label: str) -> None:
        after, folder = os.environ.get(PAUSE_AFTER_ENV), os.environ.get(PAUSE_DIR_ENV)
        self.after = int(after) if after and folder else None
        self.folder = Path(folder) if folder else None
        self.label = label
        self.count = 0

    def step(self, units: int = 1) -> None:
        """Add ``units`` of finished work; pause here if the threshold is reached now."""
        if self.after is None:
            return
        before, self.count = self.count, self.count + units
        if before < self.after <= self.count:
            self._pause()

    def _pause(self) -> None:
        assert self.folder is not None
        self.folder.mkdir(parents=True, exist_ok=True)
        marker = self.folder / f"{self.label}.paused"
        tmp = self.folder / f".{self.label}.paused.tmp"
        tmp.write_text(f"{self.count}\n")
        os.replace(tmp, marker)  # appears whole: the test may read the count at once
        release = self.folder / "release"
        while not release.exists():
            time.sleep(0.05)
