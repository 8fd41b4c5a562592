"""A swarm in two shared processes (``ppc-mav sitl --count K``): each vehicle
flies bit for bit as it flies alone, and real ground clients (MAVProxy,
MAVSDK) meet one vehicle of the swarm as they meet a single vehicle."""

from __future__ import annotations

import asyncio
import math
import os
import re
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest

from .pair import CONFIGS, log_dir_args
from .test_ground_clients import mavproxy_session

pytestmark = pytest.mark.timeout(300)
CONFIG = str(CONFIGS / "paper_case1_inverse_law.toml")
# 16 instances per test process, below the 210.. that `ppc-mav bench --swarm` flies on.
# The Pair helper hands out instances in 0..239 too, but only those whose ports
# nobody holds, so never one of a swarm that is flying.
_base = 120 + (os.getpid() % 5) * 18


def sitl(instance: int, count: int, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "ppc_mav.cli",
        "sitl",
        CONFIG,
        "--instance",
        str(instance),
        "--count",
        str(count),
        *extra,
        *log_dir_args(),
    ]


def test_a_vehicle_flies_bit_for_bit_the_same_alone_and_in_a_swarm(tmp_path):
    me = _base + 1
    common = ["--autostart", "mission", "--speed", "0", "--duration", "2"]
    alone = subprocess.run(
        sitl(me, 1, *common, "--record", str(tmp_path / "alone.npz")),
        check=False,
        capture_output=True,
        text=True,
        timeout=200,
    )
    assert alone.returncode == 0, alone.stdout + alone.stderr
    swarm = subprocess.run(
        sitl(me - 1, 3, *common, "--record", str(tmp_path / "swarm.npz")),
        check=False,
        capture_output=True,
        text=True,
        timeout=200,
    )
    assert swarm.returncode == 0, swarm.stdout + swarm.stderr
    assert "sitl swarm: 3 vehicles" in swarm.stderr, swarm.stderr
    a = np.load(tmp_path / "alone.npz")
    s = np.load(tmp_path / f"swarm.sys{1 + me}.npz")
    assert a["u"].shape == (2000, 3)
    assert np.abs(a["u"]).max() > 0  # the vehicle flew: the law commanded torques
    assert np.array_equal(a["u"], s["u"]) and np.array_equal(a["x"], s["x"])
    assert str(a["actuator_sha256"]) == str(s["actuator_sha256"])
    for sysid in (me, me + 2):  # the neighbours flew whole flights of their own
        other = np.load(tmp_path / f"swarm.sys{sysid}.npz")
        assert other["u"].shape == (2000, 3)


