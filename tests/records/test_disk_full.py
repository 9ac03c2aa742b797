"""Writes stopped by a full disk or the file-size limit: one line naming the file, exit 2, nothing
on disk changed, the run resumable (at compaction, at a part, at the first metadata)."""

from __future__ import annotations

import errno
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from wingbo._util import atomic_files
from wingbo.cli import main
from wingbo.errors import StorageFullError, storage_full
from wingbo.records import PARTS_DIR, read_metadata, read_run

REPO = Path(__file__).resolve().parents[2]
COLUMNS = ["eval_index", "iteration", "batch_position", "u0", "u1", "objective", "feasible"]

# a 2-d run of 120 evaluations: its one-row parts and its checkpoint are smaller than their merge
SCRIPT = """
import resource, signal, sys
from wingbo.optim.baselines import RandomSearch
from wingbo.problems.base import FunctionProblem
from wingbo.runner import run
from wingbo.errors import WingboError
p = FunctionProblem(lambda x: ((x - 0.2).pow(2).sum(-1), (1 - x.sum(-1)).unsqueeze(-1)), lower=[0, 0],
                    upper=[1, 1], constraint_names=["c"], name="toy")
limit = int(sys.argv[2])
if limit:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))
try:
    s = run(p, RandomSearch.from_problem(p, seed=4), 120, sys.argv[1], batch_size=2, progress=False, fsync=False)
except WingboError as exc:
    print(type(exc).__name__ + ": " + str(exc), file=sys.stderr)
    sys.exit(2)
print(s.status)
"""


def _script(run_dir, limit=0):
    return subprocess.run([sys.executable, "-c", SCRIPT, str(run_dir), str(limit)], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)


@pytest.mark.slow  # three subprocesses of 120 evaluations
def test_the_file_size_limit_at_compaction_keeps_every_part_and_the_rerun_finishes(tmp_path):
    ref, d = tmp_path / "ref", tmp_path / "d"
    assert _script(ref).stdout.strip() == "completed"
    merged = next((ref / PARTS_DIR).glob("*.parquet")).stat().st_size
    ckpt = (ref / "checkpoint.pt").stat().st_size
    assert ckpt < merged
    p = _script(d, limit=(ckpt + merged) // 2)  # every one-row part and the checkpoint fit; the merged part does not
    assert p.returncode == 2 and "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"StorageFullError: {d / PARTS_DIR / '00000000-00000119.parquet'}"
                                                   ": cannot write (the file-size limit is reached)")
    assert len(list((d / PARTS_DIR).glob("*.parquet"))) == 120 and not list((d / PARTS_DIR).glob(".*"))
    assert _script(d).stdout.strip() == "completed"
    pd.testing.assert_frame_equal(read_run(d)[COLUMNS], read_run(ref)[COLUMNS])


@pytest.mark.slow  # two optimize commands
def test_a_full_disk_in_optimize_is_one_line_exit_2_and_the_run_resumes(tmp_path, capsys, monkeypatch):
    d = tmp_path / "r"
    args = ["optimize", "--method", "sobol", "--budget", "6", "--no-progress", "--quiet", "--n-span", "4",
            "--n-time", "8", "--run-dir", str(d)]
    real = atomic_files.os.replace
    calls = {"n": 0}

    def replace(src, dst):
        calls["n"] += 1
        if calls["n"] == 6:  # the disk fills up after a few writes
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(src))
        return real(src, dst)

    monkeypatch.setattr(atomic_files.os, "replace", replace)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("wingbo optimize: error: ")
    assert "cannot write (no space left on the disk)" in err and "rerun the same command to resume" in err
    assert str(d) in err
    monkeypatch.setattr(atomic_files.os, "replace", real)
    assert main(args) == 0
    assert read_run(d)["eval_index"].tolist() == list(range(6)) and read_metadata(d)["status"] == "completed"


def test_storage_full_names_the_file_and_recognises_pyarrow_messages():
    e = storage_full(OSError(errno.EDQUOT, "Disk quota exceeded", "/x/y.parquet"))
    assert isinstance(e, StorageFullError) and str(e).startswith("/x/y.parquet: cannot write (the disk quota is "
                                                                 "exceeded)")
    e = storage_full(OSError("Error writing bytes to file. Detail: [errno 27] File too large"), "/x/p.parquet")
    assert str(e).startswith("/x/p.parquet: cannot write (the file-size limit is reached)") and e.path == "/x/p.parquet"
    assert storage_full(OSError(errno.EACCES, "Permission denied")) is None and storage_full(ValueError()) is None


def test_an_unwrapped_write_that_fills_the_disk_is_still_one_line(monkeypatch, capsys):
    import wingbo.cli.evaluate as ev

    def boom(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", "/full/out.csv")

    monkeypatch.setattr(ev, "write_table", boom)
    assert main(["evaluate", "--output", "/tmp/out.csv", "--n-span", "4", "--n-time", "8"]) == 2
    err = capsys.readouterr().err
    assert err == ("wingbo evaluate: error: /full/out.csv: cannot write (no space left on the disk); nothing already "
                   "on disk was changed; make room (or raise the limit) and rerun the same command to resume\n")
