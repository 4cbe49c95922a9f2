"""Guards for user-given values: each raises `InputError` with one line naming the field and
what is allowed. Every parameter dataclass validates through these, so a scene, a `--set`
override and a direct construction all give the same message.

Predicates (`is_number`, `is_finite`, `in_range`, `integer_in`, `one_of`) say whether a value
is allowed; the `require_*` guards raise `InputError(field, allowed)` when it is not. Each
module words its own messages, so the guards take the message text (`allowed`) from the
caller; only `require_bool` and `require_choice` have a default wording."""

from __future__ import annotations

import math
from numbers import Real

from .errors import InputError


def is_number(value) -> bool:
    """A real number that is not a bool (TOML's true/false are not numbers here)."""
    return isinstance(value, Real) and not isinstance(value, bool)


def is_integer(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def is_finite(value) -> bool:
    """A finite real number (not a bool); an int too large for a float is not."""
    if not is_number(value):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def in_range(value, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False,
             hi_open: bool = False) -> bool:
    """A finite real number (not a bool) in [lo, hi]; `lo_open` / `hi_open` exclude a bound."""
    if not is_finite(value):
        return False
    above = value > lo if lo_open else value >= lo
    below = value < hi if hi_open else value <= hi
    return above and below


def integer_in(value, lo: int | None = None, hi: int | None = None) -> bool:
    """An integer (not a bool) in lo..hi (a bound of None is no bound)."""
    return is_integer(value) and (lo is None or value >= lo) and (hi is None or value <= hi)


def one_of(value, choices) -> bool:
    try:
        return value in choices
    except TypeError:  # (e.g. an unhashable value against a set)
        return False


def require(ok: bool, field: str, allowed: str) -> None:
    """Raise InputError(field, allowed) unless `ok`."""
    if not ok:
        raise InputError(field, allowed)


def require_number(value, field: str, allowed: str, lo: float = -math.inf, hi: float = math.inf, *,
                   lo_open: bool = False, hi_open: bool = False):
    """`value` if it is a finite real number in the range (see `in_range`), else InputError."""
    require(in_range(value, lo, hi, lo_open=lo_open, hi_open=hi_open), field, allowed)
    return value


def require_integer(value, field: str, allowed: str, lo: int | None = None, hi: int | None = None):
    """`value` if it is an integer in lo..hi, else InputError."""
    require(integer_in(value, lo, hi), field, allowed)
    return value


def require_bool(value, field: str, allowed: str = "true or false") -> bool:
    require(isinstance(value, bool), field, allowed)
    return value


def require_choice(value, field: str, choices, allowed: str | None = None):
    """`value` if it is one of `choices`, else InputError (by default 'must be one of a, b (got 'x')')."""
    if not one_of(value, choices):
        raise InputError(field, allowed or f"must be one of {', '.join(choices)} (got {value!r})")
    return value


def real_field(obj, name: str) -> float:
    """Coerce field `name` of frozen dataclass `obj` to a finite float, or raise InputError."""
    value = getattr(obj, name)
    require(is_finite(value), name, f"a finite real number (got {value!r})")
    object.__setattr__(obj, name, float(value))
    return float(value)
