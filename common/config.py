"""Validation shared by every service's typed configuration: a bad value fails at start with
an error naming the field and its allowed range, rather than mid-study."""

from __future__ import annotations

import math
from typing import Mapping

__all__ = ["check_range", "check_ranges", "check_bool"]


def check_range(
    name: str, value: object, lo: float, hi: float, *, low_open: bool = False, allowed: str | None = None
) -> None:
    """Raise ValueError unless ``value`` is a finite number in [lo, hi] ((lo, hi] if low_open).
    ``allowed``: the range as the error should state it (e.g. "(0, 10] m/s")."""
    ok = (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and math.isfinite(value)
        and (lo < value if low_open else lo <= value)
        and value <= hi
    )
    if not ok:
        bracket = "(" if low_open else "["
        raise ValueError(f"{name}: {value!r} is outside {allowed or f'{bracket}{lo}, {hi}]'}")


def check_ranges(obj: object, ranges: Mapping[str, tuple[float, float]]) -> None:
    """check_range for each field of ``obj`` named in ``ranges`` (name -> (lo, hi))."""
    for name, (lo, hi) in ranges.items():
        check_range(name, getattr(obj, name), lo, hi)


def check_bool(name: str, value: object) -> None:
    if not isinstance(value, bool):
        raise ValueError(f"{name}: {value!r} must be true or false")
