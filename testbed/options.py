"""Validation shared by every options dataclass (robot limits, crowd, controllers): one error format
naming the class, the field, the value and what was expected."""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any, TypeVar

T = TypeVar("T")


def check_positive(obj: Any, names: tuple[str, ...]) -> None:
    """Each named field must be > 0."""
    for name in names:
        if not getattr(obj, name) > 0:
            raise ValueError(f"{type(obj).__name__}.{name} must be > 0, got {getattr(obj, name)}")


def check_ranges(obj: Any, ranges: dict[str, tuple[float, float, bool]]) -> None:
    """Each field must be a real number in (lo, hi] (``lo_open``) or [lo, hi]: ``{name: (lo, hi, lo_open)}``."""
    for name, (lo, hi, lo_open) in ranges.items():
        value = getattr(obj, name)
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isnan(value)
        ok = ok and (value > lo if lo_open else value >= lo) and value <= hi
        if not ok:
            raise ValueError(f"{type(obj).__name__}.{name} = {value!r} is out of range; valid: {'(' if lo_open else '['}{lo}, {hi}]")


def from_options(cls: type[T], options: dict[str, Any], label: str) -> T:
    """Build ``cls`` from keyword options; an unknown key is a ValueError listing the valid ones."""
    valid = [f.name for f in fields(cls)]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"unknown {label} option(s) {unknown}; valid options: {valid}")
    return cls(**options)
