"""MAVLink 2 message signing: verify before trusting, keep the stream table bounded.

A signed frame ends with 13 bytes: link id (1), timestamp (6, little-endian,
units of 10 us since 2015-01-01), signature (6) = the first 48 bits of
``SHA-256(secret_key + header + payload + crc + link_id + timestamp)``, i.e.
of the key and every byte of the frame before the signature.

Order matters. pymavlink 2.4.50 records a stream's timestamp before it checks
the signature, so one forged frame with a far-future timestamp locks the real
sender out. Here a frame is checked first (signature, then timestamp), and
only a frame that passed both advances its stream's timestamp. The table of
streams (system, component, link id) is a bounded LRU, so a flood of made-up
stream ids cannot grow it; the largest timestamp it ever evicted is kept as
a floor that every new stream must pass, so eviction never reopens a replay.
With signing required, unsigned frames and MAVLink 1 frames (which cannot be
signed) are rejected.

Across restarts the table and the floor live in a :class:`StreamStore`
file. ArduPilot saves its signing timestamp every 30 s and so must start
ahead of the saved value to cover what it had not saved. Here the file is
rewritten (one ``pwrite`` of 1 KiB) at every accepted frame, before the
frame is acted on, so a killed process loses nothing: after kill -9 and a
restart every stream resumes where it stopped, and a frame captured before
the kill is a replay. The file reaches the disk (``fsync``) at most every 30
s, ArduPilot's interval; a power cut can lose up to that much, which a
simulator on a desk can afford.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import struct
import time
from collections import OrderedDict
from pathlib import Path

EPOCH_2015 = 1420070400  # 2015-01-01T00:00:00Z, the signing timestamp's origin
SIGNED = 0x01  # MAVLINK_IFLAG_SIGNED
NEW_STREAM_SLACK = 60 * 100_000  # a new stream may start up to 60 s behind our clock (10 us units)


def load_key(path: str | Path) -> bytes:
    """The 32-byte secret key in ``path`` (raw bytes); a clear error otherwise."""
    path = Path(path)
    try:
        key = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the signing key: {exc.strerror}") from None
    if len(key) != 32:
        raise ValueError(f"{path}: a MAVLink signing key is 32 bytes, this file has {len(key)}")
    return key


def signature(key: bytes, signed_part: bytes) -> bytes:
    """The 6-byte signature of ``signed_part`` (the frame up to the signature)."""
    return hashlib.sha256(key + signed_part).digest()[:6]


def now_stamp(wall_s: float | None = None) -> int:
    """Our clock in signing units (10 us since 2015)."""
    return int(((time.time() if wall_s is None else wall_s) - EPOCH_2015) * 100_000)


class StreamStore:
    """The verifier's stream table and eviction floor in a file of fixed
    size: a header (magic, floor) and ``slots`` records (system, component,
    link id, timestamp), least recently used first. See the module doc."""

    MAGIC = b"PPCSIGN1"
    HEADER = struct.Struct("<8sQ")  # magic, floor (10 us units)
    RECORD = struct.Struct("<BBBB4xQ")  # used, system, component, link id, timestamp
    SYNC_EVERY_S = 30.0  # ArduPilot's signing-timestamp save interval

    def __init__(self, path: str | os.PathLike, slots: int = 64):
        self.path = Path(path)
        self.slots = slots
        self.size = self.HEADER.size + slots * self.RECORD.size
        self.fd = None
        self.last_sync = time.monotonic()

    def load(self) -> tuple[OrderedDict[tuple[int, int, int], int], int]:
        """(streams, floor) saved in the file, or empty ones when it does not
        exist yet; ValueError naming the file when it cannot be used."""
        streams: OrderedDict[tuple[int, int, int], int] = OrderedDict()
        try:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
            data = os.pread(self.fd, self.size + 1, 0)
        except OSError as exc:
            raise ValueError(f"{self.path}: cannot open the signing stream file: {exc.strerror}") from None
        if not data:
            return streams, 0
        if len(data) != self.size or data[:8] != self.MAGIC:
            raise ValueError(
                f"{self.path}: not a signing stream file of this version ({len(data)} bytes); delete it to start over"
            )
        _, floor = self.HEADER.unpack_from(data)
        for i in range(self.slots):
            used, system, comp, link, stamp = self.RECORD.unpack_from(data, self.HEADER.size + i * self.RECORD.size)
            if used:
                streams[(system, comp, link)] = stamp
        return streams, floor

    def save(self, streams, floor: int) -> None:
        buf = bytearray(self.size)
        self.HEADER.pack_into(buf, 0, self.MAGIC, floor)
        for i, ((system, comp, link), stamp) in enumerate(list(streams.items())[-self.slots :]):
            self.RECORD.pack_into(buf, self.HEADER.size + i * self.RECORD.size, 1, system, comp, link, stamp)
        os.pwrite(self.fd, bytes(buf), 0)
        now = time.monotonic()
        if now - self.last_sync >= self.SYNC_EVERY_S:
            self.last_sync = now
            os.fsync(self.fd)

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


class Verifier:
    """Checks signed frames for one key; counts rejections by reason.
    ``store``: where the stream table survives a restart (see the module doc)."""

    def __init__(self, key: bytes, require: bool = True, max_streams: int = 64, store: StreamStore | None = None):
        if len(key) != 32:
            raise ValueError(f"signing key: needs 32 bytes, got {len(key)}")
        self.key = key
        self.require = require
        self.max_streams = max_streams
        self.streams: OrderedDict[tuple[int, int, int], int] = OrderedDict()
        self.floor = 0  # the largest timestamp evicted from the table: new streams must pass it
        self.store = store
        if store is not None:
            self.streams, self.floor = store.load()
        self.rejected: dict[str, int] = {}

    def _reject(self, why: str) -> bool:
        self.rejected[why] = self.rejected.get(why, 0) + 1
        return False

    def accept(self, frame: bytes, wall_s: float | None = None) -> bool:
        """True when ``frame`` (one whole MAVLink frame) may be acted on."""
        if not frame:
            return self._reject("empty")
        if frame[0] == 0xFE:
            return self._reject("mavlink1") if self.require else True
        if frame[0] != 0xFD or len(frame) < 12:
            return self._reject("malformed")
        if not frame[2] & SIGNED:
            return self._reject("unsigned") if self.require else True
        if len(frame) < 12 + 13:
            return self._reject("malformed")
        body, sig = frame[:-6], frame[-6:]
        if not hmac.compare_digest(signature(self.key, body), sig):
            return self._reject("bad_signature")
        link_id = frame[-13]
        stamp = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[5], frame[6], link_id)
        last = self.streams.get(stream)
        if last is None:
            if stamp <= self.floor:  # the stream may have been evicted: its old frames stay replays
                return self._reject("replay")
            if stamp < now_stamp(wall_s) - NEW_STREAM_SLACK:
                return self._reject("stale_timestamp")
        elif stamp <= last:
            return self._reject("replay")
        self.streams[stream] = stamp
        self.streams.move_to_end(stream)
        while len(self.streams) > self.max_streams:
            _, evicted = self.streams.popitem(last=False)
            self.floor = max(self.floor, evicted)
        if self.store is not None:
            self.store.save(self.streams, self.floor)
        return True


def enable_signing(mav, key: bytes, link_id: int = 0) -> None:
    """Sign everything ``mav`` (a pymavlink MAVLink object) packs from now on."""
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = max(mav.signing.timestamp, now_stamp())
