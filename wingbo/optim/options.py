"""Type-check optimiser options against the fields of their config dataclass.

``check_options(ConfigClass, options, method)`` runs before an optimiser (and before any run
directory) is made, so ``--option num_restarts=1.5`` or ``--option trust_region=maybe`` is
refused at once with one line naming the option, the value and the expected type, instead of
failing in the middle of a run. Ranges are the config's own ``__post_init__`` checks.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import types
import typing
from typing import Any, Mapping

from wingbo.errors import OptionError

__all__ = ["check_options", "describe_type", "option_types"]


def describe_type(tp: Any) -> str:
    """A type annotation in words (``int | None`` -> ``an integer or null``)."""
    args = typing.get_args(tp)
    if _is_union(tp):
        return " or ".join(describe_type(a) for a in args)
    if typing.get_origin(tp) is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if typing.get_origin(tp) in (tuple, list):
        inner = args[0] if args else Any
        return f"a list of {describe_type(inner).removeprefix('a ').removeprefix('an ')}s"
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string",
            type(None): "null"}.get(tp, getattr(tp, "__name__", str(tp)))


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType)


def _convert(tp: Any, value: Any) -> tuple[bool, Any]:
    """(ok, value converted to the field's type)."""
    if tp is Any:
        return True, value
    if _is_union(tp):
        for arg in typing.get_args(tp):
            ok, v = _convert(arg, value)
            if ok:
                return True, v
        return False, value
    if tp is type(None):
        return value is None, value
    if typing.get_origin(tp) is typing.Literal:
        return value in typing.get_args(tp), value
    if tp is bool:
        return isinstance(value, bool), value
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if tp is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        return ok, float(value) if ok else value
    if tp is str:
        return isinstance(value, str), value
    if typing.get_origin(tp) in (tuple, list):
        if not isinstance(value, (list, tuple)):
            return False, value
        args = typing.get_args(tp)
        inner = args[0] if args else Any
        out = []
        for v in value:
            ok, c = _convert(inner, v)
            if not ok:
                return False, value
            out.append(c)
        return True, tuple(out) if typing.get_origin(tp) is tuple else out
    return True, value  # an annotation this checker does not know: the config checks it


#: constructor parameters that are not options (the problem and the seed give them)
NOT_OPTIONS = ("self", "dim", "n_constraints", "seed", "known_constraints", "raw_bounds", "config", "options",
               "n_objectives", "known_objectives")


def option_types(source: Any) -> dict[str, Any]:
    """``{option: annotation}`` of a class's ``option_fields()``, of a config dataclass, or of a
    constructor's keyword parameters."""
    if callable(getattr(source, "option_fields", None)):
        return dict(source.option_fields())
    if dataclasses.is_dataclass(source):
        hints = typing.get_type_hints(source)
        return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(source)}
    fn = source.__init__ if isinstance(source, type) else source
    hints = typing.get_type_hints(fn)
    return {name: hints.get(name, Any) for name, p in inspect.signature(fn).parameters.items()
            if name not in NOT_OPTIONS and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}


def check_options(source: Any, options: Mapping[str, Any], method: str) -> dict[str, Any]:
    """``options`` checked against ``source`` (a config dataclass, or a class whose constructor's
    keyword parameters are the options) and converted (ints to floats where a number is
    expected); ``OptionError`` for an unknown option or a value of the wrong type."""
    fields = option_types(source)
    hints = fields
    out: dict[str, Any] = {}
    for key, value in options.items():
        if key not in fields:
            raise OptionError(f"method {method!r}: unknown option {key!r}; its options are {sorted(fields)}")
        ok, converted = _convert(hints.get(key, Any), value)
        if not ok:
            raise OptionError(f"method {method!r}: option {key}={value!r}: expected {describe_type(hints[key])}")
        out[key] = converted
    return out
