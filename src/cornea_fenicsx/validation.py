"""Guards for user-given values: each raises `InputError` with one line naming the field and
what is allowed. Every parameter dataclass validates through these, so a scene, a `--set`
override and a direct construction all give the same message."""

from __future__ import annotations

import math
from numbers import Real

from .errors import InputError


def is_number(value) -> bool:
    """A real number that is not a bool (TOML's true/false are not numbers here)."""
    return isinstance(value, Real) and not isinstance(value, bool)


def is_integer(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def real_field(obj, name: str) -> float:
    """Coerce field `name` of frozen dataclass `obj` to a finite float, or raise InputError."""
    value = getattr(obj, name)
    if not is_number(value) or not math.isfinite(value):
        raise InputError(name, f"a finite real number (got {value!r})")
    object.__setattr__(obj, name, float(value))
    return float(value)
