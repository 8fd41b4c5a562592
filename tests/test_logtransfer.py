"""The vehicle's log protocol (LogServer) driven in memory with pymavlink-encoded messages."""

from __future__ import annotations

import os

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ppc_mav.autopilot.logtransfer import DATA_LEN, LogServer, scan


class Wire:
    """Ground station and vehicle, each with its own pymavlink codec; everything goes through bytes."""

    def __init__(self):
        self.gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.veh = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.gcs.robust_parsing = self.veh.robust_parsing = True

    def to_vehicle(self, msg):
        [back] = self.veh.parse_buffer(msg.pack(self.gcs))
        return back

    def to_ground(self, msgs):
        out = []
        for m in msgs:
            out += self.gcs.parse_buffer(m.pack(self.veh)) or []
        return out


def _logs(root, sizes):
    paths = []
    for i, size in enumerate(sizes):
        p = root / f"2026-01-0{1 + i // 2}" / f"10_00_0{i}.ulg"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(os.urandom(size))
        os.utime(p, (1_767_000_000 + i, 1_767_000_000 + i))
        paths.append(p)
    return paths


def drain(server, wire):
    out = []
    while True:
        batch = server.poll()
        if not batch:
            return out
        assert len(batch) <= server.burst
        out += wire.to_ground(batch)


def test_list_answers_every_entry_in_order(tmp_path):
    paths = _logs(tmp_path, [10, 181, 0, 90])
    wire, server = Wire(), LogServer(tmp_path, burst=3)
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF)))
    entries = drain(server, wire)
    assert [(e.id, e.num_logs, e.last_log_num, e.size, e.time_utc) for e in entries] == [
        (i, 4, 3, p.stat().st_size, 1_767_000_000 + i) for i, p in enumerate(paths)
    ]
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_list_message(1, 1, 1, 2)))
    assert [e.id for e in drain(server, wire)] == [1, 2]


def test_an_empty_folder_says_num_logs_zero(tmp_path):
    wire, server = Wire(), LogServer(tmp_path / "none")
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF)))
    [e] = drain(server, wire)
    assert (e.num_logs, e.id) == (0, 0)


@pytest.mark.parametrize("ofs, count", [(0, 0xFFFFFFFF), (0, 181), (90, 91), (180, 1), (45, 100)])
def test_data_is_the_file_in_90_byte_chunks(tmp_path, ofs, count):
    [_, p] = _logs(tmp_path, [5, 181])
    body = p.read_bytes()
    wire, server = Wire(), LogServer(tmp_path, burst=2)
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF)))
    drain(server, wire)
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_data_message(1, 1, 1, ofs, count)))
    chunks = drain(server, wire)
    assert all(c.id == 1 and 0 < c.count <= DATA_LEN for c in chunks)
    assert [c.ofs for c in chunks] == list(range(ofs, min(len(body), ofs + count), DATA_LEN))
    got = b"".join(bytes(c.data[: c.count]) for c in chunks)
    assert got == body[ofs : ofs + count]


def test_end_of_log_and_ignored_requests(tmp_path):
    _logs(tmp_path, [100])
    wire, server = Wire(), LogServer(tmp_path)
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_data_message(1, 1, 0, 0, 10)))
    assert drain(server, wire) == [] and server.ignored["data before a list"] == 1
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF)))
    drain(server, wire)
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_data_message(1, 1, 7, 0, 10)))
    assert drain(server, wire) == [] and server.ignored["data for an unknown id"] == 1
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_data_message(1, 1, 0, 100, 90)))
    [end] = drain(server, wire)
    assert (end.ofs, end.count) == (100, 0)  # the spec's "zero for end of log"


def test_request_end_stops_a_transfer(tmp_path):
    _logs(tmp_path, [9000])
    wire, server = Wire(), LogServer(tmp_path, burst=4)
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF)))
    drain(server, wire)
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_data_message(1, 1, 0, 0, 0xFFFFFFFF)))
    assert len(wire.to_ground(server.poll())) == 4
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_end_message(1, 1)))
    assert server.poll() == [] and not server.busy


def test_erase_keeps_only_the_log_being_written(tmp_path):
    paths = _logs(tmp_path, [10, 20, 30])
    wire, server = Wire(), LogServer(tmp_path, writing=lambda: paths[2])
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_erase_message(1, 1)))
    assert [e.path for e in scan(tmp_path)] == [paths[2]]
    assert not paths[0].parent.exists()  # an emptied date folder goes too


def test_a_log_being_written_downloads_as_a_readable_prefix(tmp_path):
    import time

    import numpy as np
    from pyulog import ULog

    from ppc_mav.autopilot import logger as lg

    log = lg.OnboardLogger(
        lg.LoggerConfig(root=tmp_path, flush_sim_s=0.05), 2, 3, {"P": 1.0}, wall_utc=lambda: 1_767_000_000.0
    )
    log.arming(0.0, True)
    z = np.zeros(3)
    for k in range(300):
        log.control_step(lg.ControlRecord(t=k * 1e-3, x=np.zeros((2, 3)), yd=z, u=z))
    time.sleep(0.5)  # the writer thread has handed what was flushed to the kernel
    wire, server = Wire(), LogServer(tmp_path, writing=lambda: log.file.path)
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF)))
    [entry] = drain(server, wire)
    for k in range(300, 600):  # the logger goes on writing during the download
        log.control_step(lg.ControlRecord(t=k * 1e-3, x=np.zeros((2, 3)), yd=z, u=z))
    server.handle(wire.to_vehicle(mavlink.MAVLink_log_request_data_message(1, 1, 0, 0, 0xFFFFFFFF)))
    got = b"".join(bytes(c.data[: c.count]) for c in drain(server, wire))
    log.shutdown()
    assert len(got) == entry.size and got == log.files[0].read_bytes()[: entry.size]
    prefix = tmp_path / "prefix.ulg"
    prefix.write_bytes(got)
    t = ULog(str(prefix)).get_dataset("ppc_internals").data["t_s"]
    assert 0 < len(t) < 600 and np.array_equal(t, np.arange(len(t)) * 1e-3)
