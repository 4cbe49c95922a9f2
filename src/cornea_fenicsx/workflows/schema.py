"""A TOML table validated into a (nested) parameter dataclass: unknown keys, wrong types and
out-of-range values are rejected with one line naming the dotted key (e.g. `mesh.n_layers: ...`)."""

from __future__ import annotations

import dataclasses
import math
import typing

from ..errors import InputError


def _type_name(tp) -> str:
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false",
            tuple: "an array of numbers", dict: "a table"}.get(tp, getattr(tp, "__name__", str(tp)))


def _check_value(value, tp, key):
    """Type-check one TOML value against a dataclass field type (no silent coercion). An
    Optional[X] field (None by default: TOML has no null) takes an X when given, or None from
    a dict."""
    args = typing.get_args(tp)
    if typing.get_origin(tp) is typing.Union and len(args) == 2 and type(None) in args:
        if value is None:  # from a Scene's to_dict (a TOML file cannot say null)
            return None
        tp = args[0] if args[1] is type(None) else args[1]
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(key, f"must be a number (got {value!r})")
        try:
            number = float(value)  # an integer beyond the float range overflows
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise InputError(key, f"must be finite (got {value!r:.40})")
        return number
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(key, f"must be an integer (got {value!r})")
        return value
    if tp is bool or tp is str:
        if not isinstance(value, tp):
            raise InputError(key, f"must be {_type_name(tp)} (got {value!r})")
        return value
    if tp is tuple:
        if not isinstance(value, list):
            raise InputError(key, f"must be an array of numbers (got {value!r})")
        return tuple(_check_value(v, float, key) for v in value)
    if tp is dict:
        if not isinstance(value, dict):
            raise InputError(key, f"must be a table (got {value!r})")
        return dict(value)
    raise TypeError(f"unsupported field type {tp} for {key}")


def build(cls, table, prefix: str = ""):
    """Validate a (nested) TOML table into dataclass `cls`, naming keys by their dotted path."""
    if not isinstance(table, dict):
        raise InputError(prefix.rstrip(".") or "scene", "must be a table")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in table:
        if key not in names:
            raise InputError(prefix + key, f"unknown key; allowed: {', '.join(sorted(names))}")
    kwargs = {}
    for name, value in table.items():
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = build(tp, value, f"{prefix}{name}.")
        else:
            kwargs[name] = _check_value(value, tp, prefix + name)
    try:
        return cls(**kwargs)
    except InputError as err:
        raise err.prefixed(prefix) from None
