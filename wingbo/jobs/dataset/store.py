"""A dataset folder on disk: the part files, the dataset card and the reader.

    out_dir/
      dataset_card.json      format version, settings (the HoverSpec identity, the sampled box,
                             the sampler), settings hash, schema (column -> dtype, unit,
                             description), package versions, row count, status, runs (timing)
      README.md              the same card, for people
      part-000000.parquet    rows [0, chunk_size)
      part-000001.parquet    rows [chunk_size, 2 chunk_size)
      ...

A part is written to a hidden temporary file and renamed into place, so a part on disk is
complete. Its key-value metadata (``wingbo.dataset``, JSON) records the format version, its
chunk and row range, the settings hash of the dataset it belongs to and where it was
computed. ``part_problem`` is the one validity check: the job recomputes a part that fails
it, ``read_dataset`` refuses it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import re
import socket
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from wingbo._util.atomic_files import atomic_write, atomic_write_text
from wingbo.errors import DatasetError, first_line
from wingbo.jobs.dataset.config import FORMAT_VERSION
from wingbo.jobs.dataset.sampling import SAMPLER_NOTES
from wingbo.jobs.dataset.schema import dataset_schema
from wingbo._util.provenance import package_version, package_versions, utc_now_iso

if TYPE_CHECKING:
    from wingbo.jobs.dataset.config import DatasetConfig

__all__ = ["CARD_NAME", "README_NAME", "META_KEY", "part_name", "write_part", "part_problem",
           "remove_temporary_files", "read_card",
           "check_format", "build_card", "write_card", "diff_settings", "read_dataset"]

CARD_NAME = "dataset_card.json"
README_NAME = "README.md"
META_KEY = b"wingbo.dataset"
#: the part-metadata keys of format 1 (the key followed the module's name)
_FORMAT1_META_KEYS = (b"wingbo.jobs.dataset.job",)
_PART_RE = re.compile(r"^part-(\d{6})\.parquet$")
_TMP_PATTERNS = (".part-*.tmp", f".{CARD_NAME}.*.tmp", f".{README_NAME}.*.tmp")


# ============================================================================ parts
def part_name(k: int) -> str:
    return f"part-{k:06d}.parquet"


def write_part(config: "DatasetConfig", out_dir: str | os.PathLike, k: int, table: pa.Table,
               seconds: float | None = None, device: str | None = None) -> Path:
    """Write chunk ``k``'s table atomically as ``out_dir/part-<k>.parquet``; the part's
    key-value metadata records the format, the chunk, its rows, the settings hash and provenance."""
    start, stop = config.chunk_range(k)
    if table.num_rows != stop - start:
        raise ValueError(f"chunk {k}: expected {stop - start} rows, got {table.num_rows}")
    meta = {"format_version": FORMAT_VERSION, "chunk": k, "start": start, "stop": stop,
            "settings_hash": config.settings_hash(), "device": device or config.problem.device,
            "host": socket.gethostname(), "seconds": seconds, "wingbo": package_version("wingbo"),
            "written": utc_now_iso()}
    table = table.replace_schema_metadata({META_KEY: json.dumps(meta).encode()})
    path = Path(out_dir) / part_name(k)
    atomic_write(path, lambda tmp: pq.write_table(table, tmp, compression="snappy"))
    return path


def part_problem(path: Path, k: int, settings_hash: str, start: int, stop: int) -> str | None:
    """Why ``path`` is not chunk ``k`` (rows ``[start, stop)``) of the dataset with
    ``settings_hash``, or None when it is. Reads the Parquet footer only."""
    try:
        md = pq.read_metadata(path)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is reported (or recomputed)
        return f"cannot be read as Parquet ({first_line(exc)}; damaged?)"
    kv = md.metadata or {}
    if META_KEY not in kv:
        if any(key in kv for key in _FORMAT1_META_KEYS):
            return "is a part of a dataset in format 1 (another, older dataset)"
        return "carries no wingbo dataset metadata (not written by wingbo dataset)"
    try:
        meta = json.loads(kv[META_KEY])
    except ValueError:
        return "has unreadable wingbo dataset metadata"
    if meta.get("settings_hash") != settings_hash:
        return (f"belongs to another dataset (settings hash {meta.get('settings_hash')} in its metadata, "
                f"this dataset's is {settings_hash})")
    if meta.get("chunk") != k:
        return f"holds chunk {meta.get('chunk')}, not chunk {k}"
    if md.num_rows != stop - start or (meta.get("start"), meta.get("stop")) != (start, stop):
        return f"holds {md.num_rows} rows [{meta.get('start')}, {meta.get('stop')}), not rows [{start}, {stop})"
    return None


def remove_temporary_files(out: Path) -> None:
    """Leftovers of a killed run: our hidden temporary files (never valid data)."""
    for pattern in _TMP_PATTERNS:
        for p in out.glob(pattern):
            try:
                p.unlink()
            except OSError:
                pass


# ============================================================================ card
def read_card(out_dir: str | os.PathLike) -> dict[str, Any]:
    """The dataset card (``dataset_card.json``) of ``out_dir``, as stored (any format version;
    ``check_format`` says whether this wingbo reads the dataset)."""
    path = Path(out_dir) / CARD_NAME
    if not path.exists():
        raise DatasetError(f"{out_dir}: not a wingbo dataset (no {CARD_NAME})")
    try:
        card = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: cannot read the dataset card: {exc}") from None
    if not isinstance(card, dict):
        raise DatasetError(f"{path}: not a dataset card (a JSON object)")
    return card


def check_format(card: Mapping[str, Any], out_dir: str | os.PathLike) -> None:
    """``DatasetError`` unless the card is of the format this wingbo reads and resumes."""
    version = card.get("format_version")
    if version == FORMAT_VERSION:
        return
    if version == 1:
        raise DatasetError(
            f"{out_dir}: this dataset is in format 1; this wingbo reads and resumes format {FORMAT_VERSION} only, "
            "which names the unit-cube columns u0 .. u7 (the optimiser's coordinates, as in run records) "
            "instead of u_<name> and stores the problem as a HoverSpec identity: regenerate it with the same "
            "`wingbo dataset` command into a new folder (--out NEW_DIR; same settings, same designs); "
            "its parts stay plain Parquet, readable with pyarrow")
    if isinstance(version, int) and not isinstance(version, bool) and version > FORMAT_VERSION:
        raise DatasetError(f"{out_dir}: this dataset is in format {version}, written by a newer wingbo; this "
                           f"wingbo reads format {FORMAT_VERSION}: upgrade wingbo to read it")
    raise DatasetError(f"{out_dir}: {CARD_NAME} has no valid format_version ({version!r}): not a wingbo dataset card")


def _package_versions() -> dict[str, str | None]:
    out = package_versions(("wingbo", "torch", "numpy", "scipy", "pandas", "pyarrow", "tqdm", "ray"))
    out["platform"] = platform.platform()
    return out


def build_card(config: "DatasetConfig", status: str, rows: int, runs: list[dict], created: str) -> dict[str, Any]:
    """The card of a dataset of ``config`` with ``rows`` rows on disk."""
    return {
        "name": "wingbo hover-problem dataset",
        "format_version": FORMAT_VERSION,
        "status": status,
        "rows": rows,
        "n_chunks": config.n_chunks,
        "parts": f"part-000000.parquet .. {part_name(config.n_chunks - 1)} (rows [k C, (k+1) C), C = chunk_size)",
        "sort_key": "design_index",
        "settings": config.identity(),
        "settings_hash": config.settings_hash(),
        "resolution": dataclasses.asdict(config.problem.resolution()),
        "schema": [dataclasses.asdict(c) for c in dataset_schema(config)],
        "generator": {
            "command": "wingbo dataset / wingbo.jobs.dataset.make_dataset",
            "sampling": SAMPLER_NOTES[config.sampler],
            "model": "wingbo.physics.UBETEvaluator via wingbo.problems.hover.HoverProblem, built from the "
                     "HoverSpec in settings.problem; one wing; display units in the columns",
        },
        "package_versions": _package_versions(),
        "created": created,
        "updated": utc_now_iso(),
        "runs": runs,
    }


def _readme(card: Mapping[str, Any]) -> str:
    s, p = card["settings"], card["settings"]["problem"]
    res = card.get("resolution") or {}
    lines = [
        f"# {card['name']}", "",
        f"Status: **{card['status']}**; {card['rows']} rows of {s['n']} in {card['n_chunks']} part(s) "
        f"of up to {s['chunk_size']} rows; format {card['format_version']}; updated {card['updated']}.", "",
        "Read it with:", "", "```python", "from wingbo.jobs.dataset import read_dataset",
        "df = read_dataset(\"<this folder>\")   # pandas, ordered by design_index", "```", "",
        "## Generator settings", "",
        f"- sampler: `{s['sampler']}`, seed {s['seed']} -- {card['generator']['sampling']}",
        f"- chunk_size {s['chunk_size']}, evaluator batch {s['batch_size']}",
        f"- histories: {s['histories'] or 'none'}; gradients: {'yes' if s['gradients'] else 'no'}",
        f"- problem (HoverSpec identity): space `{p['space']}`"
        + (f" (sigma {p['sigma']})" if p["space"] == "scaling-law" else "")
        + f", body mass {p['mass_g']} g, Re_max {p['re_max']}, dtype {p['dtype']}"
        + (", torch.compile" if p.get("compile") else ""),
        f"- resolution: {', '.join(f'{k} {v}' for k, v in res.items())}",
        f"- settings hash `{card['settings_hash']}`", "",
        "Sampled box (display units; `u0 .. u7` are the unit-cube coordinates in it):", "",
        "| column | lower | upper |", "| --- | ---: | ---: |",
    ]
    lines += [f"| `{c}` | {lo:g} | {hi:g} |" for c, (lo, hi) in s["bounds"].items()]
    lines += ["", "## Schema", "", "| column | dtype | unit | description |", "| --- | --- | --- | --- |"]
    lines += [f"| `{c['name']}` | {c['dtype']} | {c['unit']} | {c['description']} |" for c in card["schema"]]
    lines += ["", "## Runs", "", "| started | backend | workers | device | rows computed | seconds | designs/s |",
              "| --- | --- | ---: | --- | ---: | ---: | ---: |"]
    for r in card["runs"]:
        lines.append(f"| {r['started']} | {r['backend']} | {r.get('workers') or ''} | {r['device']} | "
                     f"{r['rows_computed']} | {r['seconds']:.1f} | {r['rate']:.0f} |")
    lines += ["", "## Package versions", ""]
    lines += [f"- {k}: {v}" for k, v in card["package_versions"].items()]
    return "\n".join(lines) + "\n"


def write_card(out_dir: Path, card: Mapping[str, Any]) -> None:
    atomic_write_text(out_dir / CARD_NAME, json.dumps(card, indent=2) + "\n")
    atomic_write_text(out_dir / README_NAME, _readme(card))


def diff_settings(old: Mapping[str, Any], new: Mapping[str, Any], prefix: str = "") -> list[str]:
    """``"key: stored X, asked Y"`` for every setting that differs (nested tables as ``a.b``)."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if a == b:
            continue
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out += diff_settings(a, b, f"{prefix}{k}.")
        else:
            out.append(f"{prefix}{k}: stored {json.dumps(a)}, asked {json.dumps(b)}")
    return out


