"""The lockstep fast codec against pymavlink: byte-identical frames for the
same fields and sequence, the same decoded values, and, for anything damaged
or foreign, exactly pymavlink's verdict and counters (the fast path hands such
datagrams to the full parser)."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from ppc_mav.mavlink import fastcodec
from ppc_mav.mavlink.codec import Codec
from ppc_mav.mavlink.fastcodec import Frame, LockstepCodec

F32 = st.floats(width=32)  # every float32, NaN, +-inf and -0.0 included
F64 = st.floats()  # doubles, rounded to float32 on the wire (or too large for it)
U8, U16, U32, U64 = (st.integers(0, 2**n - 1) for n in (8, 16, 32, 64))
I16, I32 = (st.integers(-(2 ** (n - 1)), 2 ** (n - 1) - 1) for n in (16, 32))
ANY_FLOAT = st.one_of(F32, F64, st.sampled_from([0.0, -0.0, math.nan, -math.nan, math.inf, -math.inf, 1e-45]))
CONTROLS = st.lists(st.one_of(ANY_FLOAT, st.just(0.0)), min_size=16, max_size=16)

MESSAGES = {
    "attitude": (st.tuples(U32, *[ANY_FLOAT] * 6), mavlink.MAVLink.attitude_encode),
    "system_time": (st.tuples(U64, U32), mavlink.MAVLink.system_time_encode),
    "local_position_ned": (st.tuples(U32, *[ANY_FLOAT] * 6), mavlink.MAVLink.local_position_ned_encode),
    "hil_actuator_controls": (st.tuples(U64, CONTROLS, U8, U64), mavlink.MAVLink.hil_actuator_controls_encode),
    "hil_gps": (
        st.tuples(U64, U8, I32, I32, I32, U16, U16, U16, I16, I16, I16, U16, U8, U8, U16),
        mavlink.MAVLink.hil_gps_encode,
    ),
    "hil_sensor": (st.tuples(U64, *[ANY_FLOAT] * 13, U32, U8), mavlink.MAVLink.hil_sensor_encode),
}
SETTINGS = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def message_strategy():
    return st.sampled_from(sorted(MESSAGES)).flatmap(lambda k: st.tuples(st.just(k), MESSAGES[k][0]))


def pair(sysid=1, compid=1, seq=0):
    """A pymavlink codec and a fast codec (around its own Codec) with the same identity and sequence."""
    ref, fast = Codec(sysid, compid), LockstepCodec(Codec(sysid, compid))
    ref.mav.seq = fast.codec.mav.seq = seq
    return ref, fast


def outcomes(*calls):
    """What each call returns, or its exception's type."""
    out = []
    for f in calls:
        try:
            out.append(f())
        except Exception as exc:  # noqa: BLE001 - the point is that both fail alike
            out.append(type(exc))
    return out


def encode_both(ref, fast, kind, args):
    """(pymavlink bytes or its exception type, fast bytes or its exception type)."""
    return outcomes(
        lambda: ref.encode(MESSAGES[kind][1](ref.mav, *args)), lambda: getattr(fast, f"encode_{kind}")(*args)
    )


def concatenated(both, ref, fast, messages) -> bytearray:
    """The fast codec's frames of ``messages`` (those it encodes) in one datagram; ``both``: encode_both or the like."""
    datagram = bytearray()
    for kind, args in messages:
        _, got = both(ref, fast, kind, args)
        if isinstance(got, bytes):
            datagram += got
    return datagram


def bits(v):
    """A value with NaN made comparable: floats by their bit pattern."""
    if isinstance(v, float):
        return struct.pack("<d", v)
    if isinstance(v, (list, tuple)):
        return tuple(bits(x) for x in v)
    return v


def as_frames(msgs):
    return [bits(fastcodec.frame_of(m)) for m in msgs if m.get_msgId() in fastcodec.SPECS]


def assert_same_verdict(data):
    """The fast codec's view of a datagram is the full parser's, counters included."""
    ref = Codec(1, 1)
    fast = LockstepCodec(Codec(1, 1))
    expected = ref.parse_datagram(data)
    frames, others = fast.parse_datagram(data)
    assert [bits(f) for f in frames] == as_frames(expected)
    assert [m.get_type() for m in others] == [m.get_type() for m in expected if m.get_msgId() not in fastcodec.SPECS]
    assert fast.rejected == ref.rejected
    if ref.rejected:  # anything pymavlink rejects never took the fast path
        assert fast.decode_fast(data) is None
    return frames, others


