"""``wingbo evaluate``: the Table 2 report against docs/model.md §10, table input/output in CSV, Parquet
and JSON, the model options, out-of-box designs, and one-line errors that leave no output file.

The CLI is called in-process through ``wingbo.cli.main(argv)`` (one subprocess test checks the
installed ``wingbo`` script). Everything except the reference-value test runs at a reduced
resolution (``--n-span 4 --n-time 8``) to stay fast.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from wingbo.cli import main
from wingbo.space import COLUMNS, PAPER_OPTIMUM, TABLE1_SPACE

# ---- docs/model.md §10 reference values at chi* (copied from tests/physics/test_reference_values.py,
# which holds the §10 table; one wing, g = 9.8 m/s^2, m = 30 g) ---------------------------------
REF_LIFT_G = 15.13063  # gram-force (0.1482802 N)
REF_POWER_W = 0.9898584
REF_POWER_AERO_W = 0.6079739
REF_POWER_INERTIAL_W = 0.3818845
REF_REYNOLDS = 12735.58
REF_P_STAR = 0.03299528  # W/g
REF_SLACK_LIFT = 0.008708799
REF_SLACK_RE = 0.0203400  # 1 - Re/13000
REL = 1e-3  # docs/model.md §10: 0.1 %

FAST = ["--n-span", "4", "--n-time", "8"]
INPUT_COLUMNS = list(COLUMNS)
REQUIRED_OUTPUT = ["lift_g", "power_w", "power_aero_w", "power_inertial_w", "reynolds", "p_star_w_per_g",
                   "slack_lift", "slack_re", "penalized_objective", "feasible", "converged", "in_bounds"]
BOOL_COLUMNS = ["feasible", "converged", "in_bounds"]

# three designs inside the Table 1 box: the paper's optimum and two neighbours
DESIGNS = [
    list(PAPER_OPTIMUM),
    [60.0, 150.0, 45.0, 8.0, 60.0, 35.0, 70.0, 2.0],
    [20.0, 100.0, 55.0, 20.0, 80.0, 10.0, 45.0, 0.0],
]
OUT_OF_BOX_L = 1.2 * 179.81  # 215.772 mm > 188.3 mm, the Table 1 upper bound on L


# ------------------------------------------------------------------------------- helpers
def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    """``wingbo evaluate ARGV`` in-process -> (exit status, stdout, stderr)."""
    try:
        rc = main(["evaluate", *map(str, argv)])
    except SystemExit as exc:  # argparse (--help, bad choices)
        rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    out, err = capsys.readouterr()
    return rc, out, err


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one error line, got:\n{err}"
    assert "Traceback" not in err
    assert lines[0].startswith("wingbo evaluate: error:"), lines[0]
    return lines[0]


def design_frame(rows) -> pd.DataFrame:
    return pd.DataFrame([list(map(float, r)) for r in rows], columns=INPUT_COLUMNS)


def write_designs(df: pd.DataFrame, path: Path) -> Path:
    if path.suffix == ".csv":
        df.to_csv(path, index=False)
    elif path.suffix == ".parquet":
        df.to_parquet(path, index=False)
    elif path.suffix == ".json":
        path.write_text(json.dumps(df.to_dict(orient="records")))
    else:
        raise ValueError(path)
    return path


def read_results(path: Path) -> pd.DataFrame:
    if path.suffix == ".csv":
        return pd.read_csv(path)
    if path.suffix == ".parquet":
        return pd.read_parquet(path)
    with open(path) as fh:
        records = json.load(fh)
    assert isinstance(records, list) and all(isinstance(r, dict) for r in records)
    return pd.DataFrame.from_records(records)


def csv_text(header: list[str], rows: list[list]) -> str:
    return "\n".join([",".join(header)] + [",".join(str(v) for v in r) for r in rows]) + "\n"


def with_cell(rows, row: int, column: str, value) -> list[list]:
    """Copy of ``rows`` with 0-based ``row``'s ``column`` set to ``value``."""
    out = [list(r) for r in rows]
    out[row][INPUT_COLUMNS.index(column)] = value
    return out


def numeric_output_columns(df: pd.DataFrame) -> list[str]:
    return [c for c in df.columns if c not in INPUT_COLUMNS and c not in BOOL_COLUMNS]


def report_number(out: str, pattern: str) -> float:
    m = re.search(pattern, out)
    assert m, f"{pattern!r} not found in the report:\n{out}"
    return float(m.group(1))


NUM = r"([-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)"