# ============================================================================ reading
def _checked_parts(out: Path, card: Mapping[str, Any]) -> list[tuple[Path, int]]:
    """The parts of ``out`` as ``(path, rows)``, each checked against the card (``DatasetError``
    naming the first part that is not this dataset's)."""
    s = card["settings"]
    n, size, n_chunks, settings_hash = s["n"], s["chunk_size"], card["n_chunks"], card["settings_hash"]
    parts = []
    for path in sorted(out.glob("part-*.parquet")):
        m = _PART_RE.match(path.name)
        k = int(m.group(1)) if m else -1
        if not 0 <= k < n_chunks:
            why = f"has a name outside this dataset's parts (part-000000.parquet .. {part_name(n_chunks - 1)})"
        else:
            why = part_problem(path, k, settings_hash, k * size, min(n, (k + 1) * size))
        if why:
            raise DatasetError(f"{path}: the part {why}; move it out, or rerun the same `wingbo dataset` "
                               "command, which recomputes the dataset's own parts in place")
        parts.append((path, min(n, (k + 1) * size) - k * size))
    return parts


def read_dataset(out_dir: str | os.PathLike, columns: Sequence[str] | None = None,
                 allow_incomplete: bool = False, as_arrow: bool = False):
    """Read a dataset -> ``pandas.DataFrame`` ordered by ``design_index`` (or an Arrow
    table with ``as_arrow``). ``columns``: a subset to read (``design_index`` is always
    included). An incomplete dataset raises ``DatasetError`` (saying how many rows are on
    disk) unless ``allow_incomplete`` (then the parts on disk are read). Every part is
    checked against the card first: a part of another dataset (another settings hash), of
    another chunk, or unreadable raises ``DatasetError`` naming it; so does a dataset in
    another format version."""
    out = Path(out_dir)
    card = read_card(out)
    check_format(card, out)
    parts = _checked_parts(out, card)
    n, on_disk = card["settings"]["n"], sum(rows for _, rows in parts)
    if on_disk != n and not allow_incomplete:
        state = {"running": "; the card says a run is in progress (if none is, it was killed)",
                 "complete": "; the card says complete, so parts were removed"}.get(card.get("status"), "")
        raise DatasetError(f"{out}: the dataset is incomplete ({on_disk} of {n} rows on disk, in {len(parts)} of "
                           f"{card['n_chunks']} parts{state}); rerun the same command to resume it "
                           "(or read the parts on disk with allow_incomplete=True)")
    cols = None
    if columns is not None:
        known = [c["name"] for c in card["schema"]]
        unknown = [c for c in columns if c not in known]
        if unknown:
            hint = (" (the unit-cube columns are u0 .. u7)" if any(c.startswith("u_") for c in unknown) else "")
            raise DatasetError(f"{out}: no column(s) {', '.join(map(repr, unknown))} in this dataset{hint}; "
                               f"its columns: {', '.join(known)}")
        cols = ["design_index"] + [c for c in columns if c != "design_index"]
    tables = [pq.read_table(p, columns=cols) for p, _ in parts]
    if tables:
        table = pa.concat_tables(tables)
    else:
        table = pa.schema([]).empty_table()
    table = table.replace_schema_metadata(None)
    if table.num_rows:
        idx = table.column("design_index").to_numpy()
        if np.any(np.diff(idx) <= 0):
            table = table.take(pa.array(np.argsort(idx, kind="stable")))
    return table if as_arrow else table.to_pandas()
