"""Validation helpers shared by the physics' parameter classes.

Each raises ValueError naming the field, so the configuration loader can
report the file and the key.
"""

from __future__ import annotations

import math
import numbers
import operator

import numpy as np


def real(name: str, value: object) -> float:
    """A finite real number (not a bool) as a float."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite float, got {value!r}")
    return float(value)


def positive(name: str, value: object) -> float:
    v = real(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return v


def non_negative(name: str, value: object) -> float:
    v = real(name, value)
    if v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


def positive_triple(name: str, value: object) -> tuple[float, float, float]:
    """Three finite reals, each > 0."""
    try:
        items = tuple(value)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(f"{name} must be a sequence of 3 floats, got {value!r}") from None
    if len(items) != 3:
        raise ValueError(f"{name} must have 3 entries, got {value!r}")
    return tuple(positive(name, v) for v in items)  # type: ignore[return-value]


def readonly(a: np.ndarray) -> np.ndarray:
    """``a`` made read-only, so a cached array cannot be changed by a caller."""
    a.setflags(write=False)
    return a


def integer(name: str, value: object, minimum: int, maximum: int | None = None) -> int:
    """An integer (not a bool) with ``minimum <= value`` (``< maximum`` when given)."""
    span = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum})"
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an integer {span}, got {value!r}")
    try:
        n = operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be an integer {span}, got {value!r}") from None
    if n < minimum or (maximum is not None and n >= maximum):
        raise ValueError(f"{name} must be an integer {span}, got {value!r}")
    return n


def floats(name: str, value: object, length: int | None = None, what: str = "") -> tuple[float, ...]:
    """A non-empty sequence of finite reals (of ``length`` when given) as a tuple of floats."""
    try:
        items = tuple(value)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(f"{name} must be a sequence of finite floats, got {value!r}") from None
    if not items:
        raise ValueError(f"{name} must not be empty, got {value!r}")
    if length is not None and len(items) != length:
        raise ValueError(f"{name} must have {length} entries{what}, got {value!r}")
    for v in items:
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
            raise ValueError(f"{name} must contain finite floats, got {value!r}")
    return tuple(float(v) for v in items)
