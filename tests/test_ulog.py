"""The ULog writer, read back by pyulog (PX4's own reader) and its command-line tools."""

from __future__ import annotations

import os
import random
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from ppc_mav.ulog import encoder as ul
from ppc_mav.ulog.encoder import Field, Format, UlogEncoder, UlogError
from ppc_mav.ulog.sink import UlogFile

ROOT = Path(__file__).resolve().parent.parent
TOPIC = Format(
    "sample",
    (
        Field("uint64_t", "timestamp"),
        Field("float", "q", 4),
        Field("double", "x"),
        Field("uint8_t", "flag"),
        Field("bool", "ok"),
        Field("int32_t", "n"),
    ),
)


def _write(path: Path, samples: int = 50) -> None:
    enc = UlogEncoder()
    head = enc.begin(
        1_000,
        [TOPIC],
        {"sys_name": "PX4", "ver_hw": "TEST", "time_ref_utc": 0, "big": 3_000_000_000, "pi": 3.25},
        {"PPC_K1_R": 20.0, "SDLOG_MODE": 0},
        defaults={"PPC_K1_R": 10.0},
    )
    mid, a = enc.subscribe("sample")
    out = [head, a]
    for k in range(samples):
        out.append(enc.data(mid, 1_000 + 1000 * k, 1.0, 0.0, 0.0, float(k), k * 0.5, k % 256, k % 2 == 0, -k))
        if k == 10:
            out.append(ul.logging(4, 1_000 + 1000 * k, "a warning"))
            out.append(ul.parameter("PPC_K1_R", 25.0))
            out.append(ul.info_multiple("perf", "part one", continued=False))
            out.append(ul.info_multiple("perf", "part two", continued=True))
        if k == 20:
            out.append(ul.dropout(35))
            out.append(ul.logging_tagged(6, 7, 1_000 + 1000 * k, "tagged"))
            out.append(ul.sync())
    path.write_bytes(b"".join(out))


def test_pyulog_reads_every_message_kind(tmp_path):
    path = tmp_path / "a.ulg"
    _write(path)
    log = ULog(str(path))
    assert not log.file_corruption
    assert log.start_timestamp == 1_000
    d = log.get_dataset("sample").data
    assert np.array_equal(d["timestamp"], 1_000 + 1000 * np.arange(50))
    assert np.array_equal(d["x"], np.arange(50) * 0.5) and d["x"].dtype == np.float64
    assert np.array_equal(d["q[3]"], np.arange(50, dtype=np.float32))
    assert np.array_equal(d["n"], -np.arange(50))
    assert np.array_equal(d["ok"], (np.arange(50) % 2 == 0).astype(np.int8))
    assert log.msg_info_dict["sys_name"] == "PX4" and log.msg_info_dict["big"] == 3_000_000_000
    assert log.msg_info_dict["pi"] == 3.25 and log.msg_info_dict["time_ref_utc"] == 0
    assert log.msg_info_multiple_dict["perf"] == [["part one", "part two"]]
    assert log.initial_parameters == {"PPC_K1_R": 20.0, "SDLOG_MODE": 0}
    assert isinstance(log.initial_parameters["SDLOG_MODE"], int)
    assert log.changed_parameters == [(11_000, "PPC_K1_R", 25.0)]
    assert log.has_default_parameters and log.get_default_parameters(0) == {"PPC_K1_R": 10.0}
    assert log.get_default_parameters(1) == {"PPC_K1_R": 10.0}
    [msg] = log.logged_messages
    assert (msg.log_level_str(), msg.timestamp, msg.message) == ("WARNING", 11_000, "a warning")
    assert log.logged_messages_tagged[7][0].message == "tagged"
    assert [o.duration for o in log.dropouts] == [35]


def test_the_header_bytes_are_the_documented_ones():
    assert ul.header(0x0102030405060708) == bytes.fromhex("554c6f6701123501") + struct.pack("<Q", 0x0102030405060708)
    b = ul.flag_bits(compat=1)
    assert b[:3] == struct.pack("<HB", 40, ord("B")) and b[3] == 1 and b[3 + 8 : 3 + 40] == bytes(32)
    assert (
        ul.format_message(TOPIC)[3:] == b"sample:uint64_t timestamp;float[4] q;double x;uint8_t flag;bool ok;int32_t n;"
    )
    assert ul.info("sys_name", "PX4") == struct.pack("<HB", 1 + 16 + 3, ord("I")) + bytes([16]) + b"char[3] sys_namePX4"
    assert ul.sync()[3:] == bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12])
    assert ul.logging(3, 5, "x")[3:4] == b"3"  # ASCII '0' + level, as PX4 writes it


@pytest.mark.parametrize(
    "bad, match",
    [
        (lambda: Format("t", (Field("float", "x"),)), "timestamp"),
        (lambda: Field("float64", "x"), "unknown ULog type"),
        (lambda: Format("t", (Field("uint64_t", "timestamp"), Field("float", "timestamp"))), "repeats"),
        (lambda: ul.parameter("A_NAME_LONGER_THAN_16", 1), "16 ASCII"),
        (lambda: ul.logging(9, 0, "x"), "outside 0..7"),
        (lambda: UlogEncoder().subscribe("sample"), "before begin"),
        (lambda: ul.info("x", object()), "cannot log"),
        (lambda: ul.info("k", "x" * 20000), "readers refuse"),
    ],
)
def test_what_a_reader_would_choke_on_is_refused(bad, match):
    with pytest.raises(UlogError, match=match):
        bad()


