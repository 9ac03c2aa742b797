"""A dataset folder has one writer at a time, a stale part is quarantined (never overwritten), and a
write stopped by the file-size limit is one line, exit 2, resumable."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from wingbo.cli import main
from wingbo.errors import DatasetError
from wingbo.jobs.dataset import DatasetConfig, make_dataset, read_card, read_dataset
from wingbo.records.lock import folder_lock

SMALL = dict(n=300, chunk_size=128, batch_size=64)
FAST = ["--n-span", "4", "--n-time", "8"]
REPO = Path(__file__).resolve().parents[2]


def test_a_second_writer_on_a_dataset_folder_is_refused_and_changes_nothing(tmp_path, capsys):
    out = tmp_path / "ds"
    out.mkdir()
    with folder_lock(out, "dataset folder", DatasetError, DatasetError):  # another `wingbo dataset` at work
        with pytest.raises(DatasetError, match=rf"^{out} is in use by another process"):
            make_dataset(DatasetConfig(**SMALL, seed=1), out, progress=False)
        rc = main(["dataset", "--n", "300", "--chunk-size", "128", "--seed", "2", "--out", str(out), "--no-progress",
                   *FAST])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1
        assert err.startswith(f"wingbo dataset: error: {out} is in use by another process")
        assert sorted(p.name for p in out.iterdir()) == [".lock"]  # no card, no part
    assert make_dataset(DatasetConfig(**SMALL, seed=2), out, progress=False).rows == 300
    assert read_card(out)["settings"]["seed"] == 2


def test_a_foreign_part_is_quarantined_before_its_chunk_is_recomputed(tmp_path):
    ref, other, out = tmp_path / "ref", tmp_path / "other", tmp_path / "out"
    make_dataset(DatasetConfig(**SMALL, seed=7), ref, progress=False)
    make_dataset(DatasetConfig(**SMALL, seed=8), other, progress=False)
    out.mkdir()
    for p in ref.iterdir():
        if not p.name.startswith("."):
            (out / p.name).write_bytes(p.read_bytes())
    foreign = (other / "part-000001.parquet").read_bytes()
    (out / "part-000001.parquet").write_bytes(foreign)
    with pytest.warns(RuntimeWarning, match=r"moved part-000001\.parquet \(not a valid part of this dataset\)"):
        s = make_dataset(DatasetConfig(**SMALL, seed=7), out, progress=False)
    assert (s.chunks_computed, s.chunks_skipped) == (1, 2)
    kept = list((out / "quarantine").rglob("part-000001.parquet"))
    assert len(kept) == 1 and kept[0].read_bytes() == foreign  # set aside, not overwritten
    pd.testing.assert_frame_equal(read_dataset(out), read_dataset(ref), check_exact=True)


def _limited(limit_bytes: int):
    def pre():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, resource.RLIM_INFINITY))
    return pre


def _wingbo(args, limit=None):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "wingbo.cli", *args], capture_output=True, text=True, env=env,
                          preexec_fn=None if limit is None else _limited(limit), timeout=300)


@pytest.mark.slow  # three subprocesses
def test_the_file_size_limit_during_a_dataset_is_one_line_and_the_rerun_completes(tmp_path):
    ref, out = tmp_path / "ref", tmp_path / "out"
    args = ["dataset", "--n", "300", "--chunk-size", "128", "--batch-size", "64", "--seed", "3", "--no-progress", *FAST]
    assert _wingbo([*args, "--out", str(ref)]).returncode == 0
    part = (ref / "part-000000.parquet").stat().st_size
    p = _wingbo([*args, "--out", str(out)], limit=part // 2)  # the card fits, a part does not
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr
    assert lines[0].startswith(f"wingbo dataset: error: {out / 'part-000000.parquet'}: cannot write (the "
                               "file-size limit is reached)")
    assert not list(out.glob("part-*.parquet")) and not list(out.glob(".*.tmp"))
    assert _wingbo([*args, "--out", str(out)]).returncode == 0
    pd.testing.assert_frame_equal(read_dataset(out), read_dataset(ref), check_exact=True)
