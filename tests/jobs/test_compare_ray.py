"""The comparison and batch evaluation on Ray (a local cluster with 2 CPUs).

* a comparison on Ray gives the same samples as the local backend (same seeds);
* killing the driver (SIGKILL of ``wingbo compare --backend ray``) mid-run and rerunning
  completes every run with exactly ``budget`` rows, none lost or duplicated, equal to the
  uninterrupted local comparison;
* a failed run is reported and the others complete;
* ``RayEvaluator`` records exactly what ``LocalEvaluator`` records (timings aside).

Skipped (with the reason) only where Ray cannot be imported; CI installs ``wingbo[ray]``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

ray = pytest.importorskip("ray", reason="Ray is not installed here (pip install 'wingbo[ray]'); "
                                        "the Ray backend tests need it")

from wingbo.jobs.compare import config_from_dict, load_config, run_comparison, run_dir_for, run_one  # noqa: E402
from wingbo.records import read_metadata, read_run  # noqa: E402

pytestmark = [pytest.mark.ray, pytest.mark.slow]

VOLATILE = ("run_id", "eval_seconds", "ask_seconds", "timestamp")
DOC = {"name": "r", "budget": 12, "batch_size": 3, "seeds": [0, 1], "reference": "none",
       "problem": {"mass_g": 10.0, "n_span": 4, "n_time": 8}, "methods": ["sobol", "random"]}


def samples(df: pd.DataFrame) -> pd.DataFrame:
    return df[[c for c in df.columns if c not in VOLATILE]].reset_index(drop=True)


@pytest.fixture(scope="module")
def cluster():
    if ray.is_initialized():  # pragma: no cover - another module's cluster
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


def _assert_same_samples(cfg, out_a: Path, out_b: Path) -> None:
    for spec, seed in cfg.runs:
        a, b = read_run(run_dir_for(out_a, spec.label, seed)), read_run(run_dir_for(out_b, spec.label, seed))
        assert a["eval_index"].tolist() == list(range(cfg.budget))
        pd.testing.assert_frame_equal(samples(a), samples(b))


def test_ray_comparison_equals_local(cluster, tmp_path):
    cfg = config_from_dict(DOC)
    # in this process (isolate=False: the same samples for sobol and random, without 4 worker starts)
    local = run_comparison(cfg, tmp_path / "local", isolate=False, progress=False, fsync=False)
    remote = run_comparison(cfg, tmp_path / "ray", backend="ray", workers=2, progress=False, fsync=False)
    assert local.status == remote.status == "completed"
    assert {r["action"] for r in remote.runs} == {"started"}
    _assert_same_samples(cfg, tmp_path / "local", tmp_path / "ray")
    pd.testing.assert_frame_equal(
        pd.read_csv(tmp_path / "local" / "summary.csv").drop(columns=["ask_seconds_end", "ask_seconds_mean",
                                                                      "seconds_per_iteration"]),
        pd.read_csv(tmp_path / "ray" / "summary.csv").drop(columns=["ask_seconds_end", "ask_seconds_mean",
                                                                    "seconds_per_iteration"]))
    again = run_comparison(cfg, tmp_path / "ray", backend="ray", progress=False, fsync=False)
    assert {r["action"] for r in again.runs} == {"skipped"}


def test_failed_run_is_reported_on_ray(cluster, tmp_path):
    cfg = config_from_dict({**DOC, "budget": 3})
    other = config_from_dict({**DOC, "budget": 3, "seeds": [5]})
    run_one(other, "sobol", 5, tmp_path / "other", fsync=False)
    (tmp_path / "out" / "runs").mkdir(parents=True)
    run_dir_for(tmp_path / "other", "sobol", 5).rename(run_dir_for(tmp_path / "out", "sobol", 1))
    res = run_comparison(cfg, tmp_path / "out", backend="ray", progress=False, fsync=False)
    assert res.status == "incomplete"
    assert [(r["label"], r["seed"]) for r in res.failed] == [("sobol", 1)]
    assert "holds a different run" in res.failed[0]["error"]
    assert sorted((r["label"], r["seed"]) for r in res.runs if r["status"] == "completed") == [
        ("random", 0), ("random", 1), ("sobol", 0)]


# ---------------------------------------------------------------------------------------- RayEvaluator
@pytest.mark.parametrize("chunk_size", [1, 2])
def test_ray_evaluator_records_equal_local(cluster, tmp_path, chunk_size):
    from wingbo.optim.baselines import RandomSearch
    from wingbo.physics import Resolution
    from wingbo.problems.hover import HoverProblem
    from wingbo.parallel.ray import RayEvaluator
    from wingbo.evaluators import LocalEvaluator
    from wingbo.runner import run

    class GradRandom(RandomSearch):  # a gradient-wanting optimiser: the gradient columns are compared too
        wants_gradients = True

    problem = HoverProblem(mass_g=10.0, resolution=Resolution(n_span=4, n_time=8))
    out = {}
    for name, ev in (("local", LocalEvaluator()), ("ray", RayEvaluator(chunk_size=chunk_size))):
        opt = GradRandom(problem.dim, problem.n_constraints, seed=3)
        s = run(problem, opt, 10, tmp_path / name, batch_size=4, progress=False, evaluator=ev, fsync=False)
        assert s.status == "completed"
        out[name] = read_run(tmp_path / name)
    assert any(c.startswith("grad_objective_u") for c in out["ray"].columns)
    pd.testing.assert_frame_equal(samples(out["local"]), samples(out["ray"]))
    assert read_metadata(tmp_path / "ray")["evaluator"]["name"] == "ray"


# ---------------------------------------------------------------------------------------- the driver killed
# last in the module: the tests above reuse the Ray workers that test_ray_comparison_equals_local started
# (pytest runs a module's tests in file order); after the killed driver and its rerun they would start
# new ones (measured 2026-12-17: test_failed_run_is_reported_on_ray 17 s after this test, 1.7 s before)
def _raw_eval_indices(run_dir: Path) -> list[int]:
    """eval_index of every row in every part on disk (no de-duplication, unlike read_run)."""
    parts = sorted(p for p in (run_dir / "parts").glob("*.parquet") if not p.name.startswith("."))
    if not parts:
        return []
    return pa.concat_tables([pq.read_table(p, columns=["eval_index"]) for p in parts]).column(
        "eval_index").to_pylist()


def _wait_unlocked(run_dir: Path, hang_timeout: float = 120.0) -> None:
    """Wait until no process holds the run directory's lock (the runner's flock)."""
    import fcntl

    lock = run_dir / ".lock"
    if not lock.exists():
        return
    deadline = time.monotonic() + hang_timeout
    with open(lock, "a+") as fh:
        while True:
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
                return
            except BlockingIOError:
                if time.monotonic() > deadline:
                    pytest.fail(f"{run_dir} is still locked after {hang_timeout} s")
                time.sleep(0.05)


@pytest.mark.slow
def test_killing_the_driver_loses_nothing(cluster, tmp_path, pause_hook):
    # budget 12: the runs pause after 4 (a third), so the rerun both resumes and completes runs
    doc = {**DOC, "name": "kill", "budget": 12, "batch_size": 2}
    cfg_file = tmp_path / "kill.toml"
    cfg_file.write_text('name = "kill"\nbudget = 12\nbatch_size = 2\nseeds = [0, 1]\nreference = "none"\n'
                        'methods = ["sobol", "random"]\n[problem]\nmass_g = 10.0\nn_span = 4\nn_time = 8\n')
    cfg = config_from_dict(doc)
    assert cfg == load_config(cfg_file)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "wingbo.cli", "compare", "--config", str(cfg_file), "--out", str(out),
           "--backend", "ray", "--no-progress"]
    # the first driver connects to the test's cluster; its runs (Ray tasks, 2 at a time) pause after 4
    # recorded evaluations each (a hook the test controls: no race with the machine's speed), and the
    # driver is killed with SIGKILL there
    proc = subprocess.Popen(cmd + ["--address", cluster], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True, env={**os.environ, **pause_hook.env(4)})
    try:
        assert len(pause_hook.wait(proc, n=2)) == 2
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    # the cluster stops the dead driver's tasks: wait until they have let go of their run directories
    for spec, seed in cfg.runs:
        _wait_unlocked(run_dir_for(out, spec.label, seed))
    total = 0
    for spec, seed in cfg.runs:
        idx = _raw_eval_indices(run_dir_for(out, spec.label, seed))
        assert len(idx) == len(set(idx)), "duplicated rows on disk"
        assert idx == list(range(len(idx))), "a gap in the records"
        total += len(idx)
    assert total == 8, total
    statuses = [read_metadata(run_dir_for(out, s.label, k))["status"] for s, k in cfg.runs
                if run_dir_for(out, s.label, k).is_dir()]
    # killed mid-run: "running" (the process died) or "failed" (Ray stopped the worker with an exception)
    assert statuses and set(statuses) <= {"running", "failed", "interrupted"}, statuses

    # rerun the same command on the same cluster (starting a local cluster of its own costs 10-20 s
    # here; tests/jobs/test_dataset_ray.py runs that path)
    p = subprocess.run(cmd + ["--address", cluster, "--workers", "2"], capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stderr[-2000:]
    runs = json.loads((out / "comparison.json").read_text())["invocation"]["runs"]
    assert "resumed" in {r["action"] for r in runs} and {r["status"] for r in runs} == {"completed"}
    for spec, seed in cfg.runs:
        d = run_dir_for(out, spec.label, seed)
        idx = _raw_eval_indices(d)
        assert sorted(idx) == list(range(cfg.budget)), f"{d.name}: lost or duplicated rows"
        assert read_metadata(d)["status"] == "completed"
    # and the samples are those of uninterrupted runs in this process (the report is
    # test_ray_comparison_equals_local's)
    for spec, seed in cfg.runs:
        assert run_one(cfg, spec.label, seed, tmp_path / "local", fsync=False)["status"] == "completed"
    _assert_same_samples(cfg, out, tmp_path / "local")
