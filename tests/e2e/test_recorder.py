"""The telemetry recorder (``ppc-mav log``) as a real process against the real
pair: a clean stop, kill -9 at random moments with restarts in --append mode,
and the one-line errors."""

from __future__ import annotations

import argparse
import random
import select
import signal
import socket
import subprocess
import sys
import time

import pytest

from ppc_mav.gcs import recorder, tlog

from .pair import Pair, read_with_pymavlink

pytestmark = pytest.mark.timeout(120)
# the main CLI has no ``log`` yet: run the recorder's own entry point
RECORDER = [sys.executable, "-c", "import sys; from ppc_mav.gcs.recorder import main; sys.exit(main(sys.argv[1:]))"]


@pytest.fixture(scope="module")
def pair():
    p = Pair().start()
    try:
        conn = p.connect()  # the vehicle is up and sending; free the port for the recorder
        conn.close()
        yield p
    finally:
        p.stop()


def start_recorder(pair: Pair, path, *extra: str) -> tuple[subprocess.Popen, str]:
    """The running recorder, once it has bound its port and opened the log, and what it said then."""
    cmd = RECORDER + ["--out", str(path), "--listen", "127.0.0.1:14550", "--instance", str(pair.instance), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    line = read_line(proc, timeout=20.0)
    assert f"listening on udp 127.0.0.1:{pair.gcs_port}" in line, line
    return proc, line


def read_line(proc: subprocess.Popen, timeout: float) -> str:
    ready, _, _ = select.select([proc.stderr], [], [], timeout)
    if not ready:
        proc.kill()
        raise TimeoutError(f"the recorder said nothing in {timeout} s")
    return proc.stderr.readline()


def stop_recorder(proc: subprocess.Popen) -> str:
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=15)
    assert proc.returncode == 0, err
    return err