# ------------------------------------------------------------------ the Table 2 report
def test_default_report_is_the_table2_design_and_matches_spec(capsys):
    """No input: the paper's Table 2 design at the default resolution, values to 0.1 %."""
    rc, out, err = run_cli(capsys)
    assert rc == 0, err
    assert err == ""  # inside the box, converged: no warnings
    assert "Table 2" in out

    # inputs with units
    units = {"r0_mm": "mm", "L_mm": "mm", "C_R_mm": "mm", "f_hz": "Hz", "phi_m_deg": "deg",
             "theta_root_deg": "deg", "theta_tip_deg": "deg", "c_theta": "-"}
    for col, value in zip(COLUMNS, PAPER_OPTIMUM):
        shown = report_number(out, rf"\n\s*{re.escape(col)}\s+{NUM}\s+{re.escape(units[col])}\s")
        assert shown == pytest.approx(value, rel=1e-3), col
    assert "(outside the box)" not in out

    # lift: one wing in gram-force, both wings vs the weight
    lift_one = report_number(out, rf"one wing\s+{NUM}\s*g")
    assert lift_one == pytest.approx(REF_LIFT_G, rel=REL)
    lift_two = report_number(out, rf"two wings\s+{NUM}\s*g")
    assert lift_two == pytest.approx(2 * REF_LIFT_G, rel=REL)
    assert report_number(out, rf"vs weight\s+{NUM}\s*g") == pytest.approx(30.0)
    assert report_number(out, rf"slack_lift = 2F/\(mg\) - 1 = {NUM}") == pytest.approx(REF_SLACK_LIFT, rel=0.01)

    # power components
    assert report_number(out, rf"total P_m\s+{NUM}\s*W") == pytest.approx(REF_POWER_W, rel=REL)
    assert report_number(out, rf"total P_m.*= aero {NUM}") == pytest.approx(REF_POWER_AERO_W, rel=REL)
    assert report_number(out, rf"total P_m.*\+ inertial {NUM}") == pytest.approx(REF_POWER_INERTIAL_W, rel=REL)
    assert re.search(r"flapping\s+T R A I(\s+[\d.]+){4} W", out)
    assert re.search(r"pitching\s+T R A I(\s+[\d.]+){4} W", out)

    # Reynolds number, its slack, the objective
    assert report_number(out, rf"Reynolds number\s+{NUM}") == pytest.approx(REF_REYNOLDS, rel=1e-5)
    assert report_number(out, rf"slack_re = 1 - Re/Re_max = {NUM}") == pytest.approx(REF_SLACK_RE, abs=2e-6)
    assert report_number(out, rf"Objective P\*\s+{NUM}\s*W/g") == pytest.approx(REF_P_STAR, rel=REL)
    assert report_number(out, rf"Penalised F \(P51\)\s+{NUM}") == pytest.approx(REF_P_STAR, rel=REL)
    assert re.search(r"Feasible\s+yes", out)


def test_design_option_gives_the_same_numbers_as_the_default(capsys):
    rc, default_out, _ = run_cli(capsys, *FAST)
    assert rc == 0
    rc, design_out, err = run_cli(capsys, "--design", ",".join(map(str, PAPER_OPTIMUM)), *FAST)
    assert rc == 0, err
    # the same report, except the title line
    assert default_out.splitlines()[1:] == design_out.splitlines()[1:]


def test_help_mentions_input_columns_and_options(capsys):
    rc, out, err = run_cli(capsys, "--help")
    assert rc == 0
    for col in COLUMNS:
        assert col in out, col
    for opt in ("--input", "--output", "--design", "--n-span", "--n-time", "--mass-g", "--device", "--dtype"):
        assert opt in out, opt
    for ext in (".csv", ".parquet", ".json"):
        assert ext in out


