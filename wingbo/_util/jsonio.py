"""JSON with one rule for every file wingbo writes (run metadata, ask info, reports, cards).

``jsonable(obj)`` turns numpy/torch scalars and arrays, tuples, sets and paths into plain
JSON values, and non-finite floats into strict JSON: NaN -> ``null``, +-inf -> ``"inf"`` /
``"-inf"`` (a reader can tell an infinite value from a missing one; ``float("inf")`` parses
the string back). Objects of other types become their ``str``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from wingbo._util.atomic_files import atomic_write_bytes

__all__ = ["jsonable", "dumps", "write_json_atomic", "loads_strict", "DuplicateKeyError"]


class DuplicateKeyError(ValueError):
    """A JSON object with a key given twice (``json`` would silently keep the last value)."""


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise DuplicateKeyError(f"key {k!r} appears twice in one object (each key must appear once)")
        out[k] = v
    return out


def loads_strict(text: str) -> Any:
    """``json.loads`` that refuses an object with a repeated key (``DuplicateKeyError``, a
    ``ValueError``): a design file whose ``f_hz`` appears twice is an error, not its last value."""
    return json.loads(text, object_pairs_hook=_no_duplicates)


def jsonable(obj: Any) -> Any:
    """``obj`` as plain JSON values (see the module docstring for the non-finite rule)."""
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if math.isnan(v):
            return None
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return v
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (set, frozenset)):
        return sorted(jsonable(v) for v in obj)
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if hasattr(obj, "tolist") and callable(obj.tolist):  # torch tensors (torch not imported here)
        return jsonable(obj.tolist())
    if isinstance(obj, Path):
        return str(obj)
    if type(obj).__name__ in ("NAType", "NaTType"):  # pandas' missing values (pandas not imported here)
        return None
    return str(obj)


def dumps(obj: Any, **kw: Any) -> str:
    """``json.dumps(jsonable(obj))``, strict (no NaN tokens)."""
    return json.dumps(jsonable(obj), allow_nan=False, **kw)


def write_json_atomic(path: str | os.PathLike, obj: Any, fsync: bool = True) -> None:
    """Write ``obj`` as indented JSON, atomically (temporary file, fsync, rename)."""
    atomic_write_bytes(path, (dumps(obj, indent=2) + "\n").encode(), fsync=fsync)
