"""The ground-link codec on crafted bytes: frames it must drop and count
(unknown incompatibility flags, unknown message ids), each costing only
itself, with and without a signature check in front."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc

from ppc_mav.mavlink.codec import Codec
from ppc_mav.mavlink.signing import Verifier, enable_signing, signature

KEY = bytes(range(32))
UNKNOWN_ID = 54321  # not a message of the common dialect


def reframe(frame: bytes, *, incompat: int | None = None, msgid: int | None = None) -> bytes:
    """An unsigned MAVLink 2 ``frame`` with its incompatibility flags or
    message id replaced and a CRC that is valid for the result (CRC extra of
    the new id; 0 for an id the dialect does not know, as pymavlink cannot
    check it anyway)."""
    head = bytearray(frame[:-2])
    if incompat is not None:
        head[2] = incompat
    if msgid is not None:
        head[7:10] = msgid.to_bytes(3, "little")
    mid = int.from_bytes(head[7:10], "little")
    extra = mavlink.mavlink_map[mid].crc_extra if mid in mavlink.mavlink_map else 0
    crc = x25crc(bytes(head[1:]))
    crc.accumulate(bytes([extra]))
    return bytes(head) + crc.crc.to_bytes(2, "little")


def arm_frame(mav) -> bytes:
    return bytes(mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav))


def test_reframe_keeps_a_valid_crc():
    mav = mavlink.MAVLink(None, 255, 190)
    frame = arm_frame(mav)
    assert reframe(frame) == frame
    same_id = Codec(1, 1).parse_datagram(reframe(frame, incompat=0))
    assert [m.get_type() for m in same_id] == ["COMMAND_LONG"]


@pytest.mark.parametrize("flags", [0x02, 0x04, 0x80, 0xFE])
def test_an_unknown_incompatibility_flag_drops_the_frame_and_only_that_frame(flags):
    mav = mavlink.MAVLink(None, 255, 190)
    bad = reframe(arm_frame(mav), incompat=flags)
    good = bytes(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav))
    codec = Codec(1, 1)
    msgs = codec.parse_datagram(good + bad + good)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "HEARTBEAT"]
    assert dict(codec.rejected) == {"incompat_flags": 1}


def test_an_unknown_message_id_is_dropped_and_counted():
    mav = mavlink.MAVLink(None, 255, 190)
    unknown = reframe(arm_frame(mav), msgid=UNKNOWN_ID)
    good = arm_frame(mav)
    codec = Codec(1, 1)
    msgs = codec.parse_datagram(unknown + good + unknown)
    assert [m.get_type() for m in msgs] == ["COMMAND_LONG"]
    assert dict(codec.rejected) == {"unknown_msgid": 2}


def test_with_signing_required_both_are_dropped_and_counted_too():
    mav = mavlink.MAVLink(None, 255, 190)
    enable_signing(mav, KEY)
    # a signed frame with a second incompatibility bit: skipped by its declared
    # length (signature included), so the next frame is still found
    odd = bytearray(arm_frame(mav))
    odd[2] |= 0x02
    # an unknown id in a validly signed frame passes the signature check and
    # is dropped by the decoder
    frame = arm_frame(mav)
    body = bytearray(frame[:-13])
    body[7:10] = UNKNOWN_ID.to_bytes(3, "little")
    crc = x25crc(bytes(body[1:-2]))
    crc.accumulate(b"\x00")
    body[-2:] = crc.crc.to_bytes(2, "little")
    unknown = bytes(body) + frame[-13:-6]  # its own link id and timestamp
    unknown += signature(KEY, unknown)
    signed = arm_frame(mav)  # a later timestamp than both
    codec = Codec(1, 1, verifier=Verifier(KEY))
    msgs = codec.parse_datagram(bytes(odd) + unknown + signed)
    assert [m.get_type() for m in msgs] == ["COMMAND_LONG"]
    assert bytes(msgs[0].get_msgbuf()) == signed
    assert dict(codec.rejected) == {"incompat_flags": 1, "unknown_msgid": 1}