# ------------------------------------------------------------------ tables in and out
@pytest.mark.parametrize("ext", [".csv", ".parquet", ".json"])
def test_output_formats_round_trip(capsys, tmp_path, ext):
    designs = design_frame(DESIGNS)
    src = write_designs(designs, tmp_path / "designs.csv")
    dst = tmp_path / f"results{ext}"
    rc, out, err = run_cli(capsys, "--input", src, "--output", dst, *FAST)
    assert rc == 0, err
    assert out == ""  # the table goes to the file
    assert "wrote 3 row(s)" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["designs.csv", dst.name])  # no temp files left

    res = read_results(dst)
    assert len(res) == len(designs)
    assert list(res.columns[: len(INPUT_COLUMNS)]) == INPUT_COLUMNS
    for col in REQUIRED_OUTPUT:
        assert col in res.columns, col
    np.testing.assert_array_equal(res[INPUT_COLUMNS].to_numpy(dtype=float), designs.to_numpy())
    for col in BOOL_COLUMNS:
        assert res[col].dtype == bool, (col, res[col].dtype)
    assert res["in_bounds"].all()
    assert res["converged"].all()
    num = res[numeric_output_columns(res)].to_numpy(dtype=float)
    assert np.isfinite(num).all()

    # the columns are consistent with each other (m = 30 g, Re_max = 13000)
    np.testing.assert_allclose(res["power_w"], res["power_aero_w"] + res["power_inertial_w"], rtol=1e-12)
    np.testing.assert_allclose(res["p_star_w_per_g"], res["power_w"] / 30.0, rtol=1e-12)
    np.testing.assert_allclose(res["slack_lift"], 2 * res["lift_g"] / 30.0 - 1, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res["slack_re"], 1 - res["reynolds"] / 13000.0, rtol=1e-9, atol=1e-12)
    feasible = (res["slack_lift"] >= 0) & (res["slack_re"] >= 0)
    np.testing.assert_array_equal(res["feasible"].to_numpy(), feasible.to_numpy())
    ok = res["feasible"].to_numpy()
    np.testing.assert_allclose(res["penalized_objective"][ok], res["p_star_w_per_g"][ok], rtol=1e-12)
    assert (res["penalized_objective"][~ok] > res["p_star_w_per_g"][~ok]).all()
    # the first row is the paper's design: Re is closed-form, independent of the resolution
    assert res.loc[0, "reynolds"] == pytest.approx(REF_REYNOLDS, rel=1e-6)


def test_output_formats_hold_the_same_values(capsys, tmp_path):
    src = write_designs(design_frame(DESIGNS), tmp_path / "designs.csv")
    tables = {}
    for ext in (".csv", ".parquet", ".json"):
        dst = tmp_path / f"results{ext}"
        rc, _, err = run_cli(capsys, "-i", src, "-o", dst, *FAST)
        assert rc == 0, err
        tables[ext] = read_results(dst)
    ref = tables[".parquet"]
    for ext, t in tables.items():
        assert list(t.columns) == list(ref.columns), ext
        for col in ref.columns:
            if ref[col].dtype == bool:
                np.testing.assert_array_equal(t[col].to_numpy(), ref[col].to_numpy(), err_msg=f"{ext} {col}")
            else:  # CSV and JSON write the shortest text that round-trips
                np.testing.assert_array_equal(t[col].to_numpy(dtype=float), ref[col].to_numpy(dtype=float),
                                              err_msg=f"{ext} {col}")


@pytest.mark.parametrize("ext", [".parquet", ".json"])
def test_input_formats_parquet_and_json(capsys, tmp_path, ext):
    designs = design_frame(DESIGNS)
    results = {}
    for in_ext in (".csv", ext):
        src = write_designs(designs, tmp_path / f"designs{in_ext}")
        dst = tmp_path / f"from{in_ext.replace('.', '_')}.parquet"
        rc, _, err = run_cli(capsys, "-i", src, "-o", dst, *FAST)
        assert rc == 0, err
        results[in_ext] = pd.read_parquet(dst)
    pd.testing.assert_frame_equal(results[ext], results[".csv"])


def test_input_columns_in_any_order(capsys, tmp_path):
    designs = design_frame(DESIGNS)
    src_a = write_designs(designs, tmp_path / "a.csv")
    src_b = write_designs(designs[INPUT_COLUMNS[::-1]], tmp_path / "b.csv")
    for src, dst in ((src_a, tmp_path / "ra.parquet"), (src_b, tmp_path / "rb.parquet")):
        rc, _, err = run_cli(capsys, "-i", src, "-o", dst, *FAST)
        assert rc == 0, err
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "ra.parquet"), pd.read_parquet(tmp_path / "rb.parquet"))


@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_batch_equals_rows_evaluated_alone(capsys, tmp_path):
    designs = design_frame(DESIGNS + [with_cell([PAPER_OPTIMUM], 0, "L_mm", OUT_OF_BOX_L)[0]])
    src = write_designs(designs, tmp_path / "batch.csv")
    rc, _, err = run_cli(capsys, "-i", src, "-o", tmp_path / "batch.parquet", *FAST)
    assert rc == 0, err
    batch = pd.read_parquet(tmp_path / "batch.parquet")
    assert len(batch) == len(designs)
    for i in range(len(designs)):
        one = write_designs(designs.iloc[[i]], tmp_path / f"row{i}.csv")
        rc, _, err = run_cli(capsys, "-i", one, "-o", tmp_path / f"row{i}.parquet", *FAST)
        assert rc == 0, err
        alone = pd.read_parquet(tmp_path / f"row{i}.parquet")
        assert len(alone) == 1
        assert list(alone.columns) == list(batch.columns)
        for col in batch.columns:
            a, b = alone[col].iloc[0], batch[col].iloc[i]
            if batch[col].dtype == bool:
                assert bool(a) == bool(b), (i, col)
            else:
                assert float(a) == pytest.approx(float(b), rel=1e-10, abs=1e-13), (i, col)


