"""The dataset generator (``wingbo.jobs.dataset``, ``wingbo dataset``): row count, schema and card,
determinism by seed, chunking (Sobol fast-forward = one long draw), resume after a kill,
histories and gradients, bounded memory, clear errors (old formats, foreign parts, rows on
disk), the CLI's warning for a sub-box outside the optimisation box. Sizes are tiny on purpose."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

import wingbo.jobs.dataset as ds
from wingbo.cli import main
from wingbo.jobs.dataset import DatasetConfig, make_dataset, read_card, read_dataset, sample_chunk
from wingbo.jobs.dataset.schema import HISTORY_COLUMNS
from wingbo.errors import DatasetError, DependencyError, DeviceError
from wingbo.problems.hover_spec import HoverSpec
from wingbo.problems.hover import OUTPUT_COLUMNS, HoverProblem
from wingbo.sampling import sobol, uniform
from wingbo.space import COLUMNS, TABLE1_SPACE

REPO = Path(__file__).resolve().parents[2]

# 3 chunks (128, 128, 44 rows), evaluator batches of 64
SMALL = dict(n=300, chunk_size=128, batch_size=64)


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "small"
    summary = make_dataset(DatasetConfig(**SMALL, seed=7), out, progress=False)
    return out, summary


# ----------------------------------------------------------------------------- rows, schema, card
def test_row_count_parts_and_index(small_dataset):
    out, summary = small_dataset
    assert summary.rows == 300 and summary.chunks_computed == 3 and summary.chunks_skipped == 0
    parts = sorted(p.name for p in out.glob("part-*.parquet"))
    assert parts == ["part-000000.parquet", "part-000001.parquet", "part-000002.parquet"]
    assert [pq.read_metadata(out / p).num_rows for p in parts] == [128, 128, 44]
    df = read_dataset(out)
    assert len(df) == 300
    np.testing.assert_array_equal(df["design_index"].to_numpy(), np.arange(300))
    assert not list(out.glob(".*.tmp"))


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_schema_names_dtypes_and_values(small_dataset):
    out, _ = small_dataset
    config = DatasetConfig(**SMALL, seed=7)
    df = read_dataset(out)
    schema = ds.dataset_schema(config)
    names = [c.name for c in schema]
    assert list(df.columns) == names
    assert names[:9] == ["design_index", *COLUMNS]
    assert [f"u{j}" for j in range(8)] == names[9:17]
    assert names[17:] == list(OUTPUT_COLUMNS)
    expected = {"double": "float64", "int64": "int64", "bool": "bool"}
    assert {c.name: expected[c.dtype] for c in schema} == {c: str(t) for c, t in df.dtypes.items()}
    # inputs: display units = from_unit(u); inside the box; u in [0, 1)
    u = df[[f"u{j}" for j in range(8)]].to_numpy()
    x = df[list(COLUMNS)].to_numpy()
    assert ((u >= 0) & (u < 1)).all()
    np.testing.assert_array_equal(x, TABLE1_SPACE.from_unit(torch.from_numpy(u.copy())).numpy())
    assert bool(TABLE1_SPACE.in_bounds(torch.from_numpy(x.copy())).all())
    # outputs agree with a direct evaluation of the same designs (to rounding)
    problem = HoverProblem()
    with torch.no_grad():
        direct = problem.output_columns(problem.evaluate_designs(torch.from_numpy(x.copy())))
    for name, values in direct.items():
        np.testing.assert_allclose(df[name].to_numpy(), values, rtol=1e-12, atol=1e-15, err_msg=name)


def test_dataset_card(small_dataset):
    out, _ = small_dataset
    card = read_card(out)
    assert card["status"] == "complete" and card["rows"] == 300 and card["n_chunks"] == 3
    s = card["settings"]
    assert (s["n"], s["sampler"], s["seed"], s["chunk_size"], s["batch_size"]) == (300, "sobol", 7, 128, 64)
    assert s["bounds"]["f_hz"] == [0.0, 30.0] and s["problem"]["scheme"] == "gauss"
    by_name = {c["name"]: c for c in card["schema"]}
    assert by_name["L_mm"]["unit"] == "mm" and by_name["f_hz"]["unit"] == "Hz"
    assert by_name["power_w"]["unit"] == "W" and by_name["p_star_w_per_g"]["unit"] == "W/g"
    assert by_name["feasible"]["dtype"] == "bool" and by_name["design_index"]["dtype"] == "int64"
    assert all(c["description"] for c in card["schema"])
    for pkg in ("wingbo", "torch", "numpy", "scipy", "pyarrow", "python"):
        assert card["package_versions"][pkg]
    (run,) = card["runs"]
    assert run["rows_computed"] == 300 and run["backend"] == "local" and run["rate"] > 0
    readme = (out / "README.md").read_text()
    assert "| `power_w` | double | W |" in readme and "complete" in readme
    meta = json.loads(pq.read_metadata(out / "part-000001.parquet").metadata[b"wingbo.dataset"])
    assert (meta["chunk"], meta["start"], meta["stop"]) == (1, 128, 256)
    assert meta["settings_hash"] == card["settings_hash"]


# ----------------------------------------------------------------------------- sampling and determinism
@pytest.mark.parametrize("chunk", [3, 64, 1000])
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_sobol_chunks_equal_one_long_draw(chunk):
    config = DatasetConfig(n=1000, chunk_size=chunk, seed=3)
    got = np.concatenate([sample_chunk(config, k) for k in range(config.n_chunks)])
    np.testing.assert_array_equal(got, sobol(1000, 8, seed=3).numpy())


def test_uniform_chunks_equal_one_draw():
    config = DatasetConfig(n=500, sampler="uniform", chunk_size=77, seed=11)
    got = np.concatenate([sample_chunk(config, k) for k in range(config.n_chunks)])
    np.testing.assert_array_equal(got, uniform(500, 8, seed=11).numpy())


def test_lhs_is_a_latin_hypercube_of_all_rows_whatever_the_chunks():
    n = 1000
    a = np.concatenate([sample_chunk(c, k) for c in [DatasetConfig(n=n, sampler="lhs", chunk_size=96, seed=2)]
                        for k in range(c.n_chunks)])
    b = sample_chunk(DatasetConfig(n=n, sampler="lhs", chunk_size=n, seed=2), 0)
    np.testing.assert_array_equal(a, b)
    assert ((a >= 0) & (a < 1)).all()
    for j in range(8):  # one point per stratum in every dimension
        np.testing.assert_array_equal(np.sort(np.floor(a[:, j] * n).astype(int)), np.arange(n))
    corr = np.corrcoef(a.T) - np.eye(8)
    assert np.abs(corr).max() < 0.15
    c = sample_chunk(DatasetConfig(n=n, sampler="lhs", chunk_size=n, seed=3), 0)
    assert not np.array_equal(b, c)


@pytest.mark.parametrize("sampler", ["sobol", "lhs", "uniform"])
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_determinism_by_seed(tmp_path, sampler):
    cfg = dict(n=40, chunk_size=16, batch_size=16, sampler=sampler)
    make_dataset(DatasetConfig(**cfg, seed=1), tmp_path / "a", progress=False)
    make_dataset(DatasetConfig(**cfg, seed=1), tmp_path / "b", progress=False)
    make_dataset(DatasetConfig(**cfg, seed=2), tmp_path / "c", progress=False)
    a, b, c = (read_dataset(tmp_path / k) for k in "abc")
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert not np.array_equal(a[list(COLUMNS)].to_numpy(), c[list(COLUMNS)].to_numpy())
    assert (a[list(COLUMNS)].to_numpy() != c[list(COLUMNS)].to_numpy()).all(axis=1).mean() > 0.9


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_values_do_not_depend_on_torch_threads(tmp_path):
    config = DatasetConfig(n=96, chunk_size=64, batch_size=32, seed=9)
    make_dataset(config, tmp_path / "t1", progress=False, threads=1)
    make_dataset(config, tmp_path / "t2", progress=False, threads=2)
    assert read_dataset(tmp_path / "t1", as_arrow=True).equals(read_dataset(tmp_path / "t2", as_arrow=True))
    assert [r["threads"] for r in read_card(tmp_path / "t2")["runs"]] == [2]


def test_sub_box(tmp_path):
    config = DatasetConfig(n=64, chunk_size=64, problem=HoverSpec(bounds=(("f_hz", 5, 10), ("theta_tip", 20, 40))))
    make_dataset(config, tmp_path / "d", progress=False)
    df = read_dataset(tmp_path / "d")
    assert df["f_hz"].between(5, 10).all() and df["theta_tip_deg"].between(20, 40).all()
    assert df["L_mm"].between(78.9, 188.3).all()
    assert read_card(tmp_path / "d")["settings"]["bounds"]["f_hz"] == [5.0, 10.0]
    with pytest.raises(ValueError, match="unknown parameter"):
        DatasetConfig(problem=HoverSpec(bounds=(("wing", 1, 2),)))


# ----------------------------------------------------------------------------- resume
class _Killed(Exception):
    pass


def _kill_after(n_chunks):
    seen = []

    def hook(k, rows):
        seen.append(k)
        if len(seen) >= n_chunks:
            raise _Killed(k)
    return hook


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_resume_after_interruption(tmp_path, small_dataset):
    ref_dir, _ = small_dataset
    config = DatasetConfig(**SMALL, seed=7)
    out = tmp_path / "r"
    with pytest.raises(_Killed):
        make_dataset(config, out, progress=False, on_chunk=_kill_after(1))
    card = read_card(out)
    assert card["status"] == "incomplete" and card["rows"] == 128
    with pytest.raises(DatasetError, match="incomplete"):
        read_dataset(out)
    assert len(read_dataset(out, allow_incomplete=True)) == 128
    # debris of a kill: a temporary file, and a damaged part (never produced by us, but recomputed)
    (out / ".part-000001.parquet.999-deadbeef.tmp").write_bytes(b"partial")
    (out / "part-000002.parquet").write_bytes(b"PAR1 garbage")
    summary = make_dataset(config, out, progress=False)
    assert (summary.chunks_computed, summary.chunks_skipped) == (2, 1)
    assert not list(out.glob(".*.tmp"))
    got, ref = read_dataset(out), read_dataset(ref_dir)
    assert got["design_index"].is_unique and len(got) == 300
    pd.testing.assert_frame_equal(got, ref, check_exact=True)
    card = read_card(out)
    assert card["status"] == "complete" and [r["rows_computed"] for r in card["runs"]] == [128, 172]
    again = make_dataset(config, out, progress=False)  # a complete dataset: nothing to do
    assert again.chunks_computed == 0 and again.chunks_skipped == 3


@pytest.mark.slow  # a subprocess killed and resumed
def test_resume_after_sigkill(tmp_path, monkeypatch, pause_hook):
    """A CLI run killed with SIGKILL mid-way, resumed through the API with the same settings
    (and with Ray made unimportable: the local backend never needs it)."""
    out = tmp_path / "k"
    args = ["dataset", "--n", "1280", "--chunk-size", "32", "--batch-size", "32", "--seed", "4",
            "--out", str(out), "--no-progress", "--threads", "1"]
    # the job pauses after writing 2 chunks (a hook the test controls): SIGKILL it there
    env = {**os.environ, "PYTHONPATH": str(REPO), **pause_hook.env(2)}
    proc = subprocess.Popen([sys.executable, "-m", "wingbo.cli", *args], env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert pause_hook.wait(proc) == ["k"]
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_before = len(list(out.glob("part-*.parquet")))
    assert n_before == 2 and read_card(out)["status"] == "running"
    with pytest.raises(DatasetError, match=r"incomplete \(64 of 1280 rows on disk, in 2 of 40 parts"):
        read_dataset(out)  # the rows on disk, not the card's count (0) from before the kill
    monkeypatch.setitem(sys.modules, "ray", None)
    config = DatasetConfig(n=1280, chunk_size=32, batch_size=32, seed=4)
    summary = make_dataset(config, out, progress=False, threads=1)
    assert summary.chunks_skipped == n_before and summary.chunks_computed + summary.chunks_skipped == 40
    got = read_dataset(out)
    np.testing.assert_array_equal(got["design_index"].to_numpy(), np.arange(1280))
    # rows written before the kill and after the resume equal a fresh computation
    for k in (0, 39):
        fresh = ds.compute_chunk(config, k).to_pandas()
        lo, hi = config.chunk_range(k)
        pd.testing.assert_frame_equal(got.iloc[lo:hi].reset_index(drop=True), fresh, check_exact=True)


def test_refuses_other_settings_and_foreign_folders(tmp_path, small_dataset):
    ref_dir, _ = small_dataset
    with pytest.raises(DatasetError, match=r"other settings \(seed: stored 7, asked 8\)"):
        make_dataset(DatasetConfig(**SMALL, seed=8), ref_dir, progress=False)
    with pytest.raises(DatasetError, match="chunk_size"):
        make_dataset(DatasetConfig(n=300, chunk_size=100, batch_size=64, seed=7), ref_dir, progress=False)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="not empty"):
        make_dataset(DatasetConfig(n=8, chunk_size=8), foreign, progress=False)
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]


def test_other_problem_settings_are_named(small_dataset):
    ref_dir, _ = small_dataset
    with pytest.raises(DatasetError, match=r"problem\.mass_g: stored 30\.0, asked 20\.0"):
        make_dataset(DatasetConfig(**SMALL, seed=7, problem=HoverSpec(mass_g=20.0)), ref_dir, progress=False)


def test_card_stores_the_hover_spec_identity(small_dataset):
    out, _ = small_dataset
    config = DatasetConfig(**SMALL, seed=7)
    s = read_card(out)["settings"]
    assert s["problem"] == config.problem.identity() and s["format_version"] == ds.FORMAT_VERSION == 2
    assert HoverSpec.from_dict(s["problem"]) == config.problem
    sub = DatasetConfig(n=8, chunk_size=8, problem=HoverSpec(bounds=(("f", 5.0, 20.0),), mass_g=20.0))
    assert HoverSpec.from_dict(sub.identity()["problem"]) == sub.problem
    assert sub.identity()["bounds"]["f_hz"] == [5.0, 20.0]


# ----------------------------------------------------------------------------- reading: formats, parts, rows
def _write_format1_dataset(out: Path) -> None:
    """A dataset as format 1 wrote it (by hand): ``u_<name>`` columns, flat problem settings,
    the part metadata under the old key."""
    out.mkdir()
    settings = {"format_version": 1, "n": 4, "sampler": "sobol", "seed": 0, "space": "table1", "sigma": None,
                "bounds": {c: [p.lower, p.upper] for c, p in zip(COLUMNS, TABLE1_SPACE.parameters)},
                "chunk_size": 4, "batch_size": 4096, "resolution": {"n_span": 6, "n_time": 20, "scheme": "gauss"},
                "histories": None, "gradients": False, "mass_g": 30.0, "re_max": 13000.0, "dtype": "float64"}
    card = {"name": "wingbo hover-problem dataset", "format_version": 1, "status": "complete", "rows": 4,
            "n_chunks": 1, "settings": settings, "settings_hash": "0123456789abcdef", "schema": [], "runs": []}
    (out / "dataset_card.json").write_text(json.dumps(card))
    u = sobol(4, 8, seed=0).numpy()
    table = pa.table({"design_index": np.arange(4), **{f"u_{n}": u[:, j] for j, n in enumerate(TABLE1_SPACE.names)}})
    meta = {"chunk": 0, "start": 0, "stop": 4, "settings_hash": "0123456789abcdef"}
    pq.write_table(table.replace_schema_metadata({b"wingbo.jobs.dataset.job": json.dumps(meta).encode()}),
                   out / "part-000000.parquet")


def test_old_format_is_refused_with_how_to_proceed(tmp_path):
    old = tmp_path / "old"
    _write_format1_dataset(old)
    before = {p.name: p.read_bytes() for p in old.iterdir()}
    expected = r"format 1; this wingbo reads and resumes format 2 only.*u0 \.\. u7.*u_<name>.*new folder"
    with pytest.raises(DatasetError, match=expected):
        read_dataset(old)
    with pytest.raises(DatasetError, match=expected):
        read_dataset(old, allow_incomplete=True)
    with pytest.raises(DatasetError, match=expected):  # a resume: refused before anything is written
        make_dataset(DatasetConfig(n=4, chunk_size=4), old, progress=False)
    assert {p.name: p.read_bytes() for p in old.iterdir()} == before
    # the same command into a new folder: the same designs, the unit-cube columns renamed
    new = read_dataset(make_dataset(DatasetConfig(n=4, chunk_size=4), tmp_path / "new", progress=False).out_dir)
    ref = pq.read_table(old / "part-000000.parquet").to_pandas()
    for j, name in enumerate(TABLE1_SPACE.names):
        np.testing.assert_array_equal(new[f"u{j}"].to_numpy(), ref[f"u_{name}"].to_numpy())
    # a format-1 part copied into a new dataset is refused too
    (tmp_path / "new" / "part-000000.parquet").write_bytes((old / "part-000000.parquet").read_bytes())
    with pytest.raises(DatasetError, match="part-000000.parquet: the part is a part of a dataset in format 1"):
        read_dataset(tmp_path / "new")
    card = json.loads((old / "dataset_card.json").read_text())
    card["format_version"] = 3
    (old / "dataset_card.json").write_text(json.dumps(card))
    with pytest.raises(DatasetError, match="format 3, written by a newer wingbo"):
        read_dataset(old)


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_foreign_parts_are_refused_and_resume_replaces_them(tmp_path, small_dataset):
    ref_dir, _ = small_dataset
    other = tmp_path / "other"
    make_dataset(DatasetConfig(**SMALL, seed=8), other, progress=False)
    out = tmp_path / "copy"
    out.mkdir()
    for p in ref_dir.iterdir():
        (out / p.name).write_bytes(p.read_bytes())
    (out / "part-000001.parquet").write_bytes((other / "part-000001.parquet").read_bytes())
    hash_other = read_card(other)["settings_hash"]
    with pytest.raises(DatasetError, match=rf"part-000001\.parquet: the part belongs to another dataset "
                                           rf"\(settings hash {hash_other} in its metadata"):
        read_dataset(out)
    with pytest.raises(DatasetError, match="belongs to another dataset"):
        read_dataset(out, allow_incomplete=True)
    # a part of this dataset under another chunk's name, and an unreadable one
    (out / "part-000001.parquet").write_bytes((ref_dir / "part-000000.parquet").read_bytes())
    with pytest.raises(DatasetError, match=r"part-000001\.parquet: the part holds chunk 0, not chunk 1"):
        read_dataset(out)
    (out / "part-000001.parquet").write_bytes(b"PAR1 garbage")
    with pytest.raises(DatasetError, match=r"part-000001\.parquet: the part cannot be read as Parquet"):
        read_dataset(out)
    (out / "part-000001.parquet").write_bytes((ref_dir / "part-000001.parquet").read_bytes())
    (out / "part-000007.parquet").write_bytes((ref_dir / "part-000000.parquet").read_bytes())
    with pytest.raises(DatasetError, match=r"part-000007\.parquet: the part has a name outside this dataset's parts"):
        read_dataset(out)
    (out / "part-000007.parquet").unlink()
    # the message's advice: the same command recomputes the chunk in place
    (out / "part-000001.parquet").write_bytes((other / "part-000001.parquet").read_bytes())
    summary = make_dataset(DatasetConfig(**SMALL, seed=7), out, progress=False)
    assert (summary.chunks_computed, summary.chunks_skipped) == (1, 2)
    pd.testing.assert_frame_equal(read_dataset(out), read_dataset(ref_dir), check_exact=True)


def test_incomplete_dataset_reports_the_rows_on_disk(tmp_path):
    out = tmp_path / "i"
    config = DatasetConfig(**SMALL, seed=7)
    with pytest.raises(_Killed):
        make_dataset(config, out, progress=False, on_chunk=_kill_after(2))
    # as a SIGKILLed run leaves the card: still "running", with the count from its start
    card = read_card(out)
    card.update(status="running", rows=0)
    (out / "dataset_card.json").write_text(json.dumps(card))
    with pytest.raises(DatasetError, match=r"incomplete \(256 of 300 rows on disk, in 2 of 3 parts; the card "
                                           r"says a run is in progress"):
        read_dataset(out)
    assert len(read_dataset(out, allow_incomplete=True)) == 256
    # a "complete" dataset that lost a part says so too
    make_dataset(config, out, progress=False)
    (out / "part-000002.parquet").unlink()
    with pytest.raises(DatasetError, match=r"256 of 300 rows on disk, in 2 of 3 parts; the card says complete"):
        read_dataset(out)


def test_read_dataset_columns(small_dataset):
    out, _ = small_dataset
    df = read_dataset(out, columns=["u3", "f_hz"])
    assert list(df.columns) == ["design_index", "u3", "f_hz"] and len(df) == 300
    with pytest.raises(DatasetError, match=r"no column\(s\) 'u_f' in this dataset \(the unit-cube columns are u0"):
        read_dataset(out, columns=["u_f"])


# ----------------------------------------------------------------------------- histories, gradients
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_histories_and_gradients(tmp_path):
    n_hist = 256
    config = DatasetConfig(n=6, chunk_size=4, batch_size=2, histories=n_hist, gradients=True, seed=5,
                           problem=HoverSpec(bounds=(("f", 5.0, 30.0), ("phi_m", 30.0, 90.0))))
    make_dataset(config, tmp_path / "h", progress=False)
    table = read_dataset(tmp_path / "h", as_arrow=True)
    assert table.num_rows == 6
    names = [c.name for c in ds.dataset_schema(config)]
    assert table.column_names == names
    for name in HISTORY_COLUMNS:
        assert table.schema.field(name).type == pa.list_(pa.float64(), n_hist), name
    df = table.to_pandas()
    lift = np.stack(df["hist_lift_g"].to_list())
    power = np.stack(df["hist_power_w"].to_list())
    assert lift.shape == power.shape == (6, n_hist)
    parts = sum(np.stack(df[f"hist_lift_{c}_g"].to_list())
                for c in ("translational", "rotational", "added_mass", "inertial"))
    np.testing.assert_allclose(parts, lift, rtol=1e-12, atol=1e-12)
    # the period means of the histories approximate the cycle means (different quadratures)
    np.testing.assert_allclose(lift.mean(1), df["lift_g"], rtol=5e-3, atol=1e-3)
    np.testing.assert_allclose(power.mean(1), df["power_w"], rtol=5e-3, atol=1e-5)
    phi = np.stack(df["hist_phi_deg"].to_list())
    np.testing.assert_allclose(np.abs(phi).max(1), df["phi_m_deg"], rtol=0.01)

    # gradients against central finite differences on one row
    problem = config.build_problem()
    row = 1
    x0 = torch.tensor(df.loc[row, list(COLUMNS)].to_numpy(dtype=float)).reshape(1, 8)
    to_g = 1e3 / problem.constants.gravity
    for j, col in enumerate(COLUMNS):
        h = 1e-6 * (TABLE1_SPACE.parameters[j].span)
        xp, xm = x0.clone(), x0.clone()
        xp[0, j] += h
        xm[0, j] -= h
        with torch.no_grad():
            rp, rm = problem.evaluate_designs(xp).ubet, problem.evaluate_designs(xm).ubet
        fd_lift = float(rp.lift - rm.lift) * to_g / (2 * h)
        fd_power = float(rp.power - rm.power) / (2 * h)
        ad_lift, ad_power = df.loc[row, f"dlift_g_d_{col}"], df.loc[row, f"dpower_w_d_{col}"]
        scale_l = abs(df.loc[row, "lift_g"]) / TABLE1_SPACE.parameters[j].span
        scale_p = abs(df.loc[row, "power_w"]) / TABLE1_SPACE.parameters[j].span
        assert ad_lift == pytest.approx(fd_lift, rel=1e-4, abs=1e-6 * scale_l), col
        assert ad_power == pytest.approx(fd_power, rel=1e-4, abs=1e-6 * scale_p), col


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_memory_bounded_by_chunk_and_batch(tmp_path, monkeypatch):
    calls = []
    original = HoverProblem.evaluate_designs

    def spy(self, designs):
        calls.append(designs.shape[0])
        return original(self, designs)

    monkeypatch.setattr(HoverProblem, "evaluate_designs", spy)
    chunks = []
    original_chunk = ds.job.compute_chunk

    def spy_chunk(config, k, problem=None):
        table = original_chunk(config, k, problem)
        chunks.append(table.num_rows)
        return table

    monkeypatch.setattr(ds.job, "compute_chunk", spy_chunk)
    make_dataset(DatasetConfig(n=500, chunk_size=200, batch_size=48), tmp_path / "m", progress=False)
    assert max(calls) <= 48 and sum(calls) == 500
    assert chunks == [200, 200, 100]
    assert ds.default_chunk_size() == 65536
    assert ds.default_chunk_size(histories=1000) < 8192  # a part stays near 128 MB with histories


# ----------------------------------------------------------------------------- errors and CLI
def test_ray_backend_without_ray_says_how_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(DependencyError, match=r"pip install 'wingbo\[ray\]'"):
        make_dataset(DatasetConfig(n=8, chunk_size=8), tmp_path / "noray", backend="ray", progress=False)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error on a machine without CUDA")
def test_cuda_without_cuda_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(DeviceError, match="CUDA is not available"):
        make_dataset(DatasetConfig(n=8, chunk_size=8, problem=HoverSpec(device="cuda")), tmp_path / "cuda",
                     progress=False)
    assert main(["dataset", "--n", "8", "--out", str(tmp_path / "cuda2"), "--device", "cuda"]) == 2
    assert "CUDA is not available" in capsys.readouterr().err
    assert not (tmp_path / "cuda2").exists()


def test_cli(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["dataset", "--n", "50", "--chunk-size", "32", "--seed", "3", "--no-progress",
                 "--bounds", "f=5:25", "c_theta=0:2", "--dtype", "float32"]) == 0
    out = tmp_path / "data" / "datasets" / "sobol-50-seed3"
    assert "50 rows, 2 part(s)" in capsys.readouterr().out
    df = read_dataset(out)
    assert len(df) == 50 and df["f_hz"].between(5, 25).all() and df["c_theta"].max() <= 2
    assert read_card(out)["settings"]["problem"]["dtype"] == "float32"
    assert df["power_w"].dtype == np.float64
    assert main(["dataset", "--n", "50", "--chunk-size", "32", "--seed", "3", "--no-progress",
                 "--bounds", "f=5:25", "c_theta=0:2", "--dtype", "float32"]) == 0
    assert "already complete" in capsys.readouterr().out
    assert main(["dataset", "--n", "8", "--bounds", "f=5"]) == 2
    assert "NAME=LO:HI" in capsys.readouterr().err
    assert main(["dataset", "--n", "8", "--workers", "2"]) == 2
    assert main(["dataset", "--n", "0"]) == 2


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_cli_warns_once_for_a_sub_box_outside_the_optimisation_box(tmp_path, capsys):
    args = ["dataset", "--n", "8", "--chunk-size", "8", "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "in"), "--bounds", "f=5:25"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main([*args, "--out", str(tmp_path / "out"), "--bounds", "f=5:50", "theta_tip=10:80"]) == 0
    err = capsys.readouterr().err
    (line,) = err.splitlines()
    assert line == ("wingbo dataset: warning: --bounds reach outside the optimisation box (table1): "
                    "f_hz sampled in [5, 50], the box is [0, 30]; those designs are evaluated anyway")
    assert read_dataset(tmp_path / "out")["f_hz"].max() > 30
    assert main([*args, "--out", str(tmp_path / "sl"), "--space", "scaling-law", "--bounds", "L=50:100"]) == 0
    assert "L_mm sampled in [50, 100], the box is [" in capsys.readouterr().err
