"""Typed, strict TOML loading into frozen dataclasses.

``build(cls, table, where)`` turns one TOML table into an instance of the
dataclass ``cls``: every key must be a field (a misspelt key is an error, not
silently ignored), every value must have the field's type, nested dataclasses
come from sub-tables, and a field without a default is required. The
dataclass's own ``__post_init__`` checks ranges; whatever it raises is
re-raised as :class:`ConfigError` carrying the file and the table, so every
message names what was wrong and where.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import types
import typing
from pathlib import Path


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names file and key."""


@dataclasses.dataclass(frozen=True)
class Where:
    """A location in a configuration: the file and the dotted table path."""

    source: str
    table: str = ""

    def key(self, name: str) -> str:
        return f"{self.table}.{name}" if self.table else name

    def child(self, name: str) -> Where:
        return Where(self.source, self.key(name))

    def error(self, message: str, key: str | None = None) -> ConfigError:
        at = self.key(key) if key is not None else (self.table or "<top level>")
        return ConfigError(f"{self.source}: [{at}] {message}")


def read_toml(path: str | Path) -> dict:
    """Parse a TOML file; syntax errors name the file."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except OSError as exc:  # a directory, no permission
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a TOML file: byte {exc.start} is not UTF-8 text") from None
    except RecursionError:
        raise ConfigError(f"{path}: not usable TOML: arrays or tables nested too deeply") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def build(cls, table, where: Where):
    """An instance of dataclass ``cls`` from the TOML ``table`` (see module doc)."""
    if not isinstance(table, dict):
        raise where.error(f"must be a table, got {type(table).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise where.error(f"unknown key {unknown[0]!r}; expected one of: {', '.join(sorted(fields))}", unknown[0])
    values = {}
    for name, f in fields.items():
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise where.error("is required", name)
            continue
        values[name] = convert(hints[name], table[name], where, name)
    try:
        return cls(**values)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise located(where, exc) from None


def located(where: Where, exc: Exception) -> ConfigError:
    """A dataclass's own check, ``"field: message"``, as an error at that key."""
    text = str(exc)
    # "field: message" or "field must ..." (the physics' parameter classes)
    match = re.match(r"^([A-Za-z_][\w.\[\]]*)(?::\s+|\s+(?=must\b|needs\b))(.*)$", text, re.S)
    if match:
        return where.error(match.group(2), match.group(1))
    return where.error(text)


def convert(hint, value, where: Where, name: str):
    """Check ``value`` against the type ``hint`` and convert it (lists to tuples)."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        return build(hint, value, where.child(name))
    if origin is typing.Literal:
        if value not in args:
            raise where.error(f"must be one of {', '.join(repr(a) for a in args)}, got {value!r}", name)
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return convert(arg, value, where, name)
            except ConfigError as exc:
                errors.append(str(exc))
        raise errors[0] if len(errors) == 1 else where.error(f"has the wrong type: {value!r}", name)
    if origin is tuple:
        if not isinstance(value, list):
            raise where.error(f"must be an array, got {_kind(value)} {value!r}", name)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert(args[0], v, where, f"{name}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise where.error(f"must have {len(args)} elements, got {len(value)}", name)
        return tuple(convert(a, v, where, f"{name}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise where.error(f"must be a number, got {_kind(value)} {value!r}", name)
        value = float(value)
        if math.isnan(value):
            raise where.error("must be a number, got nan", name)
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise where.error(f"must be an integer, got {_kind(value)} {value!r}", name)
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise where.error(f"must be true or false, got {_kind(value)} {value!r}", name)
        return value
    if hint is str:
        if not isinstance(value, str):
            raise where.error(f"must be a string, got {_kind(value)} {value!r}", name)
        return value
    raise where.error(f"has a type the loader does not know: {hint!r}", name)


def _kind(value) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "array", dict: "table"}.get(
        type(value), type(value).__name__
    )


def field_docs(cls) -> dict[str, str]:
    """``{field: doc}`` from the ``doc`` metadata of a dataclass's fields."""
    return {f.name: f.metadata.get("doc", "") for f in dataclasses.fields(cls)}