def test_several_designs_without_output_print_a_table(capsys, tmp_path):
    src = write_designs(design_frame(DESIGNS), tmp_path / "designs.csv")
    rc, out, err = run_cli(capsys, "-i", src, *FAST)
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 1 + len(DESIGNS)
    for col in [*INPUT_COLUMNS, "lift_g", "power_w", "reynolds", "p_star_w_per_g", "slack_lift", "slack_re"]:
        assert col in lines[0], col
    assert list(tmp_path.iterdir()) == [src]


# --------------------------------------------------------------------- model options
def _evaluate_to_frame(capsys, tmp_path, name, *options) -> pd.DataFrame:
    src = tmp_path / "designs.csv"
    if not src.exists():
        write_designs(design_frame(DESIGNS), src)
    dst = tmp_path / f"{name}.parquet"
    rc, _, err = run_cli(capsys, "-i", src, "-o", dst, *FAST, *options)
    assert rc == 0, err
    return pd.read_parquet(dst)


@pytest.mark.parametrize("mass_g", [20.0, 30.0, 45.5])
def test_mass_g_sets_p_star_and_lift_slack(capsys, tmp_path, mass_g):
    base = _evaluate_to_frame(capsys, tmp_path, "base")  # default --mass-g 30
    res = _evaluate_to_frame(capsys, tmp_path, "mass", "--mass-g", mass_g)
    # the mass changes the constraint and the objective, not the aerodynamics
    for col in ("lift_g", "power_w", "power_aero_w", "power_inertial_w", "reynolds", "slack_re"):
        np.testing.assert_array_equal(res[col].to_numpy(), base[col].to_numpy(), err_msg=col)
    np.testing.assert_allclose(res["p_star_w_per_g"], res["power_w"] / mass_g, rtol=1e-12)
    np.testing.assert_allclose(res["slack_lift"], 2 * res["lift_g"] / mass_g - 1, rtol=1e-9, atol=1e-12)
    if "weight_g" in res.columns:
        np.testing.assert_allclose(res["weight_g"], mass_g)
    np.testing.assert_array_equal(res["feasible"].to_numpy(),
                                  ((res["slack_lift"] >= 0) & (res["slack_re"] >= 0)).to_numpy())


def test_mass_g_in_the_report(capsys):
    rc, out, err = run_cli(capsys, "--mass-g", "40", *FAST)
    assert rc == 0, err
    lift = report_number(out, rf"one wing\s+{NUM}\s*g")
    power = report_number(out, rf"total P_m\s+{NUM}\s*W")
    assert report_number(out, rf"vs weight\s+{NUM}\s*g") == pytest.approx(40.0)
    assert report_number(out, rf"Objective P\*\s+{NUM}") == pytest.approx(power / 40.0, rel=1e-4)
    assert report_number(out, rf"slack_lift = 2F/\(mg\) - 1 = {NUM}") == pytest.approx(2 * lift / 40 - 1, abs=2e-5)


@pytest.mark.parametrize("mass", ["0", "-3", "nan"])
def test_bad_mass_is_one_error_line(capsys, tmp_path, mass):
    dst = tmp_path / "out.csv"
    rc, out, err = run_cli(capsys, "--mass-g", mass, "-o", dst, *FAST)
    assert rc != 0
    line = one_error_line(err)
    assert "mass" in line
    assert not dst.exists()


def test_dtype_float32_close_to_float64(capsys, tmp_path):
    f64 = _evaluate_to_frame(capsys, tmp_path, "f64", "--dtype", "float64")
    f32 = _evaluate_to_frame(capsys, tmp_path, "f32", "--dtype", "float32")
    assert list(f32.columns) == list(f64.columns)
    np.testing.assert_array_equal(f32[INPUT_COLUMNS].to_numpy(), f64[INPUT_COLUMNS].to_numpy())
    for col in ("lift_g", "lift_total_g", "power_w", "power_aero_w", "power_inertial_w", "reynolds",
                "p_star_w_per_g", "penalized_objective"):
        np.testing.assert_allclose(f32[col], f64[col], rtol=1e-4, err_msg=col)
    for col in ("slack_lift", "slack_re"):  # differences near zero: compare absolutely
        np.testing.assert_allclose(f32[col], f64[col], rtol=0, atol=1e-4, err_msg=col)
    for col in BOOL_COLUMNS:
        np.testing.assert_array_equal(f32[col].to_numpy(), f64[col].to_numpy(), err_msg=col)


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available: --device cuda is legitimate here")
def test_device_cuda_without_cuda_is_one_error_line(capsys, tmp_path):
    src = write_designs(design_frame(DESIGNS[:1]), tmp_path / "designs.csv")
    dst = tmp_path / "out.csv"
    rc, out, err = run_cli(capsys, "--device", "cuda", "-i", src, "-o", dst, *FAST)
    assert rc != 0
    line = one_error_line(err)
    assert "--device cuda" in line and "CUDA" in line and "not available" in line
    assert out == ""
    assert not dst.exists()


