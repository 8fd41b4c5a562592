"""The PX4 ULog file format as bytes, sans I/O.

Layout (PX4 "ULog File Format", docs.px4.io/main/en/dev_log/ulog_file_format;
read by pyulog's ``core.py``, PlotJuggler and Flight Review), little endian:

- header, 16 bytes: magic ``55 4c 6f 67 01 12 35``, version ``01``, uint64
  timestamp (us, the logger's clock at the start of logging);
- then messages, each ``uint16 msg_size`` (payload bytes, header excluded),
  ``uint8 msg_type``, payload.

Definitions section (before any 'A', 'L' or 'C'): 'B' flag bits (first, at
offset 16: compat[8], incompat[8], appended_offsets uint64[3]), 'F' formats
(``name:type field;type field;...``), 'I' info (``uint8 key_len``, ``"type
name"``, value), 'M' multi-info (``uint8 is_continued`` then as 'I'), 'P'
parameters (an 'I' whose type is ``int32_t`` or ``float``), 'Q' default
parameters (``uint8 default_types`` bit 0 system, bit 1 current setup, then as
'I').

Data section: 'A' add-logged (``uint8 multi_id``, ``uint16 msg_id``, name),
'D' data (``uint16 msg_id``, the fields packed without gaps in the format's
order; a ``uint64_t timestamp`` field is required), 'L' logged string
(``uint8 log_level`` ASCII '0'..'7' as syslog, ``uint64 timestamp``, text),
'C' tagged string (level, ``uint16 tag``, timestamp, text), 'O' dropout
(``uint16 duration`` ms), 'S' sync (8 magic bytes), and 'P'/'I' again for
changes during the log.

Strings are not NUL-terminated. Every builder here returns the bytes of one
message; :class:`UlogEncoder` holds what must stay consistent between them
(formats, msg_id numbering) and refuses what a reader would choke on.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

MAGIC = b"\x55\x4c\x6f\x67\x01\x12\x35"
VERSION = 1
SYNC_MAGIC = b"\x2f\x73\x13\x20\x25\x0c\xbb\x12"
MAX_PAYLOAD = 0xFFFF  #: msg_size is a uint16
#: pyulog treats a message of more than 10000 bytes as corruption; stay under it
READER_MAX_PAYLOAD = 10000
MULTI_PIECE = 1000  #: bytes of a long text per 'M' message

#: ULog base types: (struct code, size in bytes)
TYPES = {
    "int8_t": ("b", 1),
    "uint8_t": ("B", 1),
    "int16_t": ("h", 2),
    "uint16_t": ("H", 2),
    "int32_t": ("i", 4),
    "uint32_t": ("I", 4),
    "int64_t": ("q", 8),
    "uint64_t": ("Q", 8),
    "float": ("f", 4),
    "double": ("d", 8),
    "bool": ("?", 1),
    "char": ("c", 1),
}

#: syslog levels as PX4 writes them into 'L' ('0' + level)
LEVELS = {"EMERG": 0, "ALERT": 1, "CRIT": 2, "ERR": 3, "WARNING": 4, "NOTICE": 5, "INFO": 6, "DEBUG": 7}
#: MAVLink MAV_SEVERITY uses the same numbering (0 emergency .. 7 debug)

DEFAULT_SYSTEM, DEFAULT_CURRENT_SETUP = 1, 2  #: 'Q' default_types bits


class UlogError(ValueError):
    """A message that would make an unreadable ULog; the text names what and where."""


def _msg(kind: str, payload: bytes) -> bytes:
    if len(payload) > READER_MAX_PAYLOAD:
        raise UlogError(f"ULog '{kind}' message of {len(payload)} bytes: readers refuse more than {READER_MAX_PAYLOAD}")
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def _ascii(text: str, what: str) -> bytes:
    try:
        return text.encode("ascii")
    except UnicodeEncodeError:
        raise UlogError(f"{what} {text!r} is not ASCII") from None


@dataclass(frozen=True)
class Field:
    """One field of a format: ULog base type, array length (0 = scalar), name."""

    type: str
    name: str
    length: int = 0

    def __post_init__(self):
        if self.type not in TYPES:
            raise UlogError(f"field {self.name!r}: unknown ULog type {self.type!r} (one of {', '.join(TYPES)})")
        if not self.name.isidentifier():
            raise UlogError(f"field name {self.name!r} is not an identifier")
        if self.length < 0:
            raise UlogError(f"field {self.name!r}: negative array length {self.length}")

    @property
    def text(self) -> str:
        return f"{self.type}[{self.length}] {self.name}" if self.length else f"{self.type} {self.name}"

    @property
    def count(self) -> int:
        return self.length or 1


@dataclass(frozen=True)
class Format:
    """A message format ('F'): a name and its fields, ``timestamp`` (uint64_t) first."""

    name: str
    fields: tuple[Field, ...]

    def __post_init__(self):
        if not self.name.isidentifier():
            raise UlogError(f"format name {self.name!r} is not an identifier")
        if not self.fields or self.fields[0] != Field("uint64_t", "timestamp"):
            raise UlogError(
                f"format {self.name!r}: the first field must be 'uint64_t timestamp' "
                "(readers take the sample time from it)"
            )
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise UlogError(f"format {self.name!r}: a field name repeats ({names})")

    @property
    def text(self) -> str:
        return self.name + ":" + "".join(f.text + ";" for f in self.fields)

    @property
    def struct(self) -> struct.Struct:
        """Packs the fields without gaps, in order (ULog data has no alignment)."""
        return struct.Struct(
            "<" + "".join(f"{f.count}{TYPES[f.type][0]}" if f.length else TYPES[f.type][0] for f in self.fields)
        )

    @property
    def dtype(self) -> np.dtype:
        """The same layout as a numpy record, for packing whole arrays at once."""
        return np.dtype(
            [
                (f.name, "<" + TYPES[f.type][0].replace("?", "b1"), (f.length,))
                if f.length
                else (f.name, "<" + TYPES[f.type][0].replace("?", "b1"))
                for f in self.fields
            ]
        )


def header(timestamp_us: int) -> bytes:
    return MAGIC + struct.pack("<BQ", VERSION, int(timestamp_us))


def flag_bits(compat: int = 0, incompat: int = 0) -> bytes:
    """'B': nothing appended (offsets 0); bit 0 of compat flags the 'Q' default parameters."""
    payload = bytes([compat & 0xFF]) + bytes(7) + bytes([incompat & 0xFF]) + bytes(7) + struct.pack("<3Q", 0, 0, 0)
    return _msg("B", payload)


def _typed_value(key: str, value) -> tuple[str, bytes]:
    """(ULog type name, packed value) for an info or parameter value."""
    if isinstance(value, str):
        raw = _ascii(value, f"info {key!r} value") if value.isascii() else value.encode("utf-8")
        return f"char[{len(raw)}]", raw
    if isinstance(value, (bool, int, np.integer)):
        v = int(value)
        if not -(2**31) <= v < 2**31:
            if 0 <= v < 2**32:
                return "uint32_t", struct.pack("<I", v)
            raise UlogError(f"{key!r}: integer {v} does not fit int32/uint32")
        return "int32_t", struct.pack("<i", v)
    if isinstance(value, (float, np.floating)):
        return "float", struct.pack("<f", float(value))
    raise UlogError(f"{key!r}: cannot log a {type(value).__name__} as info or parameter")


def _key_value(key: str, value, type_name: str | None = None) -> bytes:
    if type_name is None:
        type_name, raw = _typed_value(key, value)
    else:
        code = TYPES[type_name][0]
        raw = struct.pack("<" + code, value)
    k = _ascii(f"{type_name} {key}", "info key")
    if len(k) > 255:
        raise UlogError(f"info key {key!r} is longer than 255 bytes with its type")
    return bytes([len(k)]) + k + raw


def info(key: str, value, type_name: str | None = None) -> bytes:
    """'I': ``key`` with a str (char[n]), int (int32_t, or uint32_t when >= 2^31) or float value."""
    return _msg("I", _key_value(key, value, type_name))


def info_multiple(key: str, value, continued: bool = False, type_name: str | None = None) -> bytes:
    """'M': one piece of a multi-part info value (``continued`` for the second piece on)."""
    return _msg("M", bytes([1 if continued else 0]) + _key_value(key, value, type_name))


def _param_value(name: str, value) -> tuple[str, object]:
    if len(name) > 16 or not name.isascii():
        raise UlogError(f"parameter name {name!r}: PX4 names are at most 16 ASCII characters")
    if isinstance(value, (bool, int, np.integer)):
        return "int32_t", int(value)
    return "float", float(value)


def parameter(name: str, value) -> bytes:
    """'P': an int parameter as int32_t, anything else as float (PX4's two types)."""
    t, v = _param_value(name, value)
    return _msg("P", _key_value(name, v, t))


def parameter_default(name: str, value, default_types: int = DEFAULT_SYSTEM | DEFAULT_CURRENT_SETUP) -> bytes:
    """'Q': ``value`` is the default of ``name`` for the bits of ``default_types``."""
    t, v = _param_value(name, value)
    return _msg("Q", bytes([default_types]) + _key_value(name, v, t))


def format_message(fmt: Format) -> bytes:
    return _msg("F", _ascii(fmt.text, "format"))


def add_logged(msg_id: int, name: str, multi_id: int = 0) -> bytes:
    return _msg("A", struct.pack("<BH", multi_id, msg_id) + _ascii(name, "topic name"))


def logging(level: int, timestamp_us: int, text: str) -> bytes:
    """'L': ``level`` 0 (emergency) .. 7 (debug), written as ASCII '0' + level like PX4."""
    if not 0 <= level <= 7:
        raise UlogError(f"log level {level} outside 0..7")
    return _msg("L", struct.pack("<BQ", ord("0") + level, int(timestamp_us)) + text.encode("utf-8", "replace"))


def logging_tagged(level: int, tag: int, timestamp_us: int, text: str) -> bytes:
    if not 0 <= level <= 7:
        raise UlogError(f"log level {level} outside 0..7")
    return _msg("C", struct.pack("<BHQ", ord("0") + level, tag, int(timestamp_us)) + text.encode("utf-8", "replace"))


def dropout(duration_ms: int) -> bytes:
    """'O': data was lost for ``duration_ms`` (clamped to the field's uint16)."""
    return _msg("O", struct.pack("<H", max(0, min(0xFFFF, int(duration_ms)))))


def sync() -> bytes:
    """'S': a reader that lost its place finds the next message after these bytes."""
    return _msg("S", SYNC_MAGIC)


class UlogEncoder:
    """The bytes of one ULog file, message by message, kept consistent.

    Call :meth:`begin` once (header, flag bits, info, parameters, formats),
    then :meth:`subscribe` per topic instance and :meth:`data` per sample. A
    definition after the data section has begun is refused: readers stop
    reading definitions at the first 'A'. Formats may be added only before
    :meth:`begin` returns (pass them to it).
    """

    def __init__(self):
        self._formats: dict[str, Format] = {}
        self._structs: dict[int, tuple[struct.Struct, int]] = {}
        self._sizes: dict[int, int] = {}
        self._next_id = 0
        self._begun = False

    def begin(
        self,
        timestamp_us: int,
        formats,
        info_values: dict,
        params: dict,
        defaults: dict | None = None,
        multi_info: dict | None = None,
    ) -> bytes:
        """The definitions section. ``multi_info``: long texts (name -> str) as 'M' pieces of at most
        :data:`MULTI_PIECE` bytes (readers join them: pyulog's ``msg_info_multiple_dict``)."""
        if self._begun:
            raise UlogError("begin() was already called for this file")
        parts = [header(timestamp_us), flag_bits(compat=1 if defaults else 0)]
        parts += [info(k, v) for k, v in info_values.items()]
        for key, text in (multi_info or {}).items():
            raw = text.encode("utf-8")
            pieces = [raw[i : i + MULTI_PIECE] for i in range(0, len(raw), MULTI_PIECE)] or [b""]
            for i, piece in enumerate(pieces):
                k = _ascii(f"char[{len(piece)}] {key}", "info key")
                parts.append(_msg("M", bytes([1 if i else 0, len(k)]) + k + piece))
        for fmt in formats:
            if fmt.name in self._formats:
                raise UlogError(f"format {fmt.name!r} given twice")
            self._formats[fmt.name] = fmt
            parts.append(format_message(fmt))
        parts += [parameter(k, v) for k, v in params.items()]
        parts += [parameter_default(k, v) for k, v in (defaults or {}).items()]
        self._begun = True
        return b"".join(parts)

    def subscribe(self, name: str, multi_id: int = 0) -> tuple[int, bytes]:
        """(msg_id, the 'A' message) for an instance of the format ``name``."""
        if not self._begun:
            raise UlogError("subscribe() before begin()")
        fmt = self._formats.get(name)
        if fmt is None:
            raise UlogError(f"no format {name!r} was defined (defined: {', '.join(self._formats)})")
        msg_id = self._next_id
        self._next_id += 1
        st = fmt.struct
        if st.size + 2 > READER_MAX_PAYLOAD:
            raise UlogError(f"format {name!r} is {st.size} bytes a sample: more than a reader accepts")
        # the 'D' header (size, type, msg_id) packed together with the fields: one pack per sample
        self._structs[msg_id] = (struct.Struct("<HBH" + st.format[1:]), st.size + 2)
        self._sizes[msg_id] = st.size
        return msg_id, add_logged(msg_id, name, multi_id)

    def data(self, msg_id: int, *values) -> bytes:
        """'D' for one sample: ``values`` flattened in the format's field order."""
        st, size = self._structs[msg_id]
        return st.pack(size, 0x44, msg_id, *values)

    def data_raw(self, msg_id: int, packed: bytes) -> bytes:
        """'D' around an already packed sample (e.g. a numpy record's bytes)."""
        if len(packed) != self._sizes[msg_id]:
            raise UlogError(f"msg_id {msg_id}: sample of {len(packed)} bytes, the format has {self._sizes[msg_id]}")
        return struct.pack("<HBH", len(packed) + 2, 0x44, msg_id) + packed

    def data_block(self, msg_id: int, rows: np.ndarray) -> bytes:
        """'D' messages for many samples at once: ``rows`` a structured array of the format's
        :attr:`Format.dtype`; one ``tobytes`` instead of one pack per sample."""
        size = self._sizes[msg_id]
        if rows.dtype.itemsize != size:
            raise UlogError(f"msg_id {msg_id}: rows of {rows.dtype.itemsize} bytes, the format has {size}")
        full = np.empty(
            rows.shape[0], dtype=np.dtype([("size", "<u2"), ("type", "u1"), ("msg_id", "<u2"), ("sample", rows.dtype)])
        )
        full["size"] = size + 2
        full["type"] = 0x44
        full["msg_id"] = msg_id
        full["sample"] = rows
        return full.tobytes()

    def format(self, name: str) -> Format:
        return self._formats[name]