def test_specs_come_from_the_dialect():
    for cls in (
        mavlink.MAVLink_attitude_message,
        mavlink.MAVLink_system_time_message,
        mavlink.MAVLink_local_position_ned_message,
        mavlink.MAVLink_hil_actuator_controls_message,
        mavlink.MAVLink_hil_gps_message,
        mavlink.MAVLink_hil_sensor_message,
    ):
        spec = fastcodec.SPECS[cls.id]
        assert spec.crc_extra == bytes([cls.crc_extra])
        assert spec.struct.format == cls.unpacker.format


@SETTINGS
@given(st.lists(message_strategy(), min_size=1, max_size=6), U8, U8, U8)
def test_encoding_is_byte_identical_to_pymavlink(messages, sysid, compid, seq):
    ref, fast = pair(sysid, compid, seq)
    for kind, args in messages:
        expected, got = encode_both(ref, fast, kind, args)
        assert got == expected, (kind, args)
        assert fast.codec.mav.seq == ref.mav.seq  # a failed encode uses no sequence number either


@SETTINGS
@given(st.lists(message_strategy(), min_size=1, max_size=4), U8)
def test_decoding_gives_pymavlinks_values(messages, seq):
    ref, fast = pair(7, 3, seq)
    datagram = b""
    for kind, args in messages:
        expected, got = encode_both(ref, fast, kind, args)
        if isinstance(got, bytes):
            datagram += got
    frames = fast.decode_fast(datagram)
    assert frames is not None
    assert [bits(f) for f in frames] == as_frames(Codec(1, 1).parse_datagram(datagram))
    assert all(f.src_system == 7 and f.src_component == 3 for f in frames)


def test_trailing_zeros_are_dropped_and_restored():
    ref, fast = pair()
    zero = fast.encode_hil_actuator_controls(0, [0.0] * 16, 0, 0)
    assert zero == ref.encode(ref.mav.hil_actuator_controls_encode(0, [0.0] * 16, 0, 0))
    assert zero[1] == 1  # one payload byte kept, as pymavlink
    (frame,), _ = fast.parse_datagram(zero)
    assert frame == Frame(fastcodec.HIL_ACTUATOR_CONTROLS, 1, 1, (0, (0.0,) * 16, 0, 0))
    controls = [0.5] + [0.0] * 15
    short = fast.encode_hil_actuator_controls(9, controls, 0, 0)
    assert short[1] == 8 + 8 + 4  # time_usec, flags, controls[0]; the zeros after it are gone
    (frame,), _ = fast.parse_datagram(short)
    assert frame.fields == (9, tuple(controls), 0, 0)


def frame_bytes(msg_id: int, payload: bytes, *, incompat=0, compat=0, seq=0, crc_extra=None, signature=b""):
    """A v2 frame around any payload with a correct CRC (unless crc_extra is wrong on purpose)."""
    extra = mavlink.mavlink_map[msg_id].crc_extra if crc_extra is None else crc_extra
    header = bytes([0xFD, len(payload), incompat, compat, seq, 1, 1, msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16])
    crc = mavlink.x25crc(header[1:] + payload)
    crc.accumulate(bytes([extra]))
    return header + payload + struct.pack("<H", crc.crc) + signature


def test_longer_payload_than_the_message_is_read_as_pymavlink_reads_it():
    payload = struct.pack("<QI", 123, 456) + b"\x01\x02\x03"  # extension bytes the dialect does not know
    frames, _ = assert_same_verdict(frame_bytes(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, payload))
    assert frames[0].fields == (123, 456)


