"""Write the small TOML documents wingbo reads back with ``tomllib`` (configs, specs).

Hand-written because the standard library only reads TOML and the subset needed here is
tiny: tables of strings, numbers, booleans and (nested) arrays of them, one level of
sub-tables. ``tomllib.loads(dumps(doc)) == doc`` for every such ``doc`` (tested).
"""

from __future__ import annotations

import json
import math
from typing import Any, Mapping

__all__ = ["dumps", "read_config_file"]


def read_config_file(path, what: str = "config") -> dict[str, Any]:
    """The TOML document of a config file; ``wingbo.errors.ConfigError`` (one line naming the
    file) for a missing file, a folder, a file that is not text or not TOML, and an empty
    document (which would otherwise silently mean "all the defaults")."""
    import tomllib
    from pathlib import Path

    from wingbo.errors import ConfigError

    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such {what} file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a folder, not a {what} file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text (TOML) file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the {what} file ({exc.strerror or exc})") from None
    if not doc:
        raise ConfigError(f"{p}: the {what} file holds no settings (empty); write the settings, or leave "
                          "--config out for the default")
    return doc


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as a TOML value")


def dumps(doc: Mapping[str, Any], _prefix: str = "") -> str:
    """TOML text of ``doc``: plain keys first, then ``[tables]`` (recursively); ``None`` values are left out."""
    lines, tables = [], []
    for k, v in doc.items():
        if v is None:
            continue
        if isinstance(v, Mapping):
            tables.append((k, v))
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{_prefix}.{_key(k)}" if _prefix else _key(k)
        out += ("\n" if out else "") + f"[{name}]\n" + dumps(v, name)
    return out


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)
