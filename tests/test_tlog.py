"""The .tlog format (ppc_mav/gcs/tlog.py), with bytes: real frames built by
pymavlink, every way a datagram or a log can be cut, and pymavlink's own
reader and mavlogdump.py reading what TlogWriter wrote."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from ppc_mav.gcs import tlog

T0_US = 1_700_000_000_123_456


def _mav(signed: bool = False) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, 1, 1)
    if signed:
        mav.signing.secret_key = bytes(range(32))
        mav.signing.link_id = 7
        mav.signing.timestamp = 123_456_789
        mav.signing.sign_outgoing = True
    return mav


def heartbeat(mav):
    return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0)


def attitude(mav, i=0):
    return mav.attitude_encode(i, 0.1, -0.2, 0.3 + i, 0.0, 0.0, 0.0)


def statustext(mav):
    return mav.statustext_encode(mavlink.MAV_SEVERITY_INFO, b"hello tlog")


def v2(msg_fn, *a, signed=False) -> bytes:
    mav = _mav(signed)
    return bytes(msg_fn(mav, *a).pack(mav))


def v1(msg_fn, *a) -> bytes:
    mav = _mav()
    return bytes(msg_fn(mav, *a).pack(mav, force_mavlink1=True))


FRAMES = {
    "v1 heartbeat": v1(heartbeat),
    "v2 heartbeat": v2(heartbeat),
    "v2 attitude": v2(attitude),
    "v2 statustext": v2(statustext),
    "v2 signed attitude": v2(attitude, signed=True),
    "v1 attitude": v1(attitude),
}


@pytest.mark.parametrize("name", FRAMES)
def test_frame_length_is_the_whole_frame(name):
    frame = FRAMES[name]
    magic, payload_len = frame[0], frame[1]
    if magic == 0xFE:
        expected = 6 + payload_len + 2
    else:
        expected = 10 + payload_len + 2 + (13 if frame[2] & 1 else 0)
    assert len(frame) == expected
    assert tlog.frame_length(frame, 0) == expected
    assert tlog.frame_length(b"xyz" + frame, 3) == expected
    # every strict prefix: not enough bytes
    for cut in range(len(frame)):
        assert tlog.frame_length(frame[:cut], 0) is None, cut


def test_signed_frames_carry_thirteen_more_bytes():
    plain, signed = v2(attitude), v2(attitude, signed=True)
    assert signed[2] & tlog.IFLAG_SIGNED and not plain[2] & tlog.IFLAG_SIGNED
    assert len(signed) == len(plain) + 13
    # the flag alone decides: set it by hand on the plain frame's header
    forged = bytes([plain[0], plain[1], plain[2] | 1]) + plain[3:] + bytes(13)
    assert tlog.frame_length(forged, 0) == len(plain) + 13


@pytest.mark.parametrize(
    "buf, offset",
    [
        (b"", 0),
        (b"\x00" * 20, 0),
        (b"\xfe", 0),
        (b"\xfd\x09", 0),
        (b"abc", 5),
        (b"abc", -1),
        (bytes([0xFD, 0, 0x02]) + bytes(20), 0),  # unknown incompat flag: layout unknown
    ],
)
def test_frame_length_none(buf, offset):
    assert tlog.frame_length(buf, offset) is None


def test_frame_ids():
    assert tlog.frame_ids(v2(attitude)) == (1, 1, mavlink.MAVLINK_MSG_ID_ATTITUDE)
    assert tlog.frame_ids(v1(heartbeat)) == (1, 1, 0)
    mav = mavlink.MAVLink(None, 42, 200)
    frame = mav.debug_float_array_encode(0, b"TRUTH", 0, [0.0] * 58).pack(mav)
    assert tlog.frame_ids(frame) == (42, 200, mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY)  # 350: a 3-byte id


# -- split_frames ----------------------------------------------------------------------------

A, B, C = v2(heartbeat), v2(attitude), v2(attitude, signed=True)
OLD = v1(attitude)
SPLIT_CASES = {
    "one frame": (A, [A]),
    "three frames": (A + B + C, [A, B, C]),
    "v1 and v2 mixed": (OLD + A + OLD, [OLD, A, OLD]),
    "garbage before": (b"\x00\x01junk" + A + B, [A, B]),
    "garbage between": (A + b"\x55\xaa\x00" + B + b"\x13" + C, [A, B, C]),
    "truncated last frame": (A + B + C[:-1], [A, B]),
    "truncated first and only": (A[:5], []),
    # a stray magic byte claiming more bytes than are left does not hide the frames after it
    "stray magic byte": (b"\xfd\xff" + A + B, [A, B]),
    "only garbage": (b"hello world" * 3, []),
    "empty": (b"", []),
}


@pytest.mark.parametrize("name", SPLIT_CASES)
def test_split_frames(name):
    datagram, expected = SPLIT_CASES[name]
    assert tlog.split_frames(datagram) == expected


def test_split_frames_does_not_check_crcs():
    bad = bytearray(B)
    bad[-1] ^= 0xFF  # wrong CRC: still logged, the reader judges it
    assert tlog.split_frames(A + bytes(bad)) == [A, bytes(bad)]


# -- records and scan ------------------------------------------------------------------------


def test_record_round_trip():
    for i, frame in enumerate(FRAMES.values()):
        rec = tlog.encode_record(T0_US + i, frame)
        assert rec[:8] == struct.pack(">Q", T0_US + i)
        assert rec[8:] == frame
        assert tlog.scan(rec) == ([(T0_US + i, frame)], len(rec))


def test_scan_of_many_records():
    records = [(T0_US + 1000 * i, f) for i, f in enumerate(list(FRAMES.values()) * 3)]
    data = b"".join(tlog.encode_record(t, f) for t, f in records)
    assert tlog.scan(data) == (records, len(data))
    assert tlog.scan(b"") == ([], 0)


@pytest.mark.parametrize("last", list(FRAMES), ids=lambda n: n.replace(" ", "-"))
def test_scan_of_every_torn_prefix_returns_the_whole_records(last):
    before = [(T0_US, A), (T0_US + 10, OLD), (T0_US + 20, C)]
    head = b"".join(tlog.encode_record(t, f) for t, f in before)
    tail = tlog.encode_record(T0_US + 30, FRAMES[last])
    for cut in range(len(tail)):
        records, good = tlog.scan(head + tail[:cut])
        assert records == before and good == len(head), cut
    assert tlog.scan(head + tail) == (before + [(T0_US + 30, FRAMES[last])], len(head) + len(tail))


def test_stamp_keeps_mavproxys_link_number_in_the_low_bits():
    t = tlog.stamp_us(1_700_000_000.000_007)
    assert t & 3 == 0 and abs(t - 1_700_000_000_000_007) < 4
    assert tlog.stamp_us(1_700_000_000.0, tlog.LINK_SENT) & 3 == 3
    with pytest.raises(ValueError):
        tlog.stamp_us(0.0, 4)


# -- TlogWriter ------------------------------------------------------------------------------


def write_log(path: Path, records, append=False) -> tlog.TlogWriter:
    with tlog.TlogWriter(path, append=append) as w:
        for t, f in records:
            w.write(t, f)
    return w


RECORDS = [(T0_US + 20_000 * i, f) for i, f in enumerate(list(FRAMES.values()) * 2)]


def test_writer_writes_what_scan_reads_and_counts(tmp_path):
    path = tmp_path / "flight.tlog"
    w = write_log(path, RECORDS)
    data = path.read_bytes()
    assert tlog.scan(data) == (RECORDS, len(data))
    assert w.records == len(RECORDS) and w.bytes == len(data) and w.closed


def test_writer_overwrites_without_append(tmp_path):
    path = tmp_path / "flight.tlog"
    path.write_bytes(b"old contents")
    write_log(path, RECORDS[:2])
    assert tlog.scan(path.read_bytes())[0] == RECORDS[:2]


def test_append_cuts_a_torn_tail_then_appends(tmp_path):
    path = tmp_path / "flight.tlog"
    first, second = RECORDS[:5], RECORDS[5:]
    whole = b"".join(tlog.encode_record(t, f) for t, f in first)
    torn = tlog.encode_record(T0_US + 999, B)[:-3]
    path.write_bytes(whole + torn)
    w = tlog.TlogWriter(path, append=True)
    assert (w.kept_records, w.truncated_bytes) == (5, len(torn))
    assert path.stat().st_size == len(whole)
    for t, f in second:
        w.write(t, f)
    w.close()
    data = path.read_bytes()
    assert tlog.scan(data) == (first + second, len(data))


def test_append_to_an_intact_log_and_to_nothing(tmp_path):
    path = tmp_path / "flight.tlog"
    write_log(path, RECORDS[:3], append=True)  # does not exist yet
    w = write_log(path, RECORDS[3:], append=True)
    assert (w.kept_records, w.truncated_bytes) == (3, 0)
    assert tlog.scan(path.read_bytes())[0] == RECORDS
    empty = tmp_path / "empty.tlog"
    empty.touch()
    write_log(empty, RECORDS[:1], append=True)
    assert tlog.scan(empty.read_bytes())[0] == RECORDS[:1]


@pytest.mark.parametrize("contents", [b"hello, this is a text file\n", b"\x00" * 300, b"\xfe" * 3])
def test_append_refuses_a_file_that_is_not_a_tlog(tmp_path, contents):
    path = tmp_path / "notes.txt"
    path.write_bytes(contents)
    with pytest.raises(ValueError, match="notes.txt.*does not look like a tlog"):
        tlog.TlogWriter(path, append=True)
    assert path.read_bytes() == contents  # untouched


def test_append_refuses_damage_inside_the_log(tmp_path):
    # more than one record's worth after the damage: cutting would destroy data
    path = tmp_path / "flight.tlog"
    whole = b"".join(tlog.encode_record(t, f) for t, f in RECORDS[:3])
    rest = b"".join(tlog.encode_record(t, f) for t, f in RECORDS * 3)
    contents = whole + b"\x42" + rest
    path.write_bytes(contents)
    with pytest.raises(ValueError, match=f"damaged at byte {len(whole)}"):
        tlog.TlogWriter(path, append=True)
    assert path.read_bytes() == contents


def test_append_cuts_a_zero_filled_tail(tmp_path):
    # what a power loss can leave: the size grew, the blocks were never written
    path = tmp_path / "flight.tlog"
    whole = b"".join(tlog.encode_record(t, f) for t, f in RECORDS[:3])
    path.write_bytes(whole + bytes(4096))
    w = write_log(path, RECORDS[3:4], append=True)
    assert w.truncated_bytes == 4096
    assert tlog.scan(path.read_bytes())[0] == RECORDS[:4]


def test_a_second_writer_on_the_same_file_is_refused(tmp_path):
    path = tmp_path / "flight.tlog"
    with tlog.TlogWriter(path):
        with pytest.raises(OSError, match="another process"):
            tlog.TlogWriter(path, append=True)


def test_unwritable_path_names_the_path(tmp_path):
    with pytest.raises(OSError, match="cannot open .*missing/flight.tlog"):
        tlog.TlogWriter(tmp_path / "missing" / "flight.tlog")


def test_maybe_flush_once_per_interval(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(tlog.os, "fsync", lambda fd: (synced.append(fd), real_fsync(fd)))
    w = tlog.TlogWriter(tmp_path / "f.tlog", flush_interval_s=1.0)
    w.write(T0_US, A)
    assert not w.maybe_flush(100.0)  # starts the clock
    assert not w.maybe_flush(100.9)
    assert w.maybe_flush(101.0) and len(synced) == 1
    assert not w.maybe_flush(102.5)  # nothing new written: nothing to sync
    w.write(T0_US + 1, B)
    assert not w.maybe_flush(102.6)  # interval restarts at the last check
    assert w.maybe_flush(103.5) and len(synced) == 2
    w.close()
    assert len(synced) == 3
    w.close()  # twice is fine
    with pytest.raises(ValueError):
        tlog.TlogWriter(tmp_path / "g.tlog", flush_interval_s=0)


# -- the standard readers --------------------------------------------------------------------


def test_pymavlink_reads_every_message_with_its_stamp(tmp_path):
    path = tmp_path / "flight.tlog"
    write_log(path, RECORDS)
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    got = []
    while (m := conn.recv_match()) is not None:
        got.append(m)
    conn.close()
    assert [m.get_type() for m in got] == [mavlink.MAVLink(None).decode(bytearray(f)).get_type() for _, f in RECORDS]
    # pymavlink computes ``stamp * 1.0e-6``, which can differ from stamp / 1e6 in the last bit
    assert [m._timestamp for m in got] == [t * 1.0e-6 for t, _ in RECORDS]
    assert [m._timestamp for m in got] == pytest.approx([t / 1e6 for t, _ in RECORDS], abs=1e-6, rel=0)
    assert [bytes(m.get_msgbuf()) for m in got] == [f for _, f in RECORDS]


def test_mavlogdump_prints_the_messages(tmp_path):
    path = tmp_path / "flight.tlog"
    write_log(path, RECORDS)
    exe = Path(sys.executable).with_name("mavlogdump.py")
    out = subprocess.run([sys.executable, str(exe), str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = [ln for ln in out.stdout.splitlines() if ln.strip()]
    assert len(lines) == len(RECORDS), out.stdout
    assert sum("HEARTBEAT" in ln for ln in lines) == 4
    assert sum("ATTITUDE" in ln for ln in lines) == 6
    assert any("hello tlog" in ln for ln in lines)
