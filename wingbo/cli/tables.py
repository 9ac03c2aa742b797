"""Reading and writing design tables (CSV, Parquet, JSON) with validation that names the
problem: one clear message with the row, column and value, never a traceback.

Rows are numbered from 1 (the first data row) in messages.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from wingbo._util.atomic_files import atomic_write
from wingbo.cli.common import CommandError
from wingbo.errors import first_line
from wingbo.space import COLUMNS, ParameterSpace

__all__ = ["parse_design", "read_designs", "write_table", "TABLE_FORMATS"]

TABLE_FORMATS = (".csv", ".parquet", ".json")


def _format_of(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in TABLE_FORMATS:
        raise CommandError(f"{path}: unsupported file type {suffix or '(none)'!r}; use one of {', '.join(TABLE_FORMATS)}")
    return suffix


def _read_raw(path: Path) -> pd.DataFrame:
    fmt = _format_of(path)
    if not path.exists():
        raise CommandError(f"{path}: no such file")
    if path.is_dir():
        raise CommandError(f"{path}: is a directory, expected a {fmt} file")
    if path.stat().st_size == 0:
        raise CommandError(f"{path}: the file is empty")
    try:
        if fmt == ".csv":
            # read everything as text first, so that bad cells can be reported exactly;
            # index_col=False: a row with more cells than the header is an error, not an index
            with warnings.catch_warnings():
                warnings.simplefilter("error", pd.errors.ParserWarning)
                return pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True, index_col=False)
        if fmt == ".parquet":
            return pd.read_parquet(path)
        from wingbo._util.jsonio import loads_strict

        records = loads_strict(path.read_text())  # a key given twice is refused, as a CSV column given twice is
        if isinstance(records, dict):
            records = [records]
        if not isinstance(records, list) or not all(isinstance(r, dict) for r in records):
            raise ValueError("expected a list of objects, one per design (or one object)")
        return pd.DataFrame.from_records(records)
    except pd.errors.EmptyDataError:
        raise CommandError(f"{path}: the file is empty (no header and no rows)") from None
    except (pd.errors.ParserWarning, pd.errors.ParserError) as exc:
        too_long = _too_long_row(path) if fmt == ".csv" else None
        if too_long:
            raise CommandError(f"{path}: {too_long}") from None
        raise CommandError(f"{path}: cannot read as {fmt[1:]}: {first_line(exc)}") from None
    except (ValueError, OSError) as exc:
        raise CommandError(f"{path}: cannot read as {fmt[1:]}: {first_line(exc)}") from None


def _too_long_row(path: Path) -> str | None:
    """'row N: ...' for the first data row (1-based) of a CSV file with more cells than its
    header, or None."""
    try:
        with open(path, newline="") as fh:
            rows = [r for r in csv.reader(fh) if r]
    except (OSError, UnicodeDecodeError, csv.Error):
        return None
    for i, r in enumerate(rows[1:], start=1):
        if len(r) > len(rows[0]):
            return f"row {i}: {len(r)} cells, but the header has {len(rows[0])} columns"
    return None


def _header(path: Path) -> list[str] | None:
    """The header cells of a CSV file (None if it cannot be read as text)."""
    try:
        with open(path, newline="") as fh:
            return [c.strip() for c in next(csv.reader(fh), [])]
    except (OSError, UnicodeDecodeError, csv.Error):
        return None


def _fast_csv(path: Path, expected: list[str]) -> pd.DataFrame | None:
    """The design columns of a well-formed CSV file as float64, read by pyarrow (about 10x faster
    than pandas' text path), or None when anything is unusual (a text cell, an empty cell, a row
    of the wrong length, blanks around numbers): the careful path then names the problem."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    try:
        table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(
            column_types={c: pa.float64() for c in expected}, strings_can_be_null=False,
            quoted_strings_can_be_null=False, null_values=[]))
    except (pa.ArrowInvalid, pa.ArrowTypeError, OSError, KeyError):
        return None
    if sorted(table.column_names) != sorted(expected):
        return None
    return pd.DataFrame({c: table.column(c).to_numpy() for c in table.column_names})


def read_designs(path: str | os.PathLike, space: ParameterSpace) -> pd.DataFrame:
    """Read a design table with exactly the space's columns (any order) -> float DataFrame
    in the space's column order. Raises ``CommandError`` naming the file, row, column and
    value for: missing, extra or repeated columns, empty table, empty cells, text in a number
    column, NaN or inf, and physically meaningless values (``space.validate_physical``)."""
    path = Path(path)
    expected = list(space.columns)
    fmt = _format_of(path)
    header = _header(path) if fmt == ".csv" and path.is_file() else None
    if header:
        repeated = sorted({c for c in header if header.count(c) > 1})
        if repeated:
            raise CommandError(f"{path}: column {repeated[0]} appears {header.count(repeated[0])} times "
                               f"(each of {', '.join(expected)} must appear once)")
    raw = _fast_csv(path, expected) if header and sorted(header) == sorted(expected) else None
    if raw is None:
        raw = _read_raw(path)
    raw.columns = [str(c).strip() for c in raw.columns]
    missing = [c for c in expected if c not in raw.columns]
    extra = [c for c in raw.columns if c not in expected]
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"missing column(s) {', '.join(missing)}")
        if extra:
            shown = ", ".join(extra[:5]) + (f", ... ({len(extra)} in all)" if len(extra) > 5 else "")
            parts.append(f"unexpected column(s) {shown}")
        raise CommandError(f"{path}: {'; '.join(parts)} (expected exactly: {', '.join(expected)})")
    if len(raw) == 0:
        raise CommandError(f"{path}: the table has a header but no rows")
    values = _numbers(raw, expected)
    if values is None:  # something is not a finite number: find and name the first such cell
        _first_bad_cell(path, raw, expected)
    import torch

    from wingbo.space import DesignError

    try:
        space.validate_physical(torch.as_tensor(values, dtype=torch.float64))
    except DesignError as exc:
        msg = str(exc)
        if msg.startswith("row "):  # 0-based from the space -> 1-based data rows here
            head, _, rest = msg.partition(":")
            msg = f"row {int(head.split()[1]) + 1},{rest}"
        raise CommandError(f"{path}: {msg}") from None
    return pd.DataFrame(values, columns=expected)


