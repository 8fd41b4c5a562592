"""What a new user meets first: a fresh clone (an empty numba cache), a port
someone else holds, and Ctrl-C or SIGTERM sent to the one process they started.

The cold-cache flights point NUMBA_CACHE_DIR at an empty directory, so every
kernel compiles in the processes under test (numba then neither reads nor
writes ``__pycache__``); the test checks that the directory filled up, i.e.
that the compile really happened during the flight's start-up.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pyulog import ULog

from ppc_mav.analysis.events import read_events

from .pair import CONFIGS, Pair, _instances, alive, child_processes, log_dir_args

pytestmark = pytest.mark.timeout(420)
CLI = [sys.executable, "-m", "ppc_mav.cli"]


def cold_env(tmp_path) -> dict:
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    return dict(os.environ, NUMBA_CACHE_DIR=str(cache))


def compiled_into(env) -> int:
    """How many numba cache files the run wrote (index and data)."""
    return sum(1 for _, _, files in os.walk(env["NUMBA_CACHE_DIR"]) for f in files if f.endswith((".nbi", ".nbc")))


def test_demo_case1_on_an_empty_numba_cache_flies_its_mission_throughout(tmp_path):
    env = cold_env(tmp_path)
    out = tmp_path / "demo"
    run = subprocess.run(
        CLI
        + [
            "demo",
            "--only",
            "paper_case1",
            "--seconds",
            "4",
            "--out",
            str(out),
            "--instance",
            str(next(_instances)),
            "--quiet",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert compiled_into(env) > 0, "nothing compiled: the cache was not cold"
    assert "autopilot: compiling the controller, first run only: about" in run.stderr, run.stderr
    events = read_events(out / "paper_case1" / "flight.tlog")
    assert events.modes_flown() == ["AUTO.MISSION"], events.lines()
    assert not (events.failsafes or events.fallbacks or events.errors), events.lines()
    assert "modes flown (armed): AUTO.MISSION" in run.stdout and "failsafes and fallbacks: none" in run.stdout
    # the vehicle's own ULog of the flight beside the tlog (not in ./log), one armed flight
    [ulog] = (out / "paper_case1" / "log").glob("*/*.ulg")
    assert str(ulog.relative_to(out / "paper_case1")) in run.stdout
    assert len(ULog(str(ulog)).get_dataset("ppc_internals").data["timestamp"]) > 1000


def test_demo_mission_flight_takes_off_passes_its_waypoints_lands_and_says_so(tmp_path):
    """The demo's third flight, checked from its outputs: the files, the judgement it
    prints, and the tlog read here on its own (modes, the vehicle's mission, the
    positions against the waypoints, the landing)."""
    out = tmp_path / "demo"
    run = subprocess.run(
        CLI + ["demo", "--only", "quad_mission", "--out", str(out), "--instance", str(next(_instances)), "--quiet"],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    flight = out / "quad_mission"
    for name in (
        "flight.tlog",
        "metrics.json",
        "mission.json",
        "timeseries.npz",
        "mission_path.png",
        "mission_altitude.png",
        "fig03_tracking_error.png",
        "fig04_transformed_error.png",
    ):
        assert (flight / name).stat().st_size > 0, name
    [ulog] = (flight / "log").glob("*/*.ulg")
    assert str(ulog.relative_to(flight)) in run.stdout
    assert "modes flown (armed): AUTO.TAKEOFF -> AUTO.LOITER -> AUTO.MISSION -> AUTO.LAND" in run.stdout, run.stdout
    assert "failsafes and fallbacks: none" in run.stdout
    for seq in range(4):
        assert re.search(rf"^waypoint {seq} \(.*\): passed at t = ", run.stdout, re.M), run.stdout
    assert "landing: disarmed in AUTO.LAND" in run.stdout, run.stdout
    mission = json.loads((flight / "mission.json").read_text())
    assert mission["problems"] == [], mission["problems"]

    # the tlog alone, read here
    events = read_events(flight / "flight.tlog")
    assert events.modes_flown() == ["AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.MISSION", "AUTO.LAND"], events.lines()
    assert not (events.failsafes or events.fallbacks or events.errors), events.lines()
    conn = mavutil.mavlink_connection(str(flight / "flight.tlog"), dialect="common")
    pos, totals, reached, armed, ppc, home = [], set(), [], None, [], None
    while (m := conn.recv_match()) is not None:
        if m.get_srcComponent() != 1:
            continue
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            pos.append((m.x, m.y, m.z))
        elif kind == "HOME_POSITION":
            home = (m.x, m.y, m.z)
        elif kind == "MISSION_CURRENT":
            totals.add(m.total)
        elif kind == "MISSION_ITEM_REACHED":
            reached.append(m.seq)
        elif kind == "HEARTBEAT":
            armed = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "NAMED_VALUE_FLOAT" and m.name == "PPC_ACTIVE" and armed:
            ppc.append(m.value)
    conn.close()
    assert totals == {4}, totals  # the vehicle held the four uploaded waypoints
    assert sorted(set(reached)) == [0, 1, 2, 3], reached
    p = np.array(pos)
    heights = home[2] - p[:, 2]
    assert abs(heights.max() - 4.0) < 0.8 and abs(heights[-1]) < 0.1, (heights.max(), heights[-1])
    for w in mission["waypoints"]:
        d = np.hypot(p[:, 0] - w["north_m"], p[:, 1] - w["east_m"])
        assert d.min() <= w["radius_m"], (w, d.min())
    corners = [(w["north_m"] - home[0], w["east_m"] - home[1]) for w in mission["waypoints"]]
    assert np.allclose(corners, [(8, 0), (8, 8), (0, 8), (0, 0)], atol=0.05), corners  # the square, from home
    assert armed is False and ppc and all(v == 1.0 for v in ppc)


def test_arm_and_offboard_on_an_empty_numba_cache(tmp_path, monkeypatch):
    env = cold_env(tmp_path)
    monkeypatch.setenv("NUMBA_CACHE_DIR", env["NUMBA_CACHE_DIR"])  # the pair's processes inherit it
    log = tmp_path / "flight.tlog"
    with Pair("paper_case1_inverse_law.toml") as pair:
        rec = subprocess.Popen(
            CLI + ["log", "--out", str(log), "--instance", str(pair.instance)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            # the first command a user types, while the pair still compiles: it waits for the heartbeat
            hold = subprocess.run(
                CLI
                + [
                    "gcs",
                    "--url",
                    f"udpin:127.0.0.1:{pair.api_port}",
                    "--timeout",
                    "300",
                    "hold",
                    "--roll",
                    "10",
                    "--seconds",
                    "3",
                ],
                capture_output=True,
                text=True,
                timeout=360,
            )
            time.sleep(0.5)
        finally:
            rec.send_signal(signal.SIGINT)
            rec.communicate(timeout=20)
    assert hold.returncode == 0, hold.stdout + hold.stderr
    assert "mode OFFBOARD: accepted" in hold.stdout and "disarm: accepted" in hold.stdout, hold.stdout
    assert compiled_into(env) > 0, "nothing compiled: the cache was not cold"
    events = read_events(log)
    flown = events.modes_flown()
    assert "OFFBOARD" in flown and flown[flown.index("OFFBOARD") :] == ["OFFBOARD", "AUTO.LOITER"], events.lines()
    assert not (events.failsafes or events.fallbacks or events.errors), events.lines()


def descendants(pid: int) -> dict[int, str]:
    out, todo = {}, [pid]
    while todo:
        for child, cmd in child_processes(todo.pop()).items():
            out[child] = cmd
            todo.append(child)
    return out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_demo_process_alone_stops_every_child(tmp_path, sig):
    demo = subprocess.Popen(
        CLI
        + [
            "demo",
            "--only",
            "paper_case1",
            "--seconds",
            "60",
            "--speed",
            "1",
            "--out",
            str(tmp_path / "demo"),
            "--instance",
            str(next(_instances)),
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )  # its own group: the signal reaches it alone
    try:
        end = time.monotonic() + 120
        seen = {}
        while time.monotonic() < end:
            seen = descendants(demo.pid)
            if sum(" autopilot " in c or " sim " in c for c in seen.values()) == 2:
                break
            time.sleep(0.2)
        assert sum(" autopilot " in c or " sim " in c for c in seen.values()) == 2, seen
        time.sleep(2.0)  # flying
        os.kill(demo.pid, sig)
        demo.wait(timeout=30)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(alive(p) for p in seen):
            time.sleep(0.1)
        assert not [c for p, c in seen.items() if alive(p)], "left running after the demo ended"
        assert demo.returncode != 0
    finally:
        if demo.poll() is None:
            os.killpg(demo.pid, signal.SIGKILL)
            demo.wait()


def test_a_port_clash_is_one_line_naming_the_port_its_holder_and_a_free_instance():
    instance = next(_instances)
    port = 4560 + 10 * instance  # the SITL's port of that instance
    squatter = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    squatter.bind(("127.0.0.1", port))
    try:
        for cmd in (
            ["sitl", str(CONFIGS / "paper_case1_inverse_law.toml"), "--duration", "1", *log_dir_args()],
            ["demo", "--only", "paper_case1", "--seconds", "1"],
        ):
            run = subprocess.run(CLI + cmd + ["--instance", str(instance)], capture_output=True, text=True, timeout=60)
            assert run.returncode == 1, run.stdout + run.stderr
            lines = run.stderr.strip().splitlines()
            assert len(lines) == 1, run.stderr
            assert f"UDP port {port}" in lines[0] and f"pid {os.getpid()}" in lines[0], lines[0]
            assert f"--instance {instance + 1}" in lines[0], lines[0]
    finally:
        squatter.close()