def test_pyulog_command_line_tools_read_it(tmp_path):
    path = tmp_path / "a.ulg"
    _write(path)
    bindir = Path(sys.executable).parent
    info = subprocess.run([bindir / "ulog_info", str(path)], capture_output=True, text=True, check=True).stdout
    assert "sample" in info and "sys_name: PX4" in info
    params = subprocess.run([bindir / "ulog_params", str(path)], capture_output=True, text=True, check=True).stdout
    assert "PPC_K1_R" in params
    subprocess.run([bindir / "ulog2csv", "-o", str(tmp_path), str(path)], check=True, capture_output=True)
    csv = (tmp_path / "a_sample_0.csv").read_text().splitlines()
    assert csv[0].startswith("timestamp,q[0],q[1],q[2],q[3],x,") and len(csv) == 51


def test_file_sink_buffers_and_refuses_when_full(tmp_path):
    f = UlogFile(tmp_path / "x.ulg", max_buffer_bytes=100, threaded=False).open(b"head")
    assert f.write(b"a" * 60) and not f.write(b"b" * 60)
    assert f.refused_messages == 1
    f.flush()
    assert (tmp_path / "x.ulg").read_bytes() == b"head" + b"a" * 60
    f.close()
    with pytest.raises(ValueError, match="write after close"):
        f.write(b"c")
    with pytest.raises(FileExistsError):  # a log is never overwritten
        UlogFile(tmp_path / "x.ulg").open(b"")


def test_the_writer_thread_flushes_within_its_interval(tmp_path):
    f = UlogFile(tmp_path / "x.ulg", flush_interval_s=0.05).open(b"head")
    f.write(b"data")
    deadline = time.monotonic() + 2.0
    while (tmp_path / "x.ulg").stat().st_size < 8 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert (tmp_path / "x.ulg").read_bytes() == b"headdata"
    f.close()


WRITER = r"""
import sys, time
import numpy as np
from ppc_mav.autopilot import logger as lg
cfg = lg.LoggerConfig(root=sys.argv[1], mode=lg.ARMED_TO_DISARM, flush_interval_s=float(sys.argv[2]))
log = lg.OnboardLogger(cfg, 2, 3, {"P1": 1.0})
log.arming(0.0, True)
print(log.files[0], flush=True)
k = 0
t0 = time.monotonic()
while True:
    t = k * 1e-3
    x = np.array([[t, -t, 2 * t], [1.0, -1.0, 2.0]])
    log.control_step(lg.ControlRecord(t=t, x=x, yd=x[0] * 0.5, u=x[0], body_rates=x[1]))
    k += 1
    if k % 100 == 0:  # 1 kHz of wall time, like the control loop in real time
        time.sleep(max(0.0, t0 + k * 1e-3 - time.monotonic()))
        print(k, flush=True)
"""


@pytest.mark.parametrize("seed", range(4))
def test_kill_9_of_a_logging_process_leaves_a_readable_log(tmp_path, seed):
    """The onboard logger in a process of its own, killed at a seeded random moment:
    what is on disk reads with pyulog, every sample whole and in order, and at most
    the last flush interval (plus scheduling slack) is lost."""
    rnd = random.Random(seed)
    flush = 0.2
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(tmp_path), str(flush)], stdout=subprocess.PIPE, text=True, cwd=ROOT
    )
    path = Path(proc.stdout.readline().strip())
    time.sleep(rnd.uniform(0.3, 1.5))
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    last_reported = 0
    for line in proc.stdout.read().split():
        last_reported = max(last_reported, int(line))
    log = ULog(str(path))
    t = log.get_dataset("ppc_internals").data["t_s"]
    n = len(t)
    assert n > 0 and np.array_equal(t, np.arange(n) * 1e-3)  # whole samples, none skipped, in order
    assert len(log.get_dataset("vehicle_attitude").data["timestamp"]) in (n, n + 1)
    assert log.initial_parameters == {"P1": 1.0}
    # lost: at most what one flush interval holds at 1 kHz, plus scheduling slack under load
    assert last_reported - n <= 2 * flush * 1000 + 200, (n, last_reported)


def test_cost_per_logged_step_is_small(tmp_path):
    fmt = Format("s", (Field("uint64_t", "timestamp"), Field("double", "x", 40)))
    enc = UlogEncoder()
    head = enc.begin(0, [fmt], {}, {})
    mid, a = enc.subscribe("s")
    row = np.zeros((), dtype=fmt.dtype)
    f = UlogFile(tmp_path / "c.ulg").open(head + a)
    n = 20000
    t0 = time.perf_counter()
    for k in range(n):
        row["timestamp"] = k
        f.write(enc.data_raw(mid, row.tobytes()))
    per_step = (time.perf_counter() - t0) / n
    f.close()
    assert len(ULog(str(tmp_path / "c.ulg")).get_dataset("s").data["timestamp"]) == n
    assert per_step < 50e-6, f"{per_step * 1e6:.1f} us per logged sample"
