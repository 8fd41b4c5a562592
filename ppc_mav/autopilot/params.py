"""The parameter table, as the MAVLink parameter protocol sees it.

Names are at most 16 characters (PARAM_VALUE.param_id). Values travel in the
float ``param_value`` field with PX4's byte-wise encoding: an INT32 parameter's
four bytes are copied into the float unchanged, not converted
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), so integers above 2^24
survive. Every parameter has a range; a set outside it, or of the wrong type,
is refused and the table is unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from ..mavlink.wire import INT32, REAL32, decode_value, encode_value  # noqa: F401 - the wire encoding, re-exported


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, type, default, range and what it means."""

    name: str
    param_type: int
    default: float
    minimum: float
    maximum: float
    doc: str
    unit: str = ""

    def __post_init__(self):
        if not (1 <= len(self.name) <= 16) or not all(c.isalnum() or c == "_" for c in self.name):
            raise ValueError(f"parameter name {self.name!r}: 1-16 characters of A-Z, 0-9 and _")
        if not self.minimum <= self.default <= self.maximum:
            raise ValueError(f"parameter {self.name}: default {self.default} outside [{self.minimum}, {self.maximum}]")


class ParamError(ValueError):
    """A refused PARAM_SET; the message says why."""


class ParamTable:
    """Ordered parameters with values; ``on_change(name, value)`` after each set."""

    def __init__(self, specs: list[ParamSpec], on_change: Callable[[str, float], None] | None = None):
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError("duplicate parameter names")
        self.specs = list(specs)
        self.index = {s.name: i for i, s in enumerate(specs)}
        self.values = {s.name: (int(s.default) if s.param_type == INT32 else float(s.default)) for s in specs}
        self.on_change = on_change

    def __len__(self) -> int:
        return len(self.specs)

    def __getitem__(self, name: str):
        return self.values[name]

    def spec(self, name: str) -> ParamSpec:
        return self.specs[self.index[name]]

    def set(self, name: str, value, param_type: int | None = None):
        """Set a value (already decoded); raises :class:`ParamError`."""
        if name not in self.index:
            raise ParamError(f"unknown parameter {name!r}")
        spec = self.spec(name)
        if param_type is not None and param_type != spec.param_type:
            raise ParamError(f"{name}: wrong type {param_type}, the parameter is type {spec.param_type}")
        if isinstance(value, float) and not math.isfinite(value):
            raise ParamError(f"{name}: value {value} is not finite")
        if spec.param_type == INT32:
            if float(value) != int(value):
                raise ParamError(f"{name}: {value} is not an integer")
            value = int(value)
        else:
            value = float(value)
        if not spec.minimum <= value <= spec.maximum:
            raise ParamError(f"{name}: {value} outside [{spec.minimum:g}, {spec.maximum:g}]")
        old = self.values[name]
        self.values[name] = value
        if self.on_change is not None and value != old:
            try:
                self.on_change(name, value)
            except ValueError as exc:
                self.values[name] = old
                raise ParamError(f"{name}: {exc}") from None
        return value

    def value_message(self, mav, name: str):
        """PARAM_VALUE for ``name``, built with the pymavlink object ``mav``."""
        spec = self.spec(name)
        return mav.param_value_encode(
            name.encode("ascii"),
            encode_value(self.values[name], spec.param_type),
            spec.param_type,
            len(self.specs),
            self.index[name],
        )