@pytest.mark.parametrize("device, words", [("tpu", ["--device", "tpu"]), ("nonsense!", ["--device", "nonsense!"])])
def test_unknown_device_is_one_error_line(capsys, device, words):
    rc, out, err = run_cli(capsys, "--device", device, *FAST)
    assert rc != 0
    line = one_error_line(err)
    for w in words:
        assert w in line


def test_resolution_options_change_the_resolution(capsys):
    rc, out, err = run_cli(capsys, "--n-span", "5", "--n-time", "10")
    assert rc == 0, err
    assert "5 x 10" in out.splitlines()[0]


@pytest.mark.parametrize("argv, words", [
    (("--n-span", "0"), ("n_span", "0")),
    (("--n-time", "0"), ("n_time", "0")),
    (("--scheme", "midpoint", "--n-time", "-3"), ("n_time", "-3")),
])
def test_zero_or_negative_resolution_is_an_error_not_the_default(capsys, argv, words):
    rc, out, err = run_cli(capsys, *argv)
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words), err


# ------------------------------------------------------------------ outside the box
def test_design_outside_the_box_is_evaluated_with_a_warning(capsys, tmp_path):
    rows = DESIGNS[:1] + with_cell(DESIGNS[:1], 0, "L_mm", OUT_OF_BOX_L)
    src = write_designs(design_frame(rows), tmp_path / "designs.csv")
    dst = tmp_path / "results.csv"
    rc, out, err = run_cli(capsys, "-i", src, "-o", dst, *FAST)
    assert rc == 0, err
    warning = [ln for ln in err.splitlines() if "warning" in ln]
    assert len(warning) == 1, err
    assert "outside" in warning[0] and "L_mm" in warning[0] and "215.772" in warning[0] and "row 2" in warning[0]
    res = read_results(dst)
    assert res["in_bounds"].tolist() == [True, False]
    assert res.loc[1, "L_mm"] == pytest.approx(OUT_OF_BOX_L, rel=1e-15)
    num = res[numeric_output_columns(res)].to_numpy(dtype=float)
    assert np.isfinite(num).all()
    # a longer wing with the same kinematics lifts more and needs more power
    assert res.loc[1, "lift_g"] > res.loc[0, "lift_g"]
    assert res.loc[1, "power_w"] > res.loc[0, "power_w"]
    assert res.loc[1, "reynolds"] > res.loc[0, "reynolds"]


def test_design_outside_the_box_in_the_report(capsys):
    design = with_cell([PAPER_OPTIMUM], 0, "L_mm", OUT_OF_BOX_L)[0]
    rc, out, err = run_cli(capsys, "--design", ",".join(map(str, design)), *FAST)
    assert rc == 0, err
    assert "warning" in err and "L_mm" in err
    l_line = next(ln for ln in out.splitlines() if ln.strip().startswith("L_mm"))
    assert "outside the box" in l_line
    assert report_number(out, rf"one wing\s+{NUM}\s*g") > 0


# ------------------------------------------------------------------------ bad input
H = INPUT_COLUMNS
G = [list(PAPER_OPTIMUM), DESIGNS[1], DESIGNS[2]]


def _text_file(name, text):
    def make(d):
        (d / name).write_text(text)
        return d / name
    return make


def _csv(text):
    return _text_file("designs.csv", text)


def _bad_cell(row, column, value):
    """A three-row CSV whose 0-based ``row`` has ``value`` in ``column``."""
    return _csv(csv_text(H, with_cell(G, row, column, value)))


def _parquet_with(row, column, value):
    def make(d):
        df = design_frame(G)
        if isinstance(value, str):  # a text column, as a spreadsheet export would make it
            df[column] = df[column].map(repr)
        df.loc[row, column] = value
        return write_designs(df, d / "designs.parquet")
    return make


