"""Reading a flight log: what is not a tlog, what has no flight, what is torn."""

import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ppc_mav.analysis.from_log import LogError, read_log


def record(frame: bytes, t=None) -> bytes:
    return struct.pack(">Q", int((t or time.time()) * 1e6)) + frame


def heartbeat_frame() -> bytes:
    mav = mavlink.MAVLink(None, 1, 1)
    return mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav)


def internals_frame(armed: bool, t_us: int) -> bytes:
    mav = mavlink.MAVLink(None, 1, 1)
    data = [0.0] * 58
    if not armed:
        data[9:15] = [float("nan")] * 6
    else:
        data[9:15] = [-1.0, -1.0, -1.0, 1.0, 1.0, 1.0]
    return mav.debug_float_array_encode(t_us, b"PPC", 0, data).pack(mav)


def test_not_a_tlog(tmp_path):
    p = tmp_path / "x.tlog"
    p.write_text("this is a CSV file,1,2,3\n" * 10)
    with pytest.raises(LogError, match="not a tlog"):
        read_log(p)


def test_empty_and_missing(tmp_path):
    (tmp_path / "e.tlog").write_bytes(b"")
    with pytest.raises(LogError, match="empty"):
        read_log(tmp_path / "e.tlog")
    with pytest.raises(LogError, match="no such file"):
        read_log(tmp_path / "none.tlog")


def test_a_log_without_a_flight_says_so(tmp_path):
    p = tmp_path / "idle.tlog"
    p.write_bytes(b"".join(record(heartbeat_frame()) + record(internals_frame(False, k * 20000)) for k in range(20)))
    with pytest.raises(LogError, match="never flew"):
        read_log(p)


def test_a_torn_log_is_read_up_to_its_last_whole_record(tmp_path):
    p = tmp_path / "torn.tlog"
    body = b"".join(record(internals_frame(True, k * 20000)) for k in range(30))
    p.write_bytes(body + record(internals_frame(True, 31 * 20000))[:-7])  # the last record cut mid-frame
    ts, info = read_log(p)
    assert info.torn_tail and ts.t.size == 30
