"""Range checks for the options dataclasses of the stages: each class calls these from `__post_init__`
with its own limits, so a value that makes no sense (NaN, a negative length, a zero step, a share above
one, an unknown choice) is refused with a `ValueError` naming the option before any work starts."""

from __future__ import annotations

import math
from collections.abc import Iterable


def finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, not {value!r}")
    return value


def at_least(name: str, value: float, low: float) -> None:
    """`value` >= `low` (and finite)."""
    if finite(name, value) < low:
        raise ValueError(f"{name} must be at least {low}, not {value!r}")


def positive(name: str, value: float) -> None:
    if finite(name, value) <= 0:
        raise ValueError(f"{name} must be positive, not {value!r}")


def non_negative(name: str, value: float) -> None:
    at_least(name, value, 0)


def within(name: str, value: float, low: float, high: float) -> None:
    if not low <= finite(name, value) <= high:
        raise ValueError(f"{name} must lie in [{low}, {high}], not {value!r}")


def one_of(name: str, value: object, choices: Iterable[object]) -> None:
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(str, choices))}, not {value!r}")


def all_non_negative(owner: object, names: Iterable[str]) -> None:
    """Every named numeric attribute of `owner` finite and >= 0."""
    for name in names:
        non_negative(name, getattr(owner, name))