def _json_text(text):
    return _text_file("designs.json", text)


def _json_records(row, column, value):
    recs = design_frame(G).to_dict(orient="records")
    recs[row][column] = value
    return _json_text(json.dumps(recs))


def _garbage(name, data: bytes):
    def make(d):
        (d / name).write_bytes(data)
        return d / name
    return make


def _missing(name):
    return lambda d: d / name


def _directory(name):
    def make(d):
        (d / name).mkdir()
        return d / name
    return make


BAD_INPUTS = {
    # name: (make the input file in a folder -> its path, words the one error line must contain)
    "missing-column": (_csv(csv_text(H[:-1], [r[:-1] for r in G])), ["missing", "c_theta"]),
    "extra-column": (_csv(csv_text(H + ["span_cm"], [r + [1.0] for r in G])), ["unexpected", "span_cm"]),
    "renamed-column": (_csv(csv_text(["L_m" if c == "L_mm" else c for c in H], G)), ["L_mm", "L_m"]),
    "nan": (_bad_cell(1, "f_hz", "nan"), ["row 2", "f_hz", "nan", "finite"]),
    "NaN-spelled": (_bad_cell(2, "phi_m_deg", "NaN"), ["row 3", "phi_m_deg", "nan"]),
    "inf": (_bad_cell(0, "L_mm", "inf"), ["row 1", "L_mm", "inf", "finite"]),
    "minus-inf": (_bad_cell(1, "r0_mm", "-inf"), ["row 2", "r0_mm", "-inf"]),
    "text": (_bad_cell(1, "f_hz", "abc"), ["row 2", "f_hz", "'abc'", "not a number"]),
    "number-with-unit": (_bad_cell(2, "C_R_mm", "51.95mm"), ["row 3", "C_R_mm", "51.95mm", "not a number"]),
    "empty-cell": (_bad_cell(1, "theta_root_deg", ""), ["row 2", "theta_root_deg", "empty"]),
    "zero-L": (_bad_cell(1, "L_mm", 0), ["row 2", "L_mm", "0", "> 0"]),
    "negative-L": (_bad_cell(0, "L_mm", -179.81), ["row 1", "L_mm", "-179.81"]),
    "zero-C_R": (_bad_cell(0, "C_R_mm", 0), ["row 1", "C_R_mm", "> 0"]),
    "negative-C_R": (_bad_cell(2, "C_R_mm", -5), ["row 3", "C_R_mm", "-5"]),
    "negative-r0": (_bad_cell(0, "r0_mm", -1), ["row 1", "r0_mm", "-1", ">= 0"]),
    "negative-f": (_bad_cell(1, "f_hz", -6.54), ["row 2", "f_hz", "-6.54"]),
    "negative-phi_m": (_bad_cell(0, "phi_m_deg", -65.88), ["row 1", "phi_m_deg", "-65.88"]),
    "negative-theta_root": (_bad_cell(0, "theta_root_deg", -1), ["row 1", "theta_root_deg", "-1"]),
    "negative-c_theta": (_bad_cell(1, "c_theta", -3.18), ["row 2", "c_theta", "-3.18"]),
    "theta_tip-95": (_bad_cell(2, "theta_tip_deg", 95), ["row 3", "theta_tip_deg", "95", "90"]),
    "phi_m-120": (_bad_cell(1, "phi_m_deg", 120), ["row 2", "phi_m_deg", "120", "90"]),
    "too-many-cells": (_csv(csv_text(H, [G[0], G[1] + [9.0]])), ["row 2", "9", "8"]),
    "too-many-cells-first-row": (_csv(csv_text(H, [G[0] + [9.0], G[1]])), ["row 1", "9", "8"]),
    "too-few-cells": (_csv(csv_text(H, [G[0], G[1][:6]])), ["row 2", "theta_tip_deg"]),
    "empty-file": (_csv(""), ["empty"]),
    "blank-lines-only": (_csv("\n\n"), ["empty"]),
    "header-only": (_csv(",".join(H) + "\n"), ["no rows"]),
    "no-such-file": (_missing("nowhere.csv"), ["nowhere.csv", "no such file"]),
    "input-is-a-folder": (_directory("folder.csv"), ["folder.csv", "directory"]),
    "input-extension": (_text_file("designs.txt", csv_text(H, G)), ["designs.txt", "unsupported", ".txt"]),
    "parquet-nan": (_parquet_with(1, "f_hz", float("nan")), ["row 2", "f_hz", "nan"]),
    "parquet-text": (_parquet_with(0, "L_mm", "long"), ["row 1", "L_mm", "'long'", "not a number"]),
    "parquet-garbage": (_garbage("designs.parquet", b"not a parquet file\n" * 4), ["designs.parquet", "parquet"]),
    "json-text": (_json_records(0, "f_hz", "fast"), ["row 1", "f_hz", "'fast'", "not a number"]),
    "json-null": (_json_records(2, "C_R_mm", None), ["row 3", "C_R_mm"]),
    "json-bool": (_json_records(1, "c_theta", True), ["row 2", "c_theta", "True", "not a number"]),
    "json-negative-phi": (_json_records(1, "phi_m_deg", -1.0), ["row 2", "phi_m_deg", "-1"]),
    "json-missing-column": (_json_text(json.dumps([{k: v for k, v in zip(H[1:], r[1:])} for r in G])),
                            ["missing", "r0_mm"]),
    "json-garbage": (_json_text("{this is not json"), ["designs.json", "json"]),
    "json-empty-list": (_json_text("[]"), ["designs.json"]),
}


