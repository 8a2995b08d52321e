"""Validation shared by every options dataclass (robot limits, crowd, controllers): one error format
naming the class, the field, the value and what was expected; and the CLI's numeric flag types."""

from __future__ import annotations

import argparse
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


def flag_int(low: int):
    """An argparse type: an integer >= ``low`` (argparse names the flag in its error)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {value}")
        return value
    return parse


def flag_float(low: float, open_low: bool = False):
    """An argparse type: a finite number >= ``low`` (> ``low`` with ``open_low``); nan and inf are refused."""
    want = f"{'>' if open_low else '>='} {low:g}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number {want}, got {text!r}") from None
        if not math.isfinite(value) or value < low or (open_low and value == low):
            raise argparse.ArgumentTypeError(f"expected a finite number {want}, got {text!r}")
        return value
    return parse
