"""``ppc-mav gcs`` as people run it: a subprocess against the real pair, on
the offboard API port, while this test watches the ground-station port with
its own pymavlink listener (the two links side by side, as with MAVProxy)."""

from __future__ import annotations

import math
import re
import socket
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from ppc_mav.autopilot import modes

from .pair import command, drain

M = mavutil.mavlink
pytestmark = pytest.mark.timeout(120)
GCS = "from ppc_mav.gcs.cli import main; import sys; sys.exit(main(sys.argv[1:]))"


def gcs_argv(pair, *args, url=None):
    return [sys.executable, "-c", GCS, "--url", url or f"udpin:127.0.0.1:{pair.api_port}", *args]


def gcs(pair, *args, url=None, timeout=60):
    return subprocess.run(gcs_argv(pair, *args, url=url), capture_output=True, text=True, timeout=timeout)


def one_line_error(r) -> str:
    assert r.returncode == 1, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    return lines[0]


def test_param_set_then_get(pair, ground):
    r = gcs(pair, "param", "set", "PPC_K1_R", "55")
    assert r.returncode == 0, r.stderr
    assert "PPC_K1_R = 55 (was 60)" in r.stdout
    r = gcs(pair, "param", "get", "PPC_K1_R")
    assert r.returncode == 0 and r.stdout.strip() == "PPC_K1_R = 55", (r.stdout, r.stderr)
    r = gcs(pair, "param", "get", "PPC_OBS_A")  # INT32, byte-wise on the wire
    assert r.stdout.strip() == "PPC_OBS_A = 9", (r.stdout, r.stderr)


def test_refused_param_exits_1_with_the_value_kept(pair, ground):
    assert gcs(pair, "param", "set", "PPC_K1_R", "55").returncode == 0
    line = one_line_error(gcs(pair, "param", "set", "PPC_K1_R", "-1"))
    assert line.startswith("ppc-mav gcs: parameter PPC_K1_R: the vehicle refused -1 and kept 55"), line
    assert "outside" in line  # the vehicle's own reason, from its STATUSTEXT
    assert gcs(pair, "param", "set", "PPC_K1_R", "60").returncode == 0


def test_param_list(pair, ground):
    r = gcs(pair, "param", "list")
    assert r.returncode == 0, r.stderr
    values = dict(line.split() for line in r.stdout.strip().splitlines())
    assert len(values) > 50 and {"PPC_K1_R", "PPC_OBS_A", "COM_OF_LOSS_T"} <= set(values)
    assert values["PPC_OBS_A"] == "9"
    assert f"{len(values)} parameters" in r.stderr


def test_arm_then_disarm_print_accepted(pair, ground):
    r = gcs(pair, "arm")
    assert r.returncode == 0 and r.stdout.strip() == "arm: accepted", (r.stdout, r.stderr)
    r = gcs(pair, "disarm")
    assert r.returncode == 0 and r.stdout.strip() == "disarm: accepted", (r.stdout, r.stderr)


def test_mode_changes_and_a_denied_mode_names_the_reason(pair, ground):
    r = gcs(pair, "mode", "HOLD")
    assert r.returncode == 0 and r.stdout.strip() == "mode HOLD: accepted", (r.stdout, r.stderr)
    line = one_line_error(gcs(pair, "mode", "OFFBOARD"))  # no setpoint stream
    assert line.startswith("ppc-mav gcs: mode OFFBOARD: denied (OFFBOARD needs a running setpoint stream"), line
    assert gcs(pair, "mode", "STABILIZED").returncode == 0


def last_heartbeat(conn, seconds: float):
    """The autopilot's last HEARTBEAT heard in ``seconds`` of listening (at 1 Hz, at least one)."""
    hb = None
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
        if m is not None and m.get_srcComponent() == 1:
            hb = m
    return hb


