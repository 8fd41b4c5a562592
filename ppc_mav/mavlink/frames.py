"""Finding whole MAVLink frames in bytes, without decoding them.

Used by the recorder (every frame that arrives is logged) and by the
signature check (which must see a frame's raw bytes before pymavlink does).
"""

from __future__ import annotations

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEADER_LEN_V1 = 6  # magic, len, seq, sysid, compid, msgid
HEADER_LEN_V2 = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
CRC_LEN = 2
SIGNATURE_LEN = 13  # link id (1), timestamp (6), signature (6)
IFLAG_SIGNED = 0x01
MAX_FRAME_LEN = HEADER_LEN_V2 + 255 + CRC_LEN + SIGNATURE_LEN  # 280


def frame_length(buf: bytes, offset: int = 0) -> int | None:
    """Length in bytes of the whole MAVLink frame that starts at ``buf[offset]``.

    v1 (0xFE): 6 + payload length + 2; v2 (0xFD): 10 + payload length + 2, plus
    13 when ``incompat_flags & 1`` (signed). None when ``buf[offset]`` is not a
    frame start (another byte, or v2 with an unknown incompatibility flag) or
    when ``buf`` ends before the frame does: a non-None answer means the whole
    frame is present. The CRC is not checked.
    """
    end = len(buf)
    if offset < 0 or offset + 2 > end:
        return None
    magic = buf[offset]
    payload_len = buf[offset + 1]
    if magic == MAGIC_V1:
        n = HEADER_LEN_V1 + payload_len + CRC_LEN
    elif magic == MAGIC_V2:
        if offset + 3 > end:
            return None
        flags = buf[offset + 2]
        if flags & ~IFLAG_SIGNED:
            return None
        n = HEADER_LEN_V2 + payload_len + CRC_LEN + (SIGNATURE_LEN if flags & IFLAG_SIGNED else 0)
    else:
        return None
    return n if offset + n <= end else None


def split_frames(datagram: bytes, on_incompat=None) -> list[bytes]:
    """The whole frames in one UDP datagram, in order.

    A datagram may carry several frames back to back (the autopilot packs up to
    1400 bytes, as PX4 does). Bytes that do not start a whole frame are skipped
    one at a time, so garbage before or between frames costs only itself, and a
    truncated last frame is dropped. CRCs are not checked (see the module
    docstring): a stray 0xFE/0xFD in garbage can be taken for a frame start,
    which at worst logs a frame pymavlink will later report as bad data.

    With ``on_incompat`` (called once per such frame), a MAVLink 2 frame
    with an incompatibility flag other than signing is skipped whole by its
    declared length, as pymavlink skips it, instead of being returned.
    """
    frames = []
    i, end = 0, len(datagram)
    while i < end:
        if on_incompat is not None and datagram[i] == MAGIC_V2 and i + 3 <= end and datagram[i + 2] & ~IFLAG_SIGNED:
            on_incompat()
            signed = SIGNATURE_LEN if datagram[i + 2] & IFLAG_SIGNED else 0
            i += HEADER_LEN_V2 + datagram[i + 1] + CRC_LEN + signed
            continue
        n = frame_length(datagram, i)
        if n is None:
            i += 1
            continue
        frames.append(bytes(datagram[i : i + n]))
        i += n
    return frames