def _check_bad_run(capsys, tmp_path, make_input, words, out_name):
    in_dir = tmp_path / "in"
    in_dir.mkdir()
    src = make_input(in_dir)
    out_dir = tmp_path / "out"
    out_dir.mkdir(exist_ok=True)
    dst = out_dir / out_name
    before = sorted(os.listdir(out_dir))
    rc, out, err = run_cli(capsys, "--input", src, "--output", dst, *FAST)
    assert rc != 0
    line = one_error_line(err)
    for w in words:
        assert w in line, f"{w!r} not in {line!r}"
    assert out == ""
    return dst, before, sorted(os.listdir(out_dir))


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_is_one_error_line_and_no_output(capsys, tmp_path, case):
    make_input, words = BAD_INPUTS[case]
    dst, before, after = _check_bad_run(capsys, tmp_path, make_input, words, "results.csv")
    assert not dst.exists()
    assert after == before == []  # nothing written, no temporary file left behind


BAD_OUTPUTS = {
    # name: (output path relative to the work folder, words)
    "extension-txt": ("results.txt", ["results.txt", "unsupported", ".txt"]),
    "extension-xlsx": ("results.xlsx", ["unsupported", ".xlsx"]),
    "no-extension": ("results", ["results", "unsupported"]),
    "missing-folder": ("no_such_folder/results.csv", ["no_such_folder", "does not exist"]),
    "missing-nested-folder": ("a/b/results.parquet", ["does not exist"]),
}


@pytest.mark.parametrize("case", list(BAD_OUTPUTS))
def test_bad_output_path_is_one_error_line_and_no_output(capsys, tmp_path, case):
    rel, words = BAD_OUTPUTS[case]
    src = write_designs(design_frame(DESIGNS), tmp_path / "designs.csv")
    dst = tmp_path / rel
    rc, out, err = run_cli(capsys, "-i", src, "-o", dst, *FAST)
    assert rc != 0
    line = one_error_line(err)
    for w in words:
        assert w in line, f"{w!r} not in {line!r}"
    assert not dst.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["designs.csv"]  # no folders, no temp files