def wait_for_records(path, n: int, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and len(tlog.scan(path.read_bytes())[0]) >= n:
            return
        time.sleep(0.05)
    raise TimeoutError(f"fewer than {n} records in {path} after {timeout} s")


def test_records_a_complete_readable_log(pair, tmp_path):
    path = tmp_path / "flight.tlog"
    proc, _ = start_recorder(pair, path)
    try:
        wait_for_records(path, 1)
        time.sleep(3.0)
    finally:
        err = stop_recorder(proc)
    assert "stopped, wrote" in err, err

    data = path.read_bytes()
    records, good = tlog.scan(data)
    assert good == len(data) and len(records) > 300
    msgs = read_with_pymavlink(path)
    kinds = [m.get_type() for m in msgs]
    assert len(msgs) == len(records) and "BAD_DATA" not in kinds
    assert {"HEARTBEAT", "ATTITUDE", "PARAM_VALUE", "SYS_STATUS"} <= set(kinds)
    assert {m.name for m in msgs if m.get_type() == "DEBUG_FLOAT_ARRAY"} >= {"PPC", "TRUTH"}
    heartbeat = next(m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1)
    assert heartbeat.get_srcSystem() == pair.sysid
    # the recorder's own request is logged on MAVProxy's link 3; what arrived is on link 0
    sent = [m for m in msgs if m.get_type() == "PARAM_REQUEST_LIST"]
    assert len(sent) == 1 and sent[0]._link == 3 and sent[0].target_system == pair.sysid
    assert {m._link for m in msgs if m.get_type() != "PARAM_REQUEST_LIST"} == {0}
    # stamped with the arrival wall time, in order
    stamps = [t for t, _ in records]
    assert stamps == sorted(stamps)
    assert abs(stamps[-1] / 1e6 - time.time()) < 30


def test_kill_minus_nine_keeps_every_whole_record(pair, tmp_path):
    rng = random.Random(20240611)
    path = tmp_path / "killed.tlog"
    after_kills = []
    for k in range(3):
        proc, _ = start_recorder(pair, path, *(["--append"] if k else []))
        time.sleep(rng.uniform(0.3, 2.0))
        proc.kill()  # SIGKILL: no handler, no flush, no close
        proc.wait(timeout=10)
        proc.stderr.close()
        records, good = tlog.scan(path.read_bytes())
        after_kills.append(records)
    # what a power loss mid-write could leave (a kill cannot tear one os.write):
    # the restart must cut it and go on after the last whole record
    torn = tlog.encode_record(tlog.stamp_us(time.time()), records[-1][1])[:-5]
    with open(path, "ab") as f:
        f.write(torn)
    proc, started = start_recorder(pair, path, "--append")
    assert f"kept {len(after_kills[-1])} records, cut a torn tail of {len(torn)} bytes" in started, started
    try:
        wait_for_records(path, len(after_kills[-1]) + 50)
        time.sleep(1.5)  # a heartbeat, so this run asks for the parameters
    finally:
        stop_recorder(proc)

    data = path.read_bytes()
    final, good = tlog.scan(data)
    assert good == len(data), "a torn or garbled tail in the final log"
    for k, before in enumerate(after_kills):
        assert final[: len(before)] == before, f"records written before kill {k + 1} changed"
    sizes = [len(r) for r in after_kills] + [len(final)]
    assert sizes == sorted(sizes) and sizes[0] > 0, sizes
    msgs = read_with_pymavlink(path)
    assert len(msgs) == len(final) and "BAD_DATA" not in {m.get_type() for m in msgs}
    assert [bytes(m.get_msgbuf()) for m in msgs] == [f for _, f in final]
    stamps = [t for t, _ in final]
    assert stamps == sorted(stamps)
    # every run asks for the parameters at its first heartbeat (a kill may come before one)
    assert any(m.get_type() == "PARAM_REQUEST_LIST" for m in msgs)
    assert any(m.get_type() == "PARAM_VALUE" for m in msgs)


# -- errors: one line on stderr, exit code 2 -------------------------------------------------


def run_recorder(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(RECORDER + list(args), capture_output=True, text=True, timeout=30)


def one_line_error(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 2, result
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


def test_port_in_use(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        line = one_line_error(run_recorder("--out", str(tmp_path / "f.tlog"), "--listen", f"127.0.0.1:{port}"))
    assert f"127.0.0.1:{port}" in line and "in use" in line
    assert not (tmp_path / "f.tlog").exists()  # nothing touched before the socket was bound


def test_unwritable_path(tmp_path):
    target = tmp_path / "no_such_dir" / "f.tlog"
    line = one_line_error(run_recorder("--out", str(target), "--listen", "127.0.0.1:0", "--duration", "1"))
    assert str(target) in line and "cannot open" in line


def test_append_to_a_file_that_is_not_a_tlog(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("flight notes, not a log\n")
    line = one_line_error(run_recorder("--out", str(notes), "--append", "--listen", "127.0.0.1:0", "--duration", "1"))
    assert str(notes) in line and "does not look like a tlog" in line
    assert notes.read_text() == "flight notes, not a log\n"


def test_add_parser_builds_the_log_subcommand():
    parser = argparse.ArgumentParser(prog="ppc-mav")
    recorder.add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["log", "--out", "x.tlog"])
    assert args.func is recorder._cmd_log
    assert (args.out, args.listen, args.instance, args.append, args.duration) == (
        "x.tlog",
        ("0.0.0.0", 14550),
        0,
        False,
        None,
    )
    args = parser.parse_args(
        ["log", "--out", "x.tlog", "--listen", "127.0.0.1:15000", "--instance", "3", "--append", "--duration", "2.5"]
    )
    assert (args.listen, args.instance, args.append, args.duration) == (("127.0.0.1", 15000), 3, True, 2.5)
    with pytest.raises(SystemExit):
        parser.parse_args(["log"])  # --out is required
    with pytest.raises(SystemExit):
        parser.parse_args(["log", "--out", "x.tlog", "--listen", "127.0.0.1"])


def test_duration_ends_the_recording(tmp_path):
    result = run_recorder("--out", str(tmp_path / "f.tlog"), "--listen", "127.0.0.1:0", "--duration", "0.5")
    assert result.returncode == 0, result.stderr
    assert "stopped, wrote 0 records" in result.stderr
    assert (tmp_path / "f.tlog").read_bytes() == b""


def test_sigterm_closes_the_log_cleanly(pair, tmp_path):
    path = tmp_path / "term.tlog"
    proc, _ = start_recorder(pair, path)
    wait_for_records(path, 20)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=15)
    assert proc.returncode == 0 and "stopped, wrote" in err, err
    data = path.read_bytes()
    records, good = tlog.scan(data)
    assert good == len(data) and len(read_with_pymavlink(path)) == len(records) >= 20