def _numbers(raw: pd.DataFrame, expected: list[str]) -> np.ndarray | None:
    """The design columns as a finite float array (vectorised), or None if any cell is not a
    finite number (booleans and text included)."""
    cols = []
    for col in expected:
        s = raw[col]
        if s.dtype.kind == "f" or s.dtype.kind in "iu":
            v = s.to_numpy(dtype=float)
        else:
            if any(isinstance(c, (bool, np.bool_)) for c in s.tolist()):
                return None
            v = pd.to_numeric(s.map(lambda c: c.strip() if isinstance(c, str) else c).replace("", np.nan),
                              errors="coerce").to_numpy(dtype=float)
        if not np.isfinite(v).all():
            return None
        cols.append(v)
    return np.stack(cols, axis=1)


def _first_bad_cell(path: Path, raw: pd.DataFrame, expected: list[str]) -> None:
    """Raise ``CommandError`` for the first cell (column by column) that is not a finite number."""
    for col in expected:
        for i, cell in enumerate(raw[col].tolist()):
            row = i + 1
            if cell is None or (isinstance(cell, str) and cell.strip() == ""):
                raise CommandError(f"{path}: row {row}, column {col}: empty cell (a number is required)")
            if isinstance(cell, (bool, np.bool_)):
                raise CommandError(f"{path}: row {row}, column {col}: {cell!r} is not a number")
            try:
                value = float(cell)
            except (TypeError, ValueError):
                raise CommandError(f"{path}: row {row}, column {col}: {str(cell)!r} is not a number") from None
            if not math.isfinite(value):
                raise CommandError(f"{path}: row {row}, column {col}: {value!r} is not a finite number")
    raise AssertionError("no bad cell found")  # pragma: no cover - _numbers said there was one


def write_table(df: pd.DataFrame, path: str | os.PathLike) -> None:
    """Write ``df`` to CSV/Parquet/JSON by extension, atomically: a temporary file in the
    same folder is renamed into place, so a failure never leaves a partial output."""
    path = Path(path)
    fmt = _format_of(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise CommandError(f"{path}: the folder {parent} does not exist")
    if path.is_dir():
        raise CommandError(f"{path}: is a directory, expected a {fmt} file name")

    def write(tmp: Path) -> None:
        if fmt == ".csv":
            _write_csv(df, tmp)
        elif fmt == ".parquet":
            df.to_parquet(tmp, index=False)
        else:  # Python's float repr: shortest text that round-trips
            records = [{k: (v.item() if isinstance(v, np.generic) else v) for k, v in r.items()}
                       for r in df.to_dict(orient="records")]
            with open(tmp, "w") as fh:
                json.dump(records, fh, indent=1, allow_nan=True)

    try:
        atomic_write(path, write)
    except OSError as exc:
        raise CommandError(f"{path}: cannot write: {exc.strerror or exc}") from None


def _write_csv(df: pd.DataFrame, path: Path) -> None:
    """CSV by pyarrow's writer (about 5x faster than pandas'): the frame's columns in order, a
    plain header, floats in the shortest text that reads back to the same double (e.g.
    ``0.00001`` for 1e-05), booleans as ``true``/``false``, missing values as empty cells."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    table = pa.Table.from_pandas(df, preserve_index=False)
    with open(path, "wb") as fh:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(table.column_names)  # arrow quotes every header name
        fh.write(buf.getvalue().encode())
        pacsv.write_csv(table, fh, write_options=pacsv.WriteOptions(include_header=False, quoting_style="needed"))


def parse_design(text: str) -> pd.DataFrame:
    """``--design V1,...,V8``: one design in display units, in column order, as a one-row table."""
    parts = [s.strip() for s in text.split(",")]
    if len(parts) != len(COLUMNS):
        raise CommandError(f"--design needs {len(COLUMNS)} comma-separated numbers ({', '.join(COLUMNS)}), "
                           f"got {len(parts)}")
    try:
        values = [float(s) for s in parts]
    except ValueError:
        bad = next(s for s in parts if not _is_float(s))
        raise CommandError(f"--design: {bad!r} is not a number") from None
    return pd.DataFrame([values], columns=list(COLUMNS))


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False