def test_output_path_that_is_a_folder_is_one_error_line(capsys, tmp_path):
    src = write_designs(design_frame(DESIGNS), tmp_path / "designs.csv")
    dst = tmp_path / "results.csv"
    dst.mkdir()
    (dst / "keep.txt").write_text("keep")
    rc, out, err = run_cli(capsys, "-i", src, "-o", dst, *FAST)
    assert rc != 0
    line = one_error_line(err)
    assert "results.csv" in line and "directory" in line
    assert dst.is_dir() and os.listdir(dst) == ["keep.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["designs.csv", "results.csv"]


@pytest.mark.parametrize("ext", [".csv", ".parquet", ".json"])
@pytest.mark.parametrize("case", ["nan", "theta_tip-95", "missing-column", "empty-file", "no-such-file",
                                  "json-text", "too-many-cells-first-row"])
def test_bad_input_leaves_an_existing_output_untouched(capsys, tmp_path, case, ext):
    make_input, words = BAD_INPUTS[case]
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    dst = out_dir / f"results{ext}"
    sentinel = b"sentinel: an earlier result that must survive\n" + bytes(range(256))
    dst.write_bytes(sentinel)
    mtime = dst.stat().st_mtime_ns
    _, before, after = _check_bad_run(capsys, tmp_path, make_input, words, dst.name)
    assert dst.read_bytes() == sentinel
    assert dst.stat().st_mtime_ns == mtime
    assert after == before == [dst.name]


def test_good_input_replaces_an_existing_output(capsys, tmp_path):
    src = write_designs(design_frame(DESIGNS), tmp_path / "designs.csv")
    dst = tmp_path / "results.csv"
    dst.write_text("old\n")
    rc, _, err = run_cli(capsys, "-i", src, "-o", dst, *FAST)
    assert rc == 0, err
    assert len(read_results(dst)) == len(DESIGNS)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["designs.csv", "results.csv"]


@pytest.mark.parametrize("design, words", [
    ("72.27,179.81,51.95,nan,65.88,39.01,75.96,3.18", ["--design", "f_hz", "nan"]),
    ("72.27,179.81,51.95,6.54,65.88,39.01,95,3.18", ["--design", "theta_tip_deg", "95"]),
    ("72.27,0,51.95,6.54,65.88,39.01,75.96,3.18", ["--design", "L_mm", "> 0"]),
    ("72.27,179.81,51.95,6.54,65.88,39.01,75.96", ["--design", "8", "got 7"]),
    ("72.27,179.81,51.95,fast,65.88,39.01,75.96,3.18", ["--design", "'fast'", "not a number"]),
])
def test_bad_design_option_is_one_error_line(capsys, tmp_path, design, words):
    dst = tmp_path / "out.json"
    rc, out, err = run_cli(capsys, "--design", design, "-o", dst, *FAST)
    assert rc != 0
    line = one_error_line(err)
    for w in words:
        assert w in line, f"{w!r} not in {line!r}"
    assert "row 0" not in line  # rows are 1-based in messages; one design has no row
    assert not dst.exists()


def test_input_and_design_are_exclusive(capsys, tmp_path):
    src = write_designs(design_frame(DESIGNS), tmp_path / "designs.csv")
    rc, out, err = run_cli(capsys, "-i", src, "--design", ",".join(map(str, PAPER_OPTIMUM)))
    assert rc == 2
    line = one_error_line(err)
    assert "--design" in line and "--input" in line


# ---------------------------------------------------------------- the installed script
def _wingbo_script() -> str | None:
    beside = Path(sys.executable).with_name("wingbo")
    return str(beside) if beside.exists() else shutil.which("wingbo")


@pytest.mark.slow  # subprocesses of the installed script (a start-up each)
@pytest.mark.skipif(_wingbo_script() is None, reason="the wingbo console script is not installed")
def test_installed_script_bad_input_exit_status(tmp_path):
    src = tmp_path / "designs.csv"
    src.write_text(csv_text(H, with_cell(G, 1, "theta_tip_deg", 95)))
    dst = tmp_path / "results.csv"
    proc = subprocess.run([_wingbo_script(), "evaluate", "-i", str(src), "-o", str(dst), *FAST],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ""
    line = one_error_line(proc.stderr)
    assert "row 2" in line and "theta_tip_deg" in line and "95" in line
    assert not dst.exists()


# ------------------------------------------------------------------ the fast CSV path
def test_a_repeated_column_is_named_as_written(capsys, tmp_path):
    src = tmp_path / "dup.csv"
    src.write_text(",".join(INPUT_COLUMNS + ["f_hz"]) + "\n" + ",".join(["1"] * 9) + "\n")
    rc, out, err = run_cli(capsys, "-i", src, "-o", tmp_path / "r.csv", *FAST)
    assert rc == 2 and not (tmp_path / "r.csv").exists()
    assert one_error_line(err) == (f"wingbo evaluate: error: {src}: column f_hz appears 2 times (each of "
                                   f"{', '.join(INPUT_COLUMNS)} must appear once)")


def test_csv_and_parquet_paths_give_identical_values(capsys, tmp_path):
    rng = np.random.default_rng(5)
    lo, hi = TABLE1_SPACE.bounds().numpy()
    x = lo + (hi - lo) * rng.random((50, 8))
    df = design_frame(x.tolist())
    for suffix in (".csv", ".parquet"):
        rc, _, err = run_cli(capsys, "-i", write_designs(df, tmp_path / f"d{suffix}"), "-o",
                             tmp_path / f"r{suffix}", *FAST)
        assert rc == 0, err
    a, b = read_results(tmp_path / "r.csv"), read_results(tmp_path / "r.parquet")
    assert list(a.columns) == list(b.columns)
    for c in b.columns:  # shortest round-trip text: every double reads back bit for bit
        if b[c].dtype.kind == "f":
            np.testing.assert_array_equal(a[c].to_numpy(), b[c].to_numpy())
        else:
            assert a[c].tolist() == b[c].tolist(), c
    header = (tmp_path / "r.csv").read_text().splitlines()[0]
    assert header == ",".join(b.columns)  # plain header, the frame's column order