@pytest.mark.parametrize(
    "case",
    [
        "bad_crc",
        "signed",
        "incompat_2",
        "compat_1",
        "v1",
        "garbage_before",
        "garbage_between",
        "truncated",
        "statustext",
        "unknown_id",
        "empty",
        "length",
    ],
)
def test_damaged_or_foreign_datagrams_get_pymavlinks_verdict(case):
    ref, fast = pair()
    att = fast.encode_attitude(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    tim = fast.encode_system_time(5000, 5)
    payload = att[10:-2]
    data = {
        "bad_crc": att[:-1] + bytes([att[-1] ^ 1]) + tim,
        "signed": frame_bytes(30, payload, incompat=1, signature=bytes(13)) + tim,
        "incompat_2": frame_bytes(30, payload, incompat=2) + tim,
        "compat_1": frame_bytes(30, payload, compat=1) + tim,
        "v1": ref.mav.attitude_encode(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(ref.mav, force_mavlink1=True) + tim,
        "garbage_before": b"\x00\x17junk" + att + tim,
        "garbage_between": att + b"\x55" + tim,
        "truncated": att + tim[:-3],
        "statustext": att + ref.encode(ref.mav.statustext_encode(4, b"hello")) + tim,
        "unknown_id": frame_bytes(30, payload)[:7] + bytes([0xEE, 0xEE, 0x00]) + att[10:] + tim,
        "empty": b"",
        "length": att[:1] + bytes([att[1] - 1]) + att[2:] + tim,
    }[case]
    frames, others = assert_same_verdict(data)
    if case == "compat_1":  # pymavlink ignores compat flags, and so does the fast path
        assert LockstepCodec(Codec(1, 1)).decode_fast(data) is not None
    if case == "signed":  # accepted by pymavlink without a key, but never on the fast path
        assert len(frames) == 2 and LockstepCodec(Codec(1, 1)).decode_fast(data) is None


def damage(data, datagram: bytearray) -> None:
    """One to three flips, cuts, insertions or drops, drawn by hypothesis, in place."""
    for _ in range(data.draw(st.integers(1, 3))):
        op = data.draw(st.sampled_from(["flip", "cut", "insert", "drop"]))
        i = data.draw(st.integers(0, len(datagram) - 1)) if datagram else 0
        if op == "flip" and datagram:
            datagram[i] ^= data.draw(st.integers(1, 255))
        elif op == "cut":
            del datagram[i:]
        elif op == "insert":
            datagram[i:i] = data.draw(st.binary(min_size=1, max_size=4))
        elif op == "drop" and datagram:
            del datagram[i]


@SETTINGS
@given(st.lists(message_strategy(), min_size=1, max_size=3), st.data())
def test_mutated_datagrams_get_pymavlinks_verdict(messages, data):
    ref, fast = pair()
    datagram = concatenated(encode_both, ref, fast, messages)
    if not datagram:
        return
    damage(data, datagram)
    assert_same_verdict(bytes(datagram))


def test_a_truncated_datagram_cannot_swallow_the_next_one():
    _, fast = pair()
    good = fast.encode_attitude(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.1) + fast.encode_system_time(1000, 1)
    assert fast.parse_datagram(good[:15]) == ([], [])
    assert fast.rejected["truncated"] == 1
    frames, _ = fast.parse_datagram(good)
    assert [f.msgid for f in frames] == [fastcodec.ATTITUDE, fastcodec.SYSTEM_TIME]


def test_sequence_is_shared_with_the_wrapped_codec():
    ref, fast = pair(seq=254)
    stream = [
        fast.encode_system_time(1, 1),
        fast.codec.encode(fast.codec.mav.heartbeat_encode(2, 12, 0, 0, 0)),
        fast.encode_system_time(2, 2),
    ]
    expected = [
        ref.encode(ref.mav.system_time_encode(1, 1)),
        ref.encode(ref.mav.heartbeat_encode(2, 12, 0, 0, 0)),
        ref.encode(ref.mav.system_time_encode(2, 2)),
    ]
    assert stream == expected
    assert [f[4] for f in stream] == [254, 255, 0]


def test_hil_actuator_controls_needs_sixteen_controls():
    _, fast = pair()
    with pytest.raises(ValueError, match="HIL_ACTUATOR_CONTROLS.controls: needs 16 values, got 3"):
        fast.encode_hil_actuator_controls(0, [0.0] * 3, 0, 0)


def test_a_verifying_codec_never_takes_the_fast_path():
    from ppc_mav.mavlink.signing import Verifier

    key = bytes(range(32))
    fast = LockstepCodec(Codec(1, 1, verifier=Verifier(key, require=True)))
    unsigned = LockstepCodec(Codec(1, 1)).encode_attitude(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    assert fast.parse_datagram(unsigned) == ([], [])
    assert fast.rejected["signing"] == 1 and fast.fast_frames == 0


def test_a_signing_codec_signs_the_fast_frames_too():
    key = bytes(range(32))
    fast = LockstepCodec(Codec(1, 1, sign_key=key))
    frame = fast.encode_system_time(1, 1)
    assert frame[2] & 0x01 and len(frame) == 10 + frame[1] + 2 + 13
    from ppc_mav.mavlink.signing import Verifier

    assert Verifier(key, require=True).accept(frame)


@SETTINGS
@given(message_strategy())
def test_as_carried_is_what_the_peer_decodes(message):
    """fastcodec.as_carried: the fields a peer decodes from the frame, without framing it."""
    kind, args = message
    ref = Codec(1, 1)
    try:
        data = ref.encode(MESSAGES[kind][1](ref.mav, *args))
    except Exception as exc:  # noqa: BLE001 - a value the wire cannot carry fails alike
        with pytest.raises(type(exc)):
            fastcodec.as_carried(getattr(mavlink, f"MAVLINK_MSG_ID_{kind.upper()}"), *args)
        return
    [expected] = as_frames(Codec(1, 1).parse_datagram(data))
    got = fastcodec.as_carried(getattr(mavlink, f"MAVLINK_MSG_ID_{kind.upper()}"), *args)
    assert bits(got) == expected[3]  # (msgid, system, component, fields)


# ---------------------------------------------------------------- the carried kinds (the SITL's ground truth)
QUATERNION = st.lists(ANY_FLOAT, min_size=4, max_size=4)
DATA = st.lists(ANY_FLOAT, min_size=58, max_size=58)
CARRIED_MESSAGES = {
    "hil_state_quaternion": (
        st.tuples(U64, QUATERNION, *[ANY_FLOAT] * 3, I32, I32, I32, I16, I16, I16, U16, U16, I16, I16, I16),
        mavlink.MAVLink.hil_state_quaternion_encode,
    ),
    "debug_float_array": (
        st.tuples(U64, st.binary(max_size=10), U16, DATA),
        mavlink.MAVLink.debug_float_array_encode,
    ),
}


def carried_strategy():
    return st.sampled_from(sorted(CARRIED_MESSAGES)).flatmap(lambda k: st.tuples(st.just(k), CARRIED_MESSAGES[k][0]))


def encode_carried_both(ref, fast, kind, args):
    msgid = getattr(mavlink, f"MAVLINK_MSG_ID_{kind.upper()}")
    return outcomes(
        lambda: ref.encode(CARRIED_MESSAGES[kind][1](ref.mav, *args)), lambda: fast.encode_carried(msgid, *args)
    )


def test_carried_specs_come_from_the_dialect():
    for cls in (mavlink.MAVLink_hil_state_quaternion_message, mavlink.MAVLink_debug_float_array_message):
        spec = fastcodec.CARRIED[cls.id]
        assert spec.crc_extra == bytes([cls.crc_extra]) and spec.struct.format == cls.unpacker.format
        assert not spec.decoded and cls.id not in fastcodec.SPECS


@SETTINGS
@given(st.lists(carried_strategy(), min_size=1, max_size=4), U8, U8, U8)
def test_carried_kinds_encode_byte_identical_to_pymavlink(messages, sysid, compid, seq):
    ref, fast = pair(sysid, compid, seq)
    for kind, args in messages:
        expected, got = encode_carried_both(ref, fast, kind, args)
        assert got == expected, (kind, args)
        assert fast.codec.mav.seq == ref.mav.seq


def carried_verdict(data):
    """parse_datagram with CARRIED: a datagram pymavlink takes whole, with nothing rejected, comes back
    as its frames (fields None); any other gets exactly the verdict it gets without CARRIED."""
    ref = Codec(1, 1)
    expected = ref.parse_datagram(data)
    fast = LockstepCodec(Codec(1, 1))
    frames, others = fast.parse_datagram(data, fastcodec.CARRIED)
    assert fast.rejected == ref.rejected
    if frames and frames[0].fields is None:
        assert not ref.rejected and not others
        assert [(f.msgid, f.src_system, f.src_component) for f in frames] == [
            (m.get_msgId(), m.get_srcSystem(), m.get_srcComponent()) for m in expected
        ]
        assert all(f.msgid in fastcodec.CARRIED and f.fields is None for f in frames)
    else:
        plain = LockstepCodec(Codec(1, 1))
        assert [bits(f) for f in frames] == [bits(f) for f in plain.parse_datagram(data)[0]]
        assert [m.get_type() for m in others] == [m.get_type() for m in plain.parse_datagram(data)[1]]
    return frames, others


@SETTINGS
@given(st.lists(carried_strategy(), min_size=1, max_size=3), st.data())
def test_carried_datagrams_whole_or_damaged_get_pymavlinks_verdict(messages, data):
    ref, fast = pair(compid=200)
    datagram = concatenated(encode_carried_both, ref, fast, messages)
    if not datagram:
        return
    frames, _ = carried_verdict(bytes(datagram))
    assert frames and all(f.fields is None and f.src_component == 200 for f in frames)
    damage(data, datagram)
    carried_verdict(bytes(datagram))


def test_a_datagram_mixing_carried_and_lockstep_frames_is_decoded_in_full():
    _, fast = pair()
    truth = fast.encode_carried(mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY, 1, b"TRUTH", 1, [0.5] * 58)
    state = fast.encode_system_time(1000, 1)
    for data in (truth + state, state + truth):
        frames, others = carried_verdict(data)
        assert [f.msgid for f in frames] == [fastcodec.SYSTEM_TIME] and [m.get_type() for m in others] == [
            "DEBUG_FLOAT_ARRAY"
        ]
    frames, others = LockstepCodec(Codec(1, 1)).parse_datagram(truth)  # without CARRIED: pymavlink's message
    assert frames == [] and [m.get_type() for m in others] == ["DEBUG_FLOAT_ARRAY"]


# ---------------------------------------------------------------- any message object (the ground links' telemetry)
_INT_RANGES = {
    "int8_t": (-128, 127),
    "uint8_t": (0, 255),
    "int16_t": (-32768, 32767),
    "uint16_t": (0, 65535),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}


def example_message(cls, rng, zeros=False):
    """A message of class ``cls`` with values of its fields' types (all zero with ``zeros``)."""

    def value(ftype):
        if ftype in ("float", "double"):
            return 0.0 if zeros else float(rng.choice([rng.normal(), math.nan, -0.0, 1e30]))
        lo, hi = _INT_RANGES[ftype]
        return 0 if zeros else int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if lo == 0 else np.int64))

    args = []
    for ftype, n in zip(cls.fieldtypes, _array_lengths_by_name(cls)):
        if ftype == "char":
            args.append(b"" if zeros else bytes(rng.integers(32, 127, size=int(rng.integers(0, n + 1))).tolist()))
        elif n:
            args.append([value(ftype) for _ in range(n)])
        else:
            args.append(value(ftype))
    return cls(*args)


def _array_lengths_by_name(cls):
    return [cls.array_lengths[cls.ordered_fieldnames.index(name)] for name in cls.fieldnames]


@pytest.mark.parametrize("zeros", [False, True])
def test_any_message_encodes_byte_identical_to_pymavlink(zeros):
    rng = np.random.default_rng(3)
    ref, fast = pair(sysid=9, compid=1, seq=250)
    for cls in mavlink.mavlink_map.values():
        for _ in range(1 if zeros else 3):
            msg = example_message(cls, rng, zeros)
            assert fast.encode_message(msg) == ref.encode(msg), cls.msgname
            assert fast.codec.mav.seq == ref.mav.seq


def test_a_signing_codec_encodes_messages_through_pymavlink():
    key = bytes(range(32))
    fast = LockstepCodec(Codec(1, 1, sign_key=key))
    frame = fast.encode_message(mavlink.MAVLink_statustext_message(4, b"hello", 0, 0))
    from ppc_mav.mavlink.signing import Verifier

    assert frame[2] & 0x01 and Verifier(key, require=True).accept(frame)


def test_by_system_cuts_a_datagram_where_the_sender_changes():
    a, b = LockstepCodec(Codec(7, 1)), LockstepCodec(Codec(9, 1, sign_key=bytes(range(32))))
    a1 = a.encode_attitude(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0) + a.encode_system_time(1, 1)
    b1 = b.encode_system_time(2, 2)  # signed: 13 bytes more than its length says
    a2 = a.encode_system_time(3, 3)
    assert fastcodec.by_system(a1 + b1 + a2) == [(7, a1), (9, b1), (7, a2)]
    whole = a1 + a2
    (run,) = fastcodec.by_system(whole)
    assert run == (7, whole) and run[1] is whole  # one sender: the datagram itself, not a copy
    for frames in (fastcodec.by_system(a1 + b1), fastcodec.by_system(b1 + a1)):
        assert b"".join(f for _, f in frames) in (a1 + b1, b1 + a1)


@pytest.mark.parametrize("cut", [b"", b"\xfd", b"garbage", "truncated", "v1"])
def test_by_system_gives_none_for_what_is_not_whole_v2_frames(cut):
    frames = LockstepCodec(Codec(7, 1)).encode_system_time(1, 1)
    if cut == "truncated":
        data = frames + frames[:-1]
    elif cut == "v1":  # a frame behind the MAVLink 1 marker
        data = frames + bytes([mavlink.PROTOCOL_MARKER_V1]) + frames[1:]
    else:
        data = frames + cut if cut else cut
    assert fastcodec.by_system(data) is None