def test_mavproxy_and_mavsdk_fly_a_vehicle_in_the_middle_of_a_16_swarm(tmp_path):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    # Vehicle 8 of 0..15: today's ports put the offboard API of instance i + 10
    # on the ground-station port of instance i (14540 + i + 10 = 14550 + i),
    # so a ground station of vehicles 0-5 would also hear vehicles 10-15.
    j = _base + 8
    me = SimpleNamespace(gcs_port=14550 + j, api_port=14540 + j, sysid=1 + j)
    proc = subprocess.Popen(
        sitl(_base, 16, "--speed", "1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        out = mavproxy_session(me, ["arm throttle", "disarm"], tmp_path, settle_s=8.0, gap_s=3.0)
        assert f"Detected vehicle {me.sysid}:1" in out, out
        assert "COMPONENT_ARM_DISARM: ACCEPTED" in out and "ARMED" in out and "DISARMED" in out, out

        async def session():
            cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            async with Mavsdk(cfg) as mavsdk:
                await mavsdk.add_any_connection(f"udpin://0.0.0.0:{me.api_port}")
                system = await mavsdk.first_autopilot(timeout_s=30.0)
                assert system is not None
                tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
                await tel.set_rate_attitude_euler(20.0)
                await act.arm()
                await off.set_attitude(Attitude(10.0, -5.0, 20.0, 0.5))
                await off.start()
                assert await tel.flight_mode() == FlightMode.OFFBOARD
                # Wait for the attitude, not for a time: a loaded machine runs the
                # swarm below real time, and the funnel brings it within a degree
                # after about 4 simulated seconds.
                for _ in range(600):
                    e = await tel.attitude_euler()
                    if abs(e.roll_deg - 10.0) < 1.0 and abs(e.pitch_deg + 5.0) < 1.0 and abs(e.yaw_deg - 20.0) < 1.0:
                        break
                    await asyncio.sleep(0.1)
                await off.stop()
                await act.disarm()
                return e

        e = asyncio.run(asyncio.wait_for(session(), 150))
        assert math.isfinite(e.roll_deg)
        assert abs(e.roll_deg - 10.0) < 1.0 and abs(e.pitch_deg + 5.0) < 1.0 and abs(e.yaw_deg - 20.0) < 1.0, e
        assert proc.poll() is None  # the swarm still runs: no vehicle took the hosts down
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        time.sleep(0.1)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "ppc_mav.cli", *args]


def _swarm_line(stderr: str) -> re.Match:
    line = re.search(r"sitl swarm: (\d+) vehicles.*; ([\d.]+) state datagrams per vehicle-step(.*)", stderr)
    assert line is not None, stderr
    return line


def test_each_autopilot_host_gets_one_datagram_of_states_a_step():
    first = _base + 4
    run = subprocess.run(
        # in real time: the states of a tick go out together (as fast as possible, two vehicles of a
        # host whose first answers came apart are stepped apart, in datagrams of their own)
        sitl(first, 4, "--autostart", "mission", "--speed", "1", "--duration", "1", "--autopilot-hosts", "2"),
        check=False,
        capture_output=True,
        text=True,
        timeout=200,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    for sysid in range(first + 1, first + 5):
        assert f"sitl {sysid}: stopped at t = 1.000 s after 1000 steps" in run.stderr, run.stderr
    # two hosts of two vehicles: a datagram per host and step is half a datagram per vehicle-step
    # (the SITL's own repairs of a late answer are not among them)
    assert 0.49 < float(_swarm_line(run.stderr).group(2)) <= 0.51, run.stderr


def test_a_sitl_told_the_wrong_hosts_finds_each_vehicles_host_from_its_answers():
    """The SITL believes one host flies all four vehicles; two do. The states it
    sends the first host for the second's vehicles are dropped there; its repair
    resends them on each vehicle's own link, the second host answers there,
    and after three such steps those vehicles' states go on their own links."""
    first = _base + 4
    logs = log_dir_args()
    common = ["--autostart", "mission", "--duration", "1", *logs]
    hosts = [
        subprocess.Popen(
            _cli("autopilot", CONFIG, "--instance", str(i), "--count", "2", *common),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in (first, first + 2)
    ]
    try:
        sim = subprocess.run(
            _cli("sim", CONFIG, "--instance", str(first), "--count", "4", "--autopilot-hosts", "1")
            + ["--speed", "1", "--duration", "1"],  # in real time: a host's states of a tick go together
            check=False,
            capture_output=True,
            text=True,
            timeout=200,
        )
    finally:
        for h in hosts:  # the SITL's end is the run's; the launcher stops the hosts then, and so does this
            h.send_signal(signal.SIGTERM)
        for h in hosts:
            try:
                h.wait(timeout=20)
            except subprocess.TimeoutExpired:
                h.kill()
                h.wait()
    assert sim.returncode == 0, sim.stderr
    for sysid in range(first + 1, first + 5):
        assert f"sitl {sysid}: stopped at t = 1.000 s after 1000 steps" in sim.stderr, sim.stderr
        # not a vehicle flown by its repairs, one step each RESEND_S (0.05x real time)
        factor = float(re.search(rf"sitl {sysid}: stopped .*, ([\d.]+)x real time after", sim.stderr).group(1))
        assert factor > 0.5, sim.stderr
    # the first host's states in one datagram a step, the second host's on each vehicle's own link
    # (it answers where it was asked): 3 datagrams for 4 vehicle-steps, give or take the start
    assert 0.70 < float(_swarm_line(sim.stderr).group(2)) <= 0.80, sim.stderr
    assert "not in the swarm" not in sim.stderr, sim.stderr
    for sysid in (first + 3, first + 4):
        assert f"sitl {sysid}: its autopilot answers only on the vehicle's own link" in sim.stderr, sim.stderr