def test_hold_reaches_the_attitude_while_the_ground_port_watches(pair, ground):
    while ground.recv_match(blocking=False) is not None:
        pass  # what queued up during the other tests
    proc = subprocess.Popen(
        gcs_argv(pair, "hold", "--roll", "10", "--seconds", "3"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    rolls, custom_modes = [], []
    try:
        end = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < end:
            m = ground.recv_match(type=["ATTITUDE", "HEARTBEAT"], blocking=True, timeout=0.2)
            if m is None or m.get_srcComponent() != 1:
                continue
            if m.get_type() == "ATTITUDE":
                rolls.append(m.roll)
            else:
                custom_modes.append((m.custom_mode, bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)))
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, (out, err)
    lines = out.strip().splitlines()
    assert lines[0] == "arm: accepted" and lines[1] == "mode OFFBOARD: accepted", out
    assert lines[-2:] == ["mode HOLD: accepted", "disarm: accepted"], out
    final = re.search(r"final attitude: roll (\S+) pitch (\S+) yaw \S+ deg \(setpoint roll 10.0 pitch 0.0", out)
    assert final is not None, out
    assert abs(float(final[1]) - 10.0) < 1.0 and abs(float(final[2])) < 1.0, out
    # the ground link saw the same: OFFBOARD armed, and 10 deg of roll reached and held
    assert (modes.MODES["OFFBOARD"], True) in custom_modes, custom_modes
    near = [r for r in rolls if abs(math.degrees(r) - 10.0) < 1.0]
    assert len(near) > 25, [round(math.degrees(r), 1) for r in rolls[-60:]]  # > 0.5 s at 50 Hz
    hb = last_heartbeat(ground, 1.5)  # the state it left the vehicle in
    assert hb is not None and hb.custom_mode == modes.MODES["AUTO.LOITER"]
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_another_ground_station_taking_over_stops_the_flight(pair, ground):
    """Beside MAVProxy: a mode change from the ground link ends the gcs flight with one clear line."""
    proc = subprocess.Popen(
        gcs_argv(pair, "hold", "--pitch", "5", "--seconds", "30"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        offboard = None
        end = time.monotonic() + 20
        while offboard is None and time.monotonic() < end:
            m = ground.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if m is not None and m.get_srcComponent() == 1 and m.custom_mode == modes.MODES["OFFBOARD"]:
                offboard = m
        assert offboard is not None
        time.sleep(1.0)
        acks = command(
            ground,
            M.MAV_CMD_DO_SET_MODE,
            M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED,
            modes.STABILIZED,
        )
        assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED]
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    r = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
    line = one_line_error(r)
    assert line.startswith("ppc-mav gcs: the vehicle left OFFBOARD for STABILIZED after"), line
    assert "mode HOLD: accepted (stopped early; still armed)" in out, out
    assert command(ground, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)[0].result == M.MAV_RESULT_ACCEPTED
    assert (
        command(ground, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.STABILIZED)[0].result
        == M.MAV_RESULT_ACCEPTED
    )


def test_malformed_csv_names_the_line(pair, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,roll_deg,pitch_deg,yaw_deg\n0,0,0,0\n1,5,0\n2,0,0,0\n")
    line = one_line_error(gcs(pair, "fly", "csv", "--file", str(bad)))
    assert line == f"ppc-mav gcs: {bad}:3: 3 columns, the header has 4", line


def test_no_vehicle_on_an_unused_port(pair):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    line = one_line_error(gcs(pair, "--timeout", "2", "arm", url=f"udpin:127.0.0.1:{port}"))
    assert "no vehicle" in line and f"127.0.0.1:{port}" in line, line
    assert time.monotonic() - t0 < 15


def test_an_unknown_parameter_is_named_from_the_vehicles_param_error(pair, ground):
    t0 = time.monotonic()
    line = one_line_error(gcs(pair, "param", "get", "NO_SUCH_PARAM"))
    assert line == (
        "ppc-mav gcs: parameter NO_SUCH_PARAM: the vehicle has no such parameter "
        "(PARAM_ERROR DOES_NOT_EXIST); 'ppc-mav gcs param list' prints them all"
    ), line
    assert time.monotonic() - t0 < 3.0  # the vehicle's answer, not a timeout of 3 x 1 s
    line = one_line_error(gcs(pair, "param", "set", "NO_SUCH_PARAM", "1"))
    assert "no such parameter (PARAM_ERROR DOES_NOT_EXIST)" in line, line


def test_no_vehicle_says_how_to_start_one():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # a port nobody sends to
    r = subprocess.run(
        [sys.executable, "-c", GCS, "--url", f"udpin:127.0.0.1:{port}", "--timeout", "1.5", "arm"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    line = one_line_error(r)
    assert line.startswith(f"ppc-mav gcs: no vehicle on udpin:127.0.0.1:{port}"), line
    assert "start one with 'ppc-mav sitl configs/" in line, line


WPL = "QGC WPL 110\n" + "".join(
    f"{i}\t{int(i == 0)}\t3\t16\t0\t1.5\t0\t0\t{47.397742 + d:.7f}\t8.5455940\t{4 + i}\t1\n"
    for i, d in enumerate((1e-4, 2e-4, 3e-4))
)


def download(ground) -> list:
    """The vehicle's flight plan, read on the ground link with pymavlink alone."""
    drain(ground)
    ground.mav.mission_request_list_send(ground.target_system, ground.target_component, 0)
    count = ground.recv_match(type="MISSION_COUNT", blocking=True, timeout=3)
    assert count is not None
    items = []
    for seq in range(count.count):
        ground.mav.mission_request_int_send(ground.target_system, ground.target_component, seq, 0)
        item = ground.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=3)
        assert item is not None and item.seq == seq
        items.append(item)
    ground.mav.mission_ack_send(ground.target_system, ground.target_component, M.MAV_MISSION_ACCEPTED, 0)
    return items


def test_mission_upload_of_a_waypoint_file_then_clear(pair, ground, tmp_path):
    plan = tmp_path / "line.waypoints"
    plan.write_text(WPL)
    r = gcs(pair, "mission", "upload", str(plan))
    assert r.returncode == 0 and r.stdout.strip() == "mission upload: 3 items accepted", (r.stdout, r.stderr)
    got = download(ground)
    assert [(m.command, m.frame, m.param2, m.x, m.y, m.z) for m in got] == [
        (16, 3, 1.5, round((47.397742 + d) * 1e7), 85455940, 4 + i) for i, d in enumerate((1e-4, 2e-4, 3e-4))
    ]
    r = gcs(pair, "mission", "clear")
    assert r.returncode == 0 and r.stdout.strip() == "mission clear: accepted", (r.stdout, r.stderr)
    assert download(ground) == []


def test_mission_upload_refused_or_unreadable_is_one_line(pair, ground, tmp_path):
    jump = tmp_path / "jump.waypoints"
    jump.write_text("QGC WPL 110\n0\t1\t2\t177\t0\t1\t0\t0\t0\t0\t0\t1\n")  # DO_JUMP: not flown by this vehicle
    line = one_line_error(gcs(pair, "mission", "upload", str(jump)))
    assert line == "ppc-mav gcs: mission upload of 1 items: the vehicle answered MAV_MISSION_UNSUPPORTED", line
    bad = tmp_path / "notes.txt"
    bad.write_text("take off, fly north\n")
    line = one_line_error(gcs(pair, "mission", "upload", str(bad)))
    assert line.startswith(f"ppc-mav gcs: {bad}: not a QGC WPL waypoint file"), line
