"""The telemetry log (.tlog) format, as MAVProxy writes and pymavlink reads it.

A .tlog is a bare sequence of records, no file header::

    record = stamp (8 bytes, big-endian unsigned, microseconds since the UNIX
             epoch) + one raw MAVLink frame (v1 or v2, with its signature if
             the frame is signed)

pymavlink's reader (``mavutil.mavlink_connection("FLIGHT.tlog")``) sets each
message's ``_timestamp`` to ``stamp * 1e-6`` and its ``_link`` to ``stamp & 3``:
MAVProxy keeps the link number in the two low bits of the stamp (3 for what it
sent itself), see :func:`stamp_us`.

The frame functions below are sans-I/O and work on bytes. They find frames by
their header alone and do NOT check CRCs: the recorder logs what arrived, and
judging a frame (CRC, unknown message id, signature) is the reader's job, as
pymavlink does when it reads the log. The one check made is on the v2
``incompat_flags``: a frame with a flag other than "signed" has a layout nobody
knows, so that byte is not taken as a frame start.

:class:`TlogWriter` is the only part that touches a file.
"""

from __future__ import annotations

import fcntl
import os
import struct
from pathlib import Path

from ..mavlink.frames import (  # noqa: F401  (re-exported: the tlog API)
    CRC_LEN,
    HEADER_LEN_V1,
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    MAX_FRAME_LEN,
    SIGNATURE_LEN,
    frame_length,
    split_frames,
)

STAMP_LEN = 8
MAX_RECORD_LEN = STAMP_LEN + MAX_FRAME_LEN
LINK_SENT = 3  # MAVProxy's link number for the frames it sent itself

_STAMP = struct.Struct(">Q")


def frame_ids(frame: bytes) -> tuple[int, int, int]:
    """``(system id, component id, message id)`` from a frame's header (v1 or v2)."""
    if frame[0] == MAGIC_V1:
        return frame[3], frame[4], frame[5]
    return frame[5], frame[6], frame[7] | frame[8] << 8 | frame[9] << 16


def stamp_us(wall_time_s: float, link: int = 0) -> int:
    """A record stamp for UNIX time ``wall_time_s`` with MAVProxy's link number
    (0..3) in its two low bits, which pymavlink reads back as ``msg._link``."""
    if not 0 <= link <= 3:
        raise ValueError(f"link must be 0..3, got {link}")
    return (int(wall_time_s * 1e6) & ~3) | link


def encode_record(timestamp_us: int, frame: bytes) -> bytes:
    """One record: the 8-byte big-endian stamp, then the frame as it is."""
    return _STAMP.pack(timestamp_us) + bytes(frame)


def scan(data: bytes) -> tuple[list[tuple[int, bytes]], int]:
    """The whole records at the start of a tlog, and the byte length they cover.

    A record is whole when its 8-byte stamp and its complete frame (by
    :func:`frame_length`) are present. Scanning stops at the first record that
    is not, so a torn last record (a kill or power loss mid-write) is left out
    and ``good_length`` is where it begins; ``good_length == len(data)`` when
    the log is intact.
    """
    records = []
    off, end = 0, len(data)
    while off + STAMP_LEN < end:
        n = frame_length(data, off + STAMP_LEN)
        if n is None:
            break
        (stamp,) = _STAMP.unpack_from(data, off)
        records.append((stamp, bytes(data[off + STAMP_LEN : off + STAMP_LEN + n])))
        off += STAMP_LEN + n
    return records, off


class TlogWriter:
    """Appends records to a .tlog so that a kill at any moment leaves a readable log.

    Each record goes to the kernel in ONE ``os.write`` on an unbuffered
    ``O_APPEND`` descriptor: there is no user-space buffer for a kill -9 to
    lose, and a kill can tear at most the record being written. :meth:`flush`
    (``fsync``) covers power loss; call :meth:`maybe_flush` often and it syncs
    every ``flush_interval_s`` seconds.

    ``append=False`` starts an empty file (an existing one is overwritten).
    ``append=True`` keeps an existing log: it is scanned, a torn last record is
    cut off (``truncated_bytes``) and new records follow the whole ones
    (``kept_records``). A non-empty file with no whole record is refused
    (ValueError) as not being a tlog; so is damage that is more than one torn
    record, which truncating would destroy. The file is locked (``flock``)
    while open so a second recorder cannot write into it.
    """

    def __init__(self, path, append: bool = False, *, flush_interval_s: float = 1.0):
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s must be > 0, got {flush_interval_s}")
        self.path = Path(path)
        self.flush_interval_s = flush_interval_s
        self.records = 0
        self.bytes = 0
        self.kept_records = 0
        self.truncated_bytes = 0
        self._last_flush_s: float | None = None
        self._dirty = False
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND | getattr(os, "O_CLOEXEC", 0)
        try:
            self._fd = os.open(self.path, flags, 0o644)
        except OSError as exc:
            raise OSError(f"cannot open {self.path} for writing: {exc.strerror}") from None
        try:
            try:
                fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise OSError(f"{self.path} is being written by another process") from None
            if append:
                self._recover()
            else:
                os.ftruncate(self._fd, 0)
        except BaseException:
            os.close(self._fd)
            raise

    def _recover(self) -> None:
        with open(self.path, "rb") as f:
            data = f.read()
        records, good = scan(data)
        tail = data[good:]
        if data and not records:
            raise ValueError(
                f"{self.path} does not look like a tlog (no whole record in {len(data)} bytes); not appending to it"
            )
        # One torn record is what a kill leaves; zeros are blocks the file
        # system allocated but never wrote before a power loss. Anything else
        # means damage inside the log, and cutting there would destroy the rest.
        if len(tail) > MAX_RECORD_LEN and tail.count(0) != len(tail):
            raise ValueError(
                f"{self.path} is damaged at byte {good} ({len(tail)} bytes follow the last whole "
                "record, more than one torn record); not appending to it"
            )
        if tail:
            os.ftruncate(self._fd, good)
            os.fsync(self._fd)
        self.kept_records = len(records)
        self.truncated_bytes = len(tail)

    @property
    def closed(self) -> bool:
        return self._fd is None

    def write(self, timestamp_us: int, frame: bytes) -> None:
        """Append one record (stamp in microseconds since the UNIX epoch)."""
        rec = encode_record(timestamp_us, frame)
        try:
            n = os.write(self._fd, rec)
            if n != len(rec):
                # A short write to a regular file means a full disk; finish the
                # record if the space has come back, else the OSError says why.
                n += os.write(self._fd, rec[n:])
        except OSError as exc:
            raise OSError(f"cannot write to {self.path}: {exc.strerror}") from None
        if n != len(rec):
            raise OSError(f"cannot write to {self.path}: short write ({n} of {len(rec)} bytes), disk full?")
        self.records += 1
        self.bytes += len(rec)
        self._dirty = True

    def flush(self) -> None:
        """``fsync``: the records written so far survive a power loss."""
        os.fsync(self._fd)
        self._dirty = False

    def maybe_flush(self, now_monotonic: float) -> bool:
        """:meth:`flush` if ``flush_interval_s`` has passed since the last one
        (the first call only starts the clock); True when it synced."""
        if self._last_flush_s is None:
            self._last_flush_s = now_monotonic
            return False
        if now_monotonic - self._last_flush_s < self.flush_interval_s:
            return False
        self._last_flush_s = now_monotonic
        if self._dirty:
            self.flush()
            return True
        return False

    def close(self) -> None:
        """``fsync`` and close; safe to call twice."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
