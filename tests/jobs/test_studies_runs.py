"""The design studies as jobs: resume after a kill or Ctrl-C without rerunning finished points,
and Ray's points equal to the local ones (a module of its own, so that the slow tier spreads the
studies' subprocess tests over both workers)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wingbo.jobs.grid.config import run_dir_for
from wingbo.jobs.studies import RobustnessConfig, run_study
from wingbo.jobs.studies.base import POINT_FILE
from wingbo.jobs.studies.config import mass_label
from wingbo.space import PAPER_OPTIMUM

COARSE = {"n_span": 4, "n_time": 8}
ROOT = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------------------- resume
def _finished(out: Path) -> list[float]:
    """The masses whose point has finished (its point file exists)."""
    return [m for m in (4.0, 8.0, 16.0) if (run_dir_for(out, mass_label(m), 0) / POINT_FILE).is_file()]


def _stamps(out: Path, masses: list[float]) -> dict[float, str]:
    """When each point of ``masses`` finished (its point file's stamp)."""
    return {m: json.loads((run_dir_for(out, mass_label(m), 0) / POINT_FILE).read_text())["finished"] for m in masses}


def _run_until_one_more_point_and_signal(cmd, env, out: Path, sig) -> str:
    """Starts ``cmd``, waits until a point beyond those finished now has finished, sends ``sig``
    to its process group (the driver and its worker, as a kill or a terminal's Ctrl-C would)
    and returns what the driver wrote to stderr."""
    before = len(_finished(out))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 300
    while len(_finished(out)) <= before and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert len(_finished(out)) > before, proc.stderr.read() if proc.poll() is not None else "no point finished in time"
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:  # the last point finished and the study ended before the signal
        pass
    proc.wait(timeout=120)
    return proc.stderr.read()


@pytest.mark.slow
def test_a_study_resumes_after_a_kill_and_a_ctrl_c_without_rerunning_finished_points(tmp_path):
    """SIGKILL of the driver and its worker after a point has finished, then Ctrl-C (SIGINT) of
    the rerun after one more has: each rerun skips the points finished before it and computes
    the rest, and no finished point is recomputed."""
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "wingbo.cli", "study", "mass-sweep", "--masses", "4,8,16", "--budget", "20",
           "--space", "scaling-law", "--out", str(out), "--no-progress"]
    cfg = tmp_path / "c.toml"
    cfg.write_text('n_sobol = 64\nn_starts = 2\n[problem]\nspace = "scaling-law"\nn_span = 4\nn_time = 8\n')
    cmd += ["--config", str(cfg)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    _run_until_one_more_point_and_signal(cmd, env, out, signal.SIGKILL)
    # how many points a signal leaves finished depends on the machine's speed (one, usually; all
    # three on a fast machine, whose in-flight points finish cleanly on Ctrl-C): the test asserts
    # what holds in every case, that a rerun skips each finished point and computes the rest
    done = _finished(out)
    stamps = _stamps(out, done)
    if len(done) < 3:
        err = _run_until_one_more_point_and_signal(cmd, env, out, signal.SIGINT)
        assert f"{len(done)} already complete, {3 - len(done)} to run" in err
        done = _finished(out)
        assert set(stamps) < set(done)
        assert _stamps(out, list(stamps)) == stamps  # not recomputed
        stamps = _stamps(out, done)
    rerun = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{len(done)} already complete, {3 - len(done)} to run" in rerun.stderr
    assert _stamps(out, list(stamps)) == stamps  # not recomputed
    assert _finished(out) == [4.0, 8.0, 16.0]


@pytest.mark.slow
def test_a_study_on_ray_equals_the_local_one(tmp_path):
    pytest.importorskip("ray")
    cfg = RobustnessConfig(problem=COARSE, design=PAPER_OPTIMUM, tolerances={"f_hz": 0.2}, n_samples=128, n_crn=16,
                           alphas=(0.1,), maxiter=5)
    local = run_study(cfg, tmp_path / "local", workers=2, progress=False, fsync=False)
    ray = run_study(cfg, tmp_path / "ray", backend="ray", workers=2, progress=False, fsync=False)
    assert local.status == ray.status == "completed"
    drop = lambda p: {k: v for k, v in p.items() if k != "seconds"}  # noqa: E731
    assert {k: drop(v) for k, v in local.points.items()} == {k: drop(v) for k, v in ray.points.items()}
