"""Sans-I/O MAVLink 2 codec: bytes in, messages out, and back.

pymavlink's parser is a stream parser: a truncated frame leaves bytes in its
buffer that then swallow the start of the next, good frame. Over UDP every
datagram carries whole frames, so :meth:`Codec.parse_datagram` resets the
parser at each datagram boundary: garbage can cost at most its own datagram.
Frames that fail are counted by kind in :attr:`Codec.rejected` and dropped,
never raised: ``bad_crc``, ``unknown_msgid`` (a message id the dialect does
not define: nothing can act on it), ``incompat_flags`` (a MAVLink 2 frame with
an incompatibility flag other than 0x01, signed: the spec says a receiver that
does not know a flag must drop the frame), ``truncated``, ``bad_data`` and,
with a verifier, ``signing``.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from .frames import split_frames
from .signing import enable_signing, now_stamp

MAVLink = mavlink.MAVLink
HEADER_LEN_V1 = mavlink.HEADER_LEN_V1
_BAD_DATA = mavlink.MAVLink_bad_data
_UNKNOWN = mavlink.MAVLink_unknown


class _NullFile:
    """pymavlink wants a file to write to; encoding returns bytes instead."""

    def write(self, data):  # pragma: no cover - never called by encode()
        pass


@dataclass
class Codec:
    """Encoder and per-datagram decoder for one MAVLink identity.

    With ``verifier`` (a :class:`~ppc_mav.mavlink.signing.Verifier`) every
    frame's signature is checked on its raw bytes before pymavlink decodes it;
    with ``sign_key`` every frame sent is signed.
    """

    system_id: int
    component_id: int
    rejected: Counter = field(default_factory=Counter)
    verifier: object = None
    sign_key: bytes | None = None

    def __post_init__(self):
        self._tx = MAVLink(_NullFile(), srcSystem=self.system_id, srcComponent=self.component_id)
        self._rx = MAVLink(_NullFile())
        self._rx.robust_parsing = True
        if self.sign_key is not None:
            enable_signing(self._tx, self.sign_key)

    @property
    def mav(self) -> MAVLink:
        """The pymavlink object whose ``*_encode`` methods build messages."""
        return self._tx

    def encode(self, msg) -> bytes:
        """One frame for ``msg`` (a pymavlink message), MAVLink 2, next sequence.

        Signed, its timestamp is the wall clock's (or one past the last one,
        if that is later): pymavlink only adds one per frame, so a long-lived
        signer falls behind, and pymavlink on the other end rejects a new
        stream more than a minute behind its own clock."""
        if self.sign_key is not None:
            signing = self._tx.signing
            signing.timestamp = max(signing.timestamp, now_stamp())
        frame = msg.pack(self._tx)
        self._tx.seq = (self._tx.seq + 1) % 256
        return bytes(frame)

    def parse_datagram(self, data: bytes) -> list:
        """All good messages in one datagram; the rest is counted in ``rejected``."""
        if self.verifier is not None:
            kept = []
            for frame in self._split(data):
                if self.verifier.accept(frame):
                    kept.append(frame)
                else:
                    self.rejected["signing"] += 1
            data = b"".join(kept)
            if not data:
                return []
        rx = self._rx
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = HEADER_LEN_V1 + 2
        rx.have_prefix_error = False
        try:
            msgs = rx.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises a few kinds on hostile input
            self.rejected[f"parse:{type(exc).__name__}"] += 1
            return []
        good = []
        for m in msgs:
            kind = type(m)
            if kind is _BAD_DATA:
                self.rejected[_bad_reason(m)] += 1
            elif kind is _UNKNOWN:
                self.rejected["unknown_msgid"] += 1
            else:
                good.append(m)
        leftover = len(rx.buf) - rx.buf_index
        if leftover > 0:
            self.rejected["truncated"] += 1
        return good

    def _split(self, data: bytes) -> list[bytes]:
        """The whole frames of ``data``, for the signature check; a MAVLink 2
        frame with an unknown incompatibility flag is counted and skipped
        (:func:`~ppc_mav.mavlink.frames.split_frames`)."""
        return split_frames(data, on_incompat=self._count_incompat)

    def _count_incompat(self) -> None:
        self.rejected["incompat_flags"] += 1


def _bad_reason(msg) -> str:
    reason = str(getattr(msg, "reason", "bad data")).lower()
    if "crc" in reason:
        return "bad_crc"
    if "incompat" in reason:
        return "incompat_flags"
    if "unknown" in reason:
        return "unknown_msgid"
    if "signature" in reason:
        return "bad_signature"
    return "bad_data"
