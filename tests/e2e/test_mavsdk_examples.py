"""MAVSDK-Python's own examples, as calls: the gRPC API (``mavsdk_grpc``, the
API of the examples in the mavlink/MAVSDK-Python repository, with its own
mavsdk_server) against the real pair, making the calls the examples make, in
their order and with their waits:

* ``firmware_version.py``: connect, wait for ``core.connection_state`` to say
  connected, then at once ``info.get_version()``;
* ``telemetry.py``: subscribe to ``telemetry.battery``, ``gps_info``,
  ``in_air`` and ``position`` and print what comes; here the positions are
  checked against the SITL's truth (where its config puts the vehicle on the
  Earth) within the GNSS noise;
* the wait of ``takeoff_and_land.py``, ``goto.py`` and ``mission.py``:
  ``telemetry.health()`` until ``is_global_position_ok`` and
  ``is_home_position_ok`` (and ``is_local_position_ok``, which the offboard
  examples need). The rig, which has no position at all, must never say so.

and the flight of ``takeoff_and_land.py``: arm, ``action.takeoff()``, ten
seconds, ``action.land()``, judged from what MAVSDK's own telemetry reports.
"""

from __future__ import annotations

import asyncio
import socket
import time
from pathlib import Path

import pytest

from sitl.geo import MapProjection, distance_m

from .pair import CONFIGS, Pair

pytestmark = pytest.mark.timeout(120)
mavsdk = pytest.importorskip("mavsdk_grpc", reason="the gRPC API: pip install mavsdk-grpc (in the test extra)")

# A home away from PX4's default and a start away from the origin: what the
# client reads must come from the SITL's config, not from a default.
HOME = MapProjection(-35.363262, 149.165237, 584.0)
START = (3.0, -4.0, 0.0)
SPEED = 2.0  # PX4's 10 s GNSS check (EKF2_REQ_GPS_H) in 5 s of wall time


def quad_config(tmp_path: Path) -> str:
    text = (CONFIGS / "quad_x_ppc.toml").read_text()
    assert "initial_position_ned_m = [0.0, 0.0, 0.0]" in text
    text = text.replace("initial_position_ned_m = [0.0, 0.0, 0.0]", f"initial_position_ned_m = {list(START)}")
    text += f"\n[sitl.home]\nlat0_deg = {HOME.lat0_deg}\nlon0_deg = {HOME.lon0_deg}\nalt0_m = {HOME.alt0_m}\n"
    path = tmp_path / "quad_elsewhere.toml"
    path.write_text(text)
    return str(path)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def connected(pair: Pair):
    """A System on the pair's API link, as the examples make one, once connected."""
    drone = mavsdk.System(port=free_port())  # its own gRPC port: other tests may run beside this one
    await drone.connect(system_address=f"udpin://0.0.0.0:{pair.api_port}")
    async for state in drone.core.connection_state():
        if state.is_connected:
            return drone
    raise AssertionError("connection_state ended before connecting")


def run(coro, timeout_s: float = 60.0):
    return asyncio.run(asyncio.wait_for(coro, timeout_s))


def test_firmware_version_right_after_connecting():
    async def example(pair):
        drone = await connected(pair)
        try:
            version = await drone.info.get_version()
            ident = await drone.info.get_identification()
        finally:
            drone._stop_mavsdk_server()
        return version, ident

    with Pair("quad_x_ppc.toml") as pair:
        version, ident = run(example(pair))
    assert (version.flight_sw_major, version.flight_sw_minor, version.flight_sw_patch) == (0, 1, 0)
    assert version.flight_sw_version_type == mavsdk.info.Version.FlightSoftwareVersionType.RELEASE
    assert ident.legacy_uid == 0x5050434D41560000 + pair.sysid


def test_health_says_position_ok_only_once_it_is(tmp_path):
    """PX4's order: global, local and home position not ok until the GNSS has
    passed its checks for EKF2_REQ_GPS_H of simulated time, then all ok."""

    async def example(pair):
        drone = await connected(pair)
        seen = []
        try:
            async for h in drone.telemetry.health():
                seen.append((time.monotonic(), h.is_global_position_ok, h.is_local_position_ok, h.is_home_position_ok))
                if h.is_global_position_ok and h.is_home_position_ok and h.is_local_position_ok:
                    break
        finally:
            drone._stop_mavsdk_server()
        return seen

    with Pair(quad_config(tmp_path), speed=SPEED) as pair:
        seen = run(example(pair))
    assert seen[-1][1:] == (True, True, True)
    assert seen[0][1:] == (False, False, False), seen[:3]  # the first seconds: no position yet
    # PX4 would not either: the first ok comes after the 10 s check at SPEED, not before
    first_ok = next(t for t, g, _, _ in seen if g)
    assert first_ok - seen[0][0] > 0.5 * 10.0 / SPEED, seen


def test_telemetry_positions_are_where_the_sitl_puts_the_vehicle(tmp_path):
    async def example(pair):
        drone = await connected(pair)
        got = {}

        async def first(name, stream, cond=lambda v: True):
            async for v in stream:
                if cond(v):
                    got[name] = v
                    return

        try:
            async for h in drone.telemetry.health():
                if h.is_global_position_ok:
                    break
            t = drone.telemetry
            await asyncio.gather(
                first("battery", t.battery()),
                first("gps_info", t.gps_info()),
                first("in_air", t.in_air()),
                first("position", t.position()),
                first("home", t.home()),
            )
        finally:
            drone._stop_mavsdk_server()
        return got

    with Pair(quad_config(tmp_path), speed=SPEED) as pair:
        got = run(example(pair))
    lat, lon, alt = HOME.to_global(START)
    pos, home = got["position"], got["home"]
    # the GNSS's 1-sigma noise is 0.3 m horizontally, 0.5 m vertically (sitl/gnss.py defaults)
    assert distance_m(pos.latitude_deg, pos.longitude_deg, lat, lon) < 3 * 0.3, pos
    assert abs(pos.absolute_altitude_m - alt) < 3 * 0.5 and abs(pos.relative_altitude_m) < 0.05, pos
    assert distance_m(home.latitude_deg, home.longitude_deg, lat, lon) < 3 * 0.3, home
    assert got["gps_info"].num_satellites == 10
    assert got["gps_info"].fix_type == mavsdk.telemetry.FixType.FIX_3D
    assert got["in_air"] is False
    bat = got["battery"]
    assert 99.0 <= bat.remaining_percent <= 100.0 and 4 * 3.5 < bat.voltage_v <= 4 * 4.2, bat


def test_the_rig_never_claims_a_position():
    """The paper's attitude rig cannot translate and has no GNSS: no global,
    local or home position, through PX4's 10 s check and beyond."""

    async def example(pair):
        drone = await connected(pair)
        end = time.monotonic() + 12.0 / 4.0
        states = []
        try:
            async for h in drone.telemetry.health():
                states.append((h.is_global_position_ok, h.is_local_position_ok, h.is_home_position_ok))
                if time.monotonic() > end:
                    break
        finally:
            drone._stop_mavsdk_server()
        return states

    with Pair("paper_case1_inverse_law.toml", speed=4.0) as pair:
        states = run(example(pair))
    assert len(states) >= 2 and set(states) == {(False, False, False)}, states


def test_takeoff_and_land_example_takes_off_holds_lands_and_disarms(tmp_path):
    """``takeoff_and_land.py``'s calls in its order: the health wait, ``action.arm()``,
    ``action.takeoff()``, its ten seconds (of simulation, at SPEED), ``action.land()``;
    then, as a user does, until the vehicle disarms itself (COM_DISARM_LAND, 2 s after
    landing). Judged from MAVSDK's telemetry: the flight modes in PX4's order, the height
    held at MIS_TAKEOFF_ALT (2.5 m, PX4's default) over the hold's second half, in air then
    landed, and disarmed."""
    Mode = mavsdk.telemetry.FlightMode

    async def example(pair):
        drone = await connected(pair)
        seen = {"height": [], "mode": [], "in_air": [], "armed": []}

        async def watch(name, stream, value):
            async for v in stream:
                seen[name].append((time.monotonic(), value(v)))

        t = drone.telemetry
        watchers = [
            asyncio.ensure_future(watch("height", t.position(), lambda p: p.relative_altitude_m)),
            asyncio.ensure_future(watch("mode", t.flight_mode(), lambda m: m)),
            asyncio.ensure_future(watch("in_air", t.in_air(), bool)),
            asyncio.ensure_future(watch("armed", t.armed(), bool)),
        ]
        marks = {}
        try:
            async for h in t.health():
                if h.is_global_position_ok and h.is_home_position_ok:
                    break
            await drone.action.arm()
            await drone.action.takeoff()
            marks["takeoff"] = time.monotonic()
            await asyncio.sleep(10.0 / SPEED)
            marks["land"] = time.monotonic()
            await drone.action.land()
            end = time.monotonic() + 40.0
            while time.monotonic() < end and not (seen["armed"] and seen["armed"][-1][1] is False):
                await asyncio.sleep(0.1)
            await asyncio.sleep(0.5)  # the last telemetry after the disarm
        finally:
            for w in watchers:
                w.cancel()
            drone._stop_mavsdk_server()
        return seen, marks

    with Pair(quad_config(tmp_path), speed=SPEED) as pair:
        seen, marks = run(example(pair), timeout_s=100.0)
    modes = [m for _, m in seen["mode"]]
    order = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    hold = [
        h for t, h in seen["height"] if marks["takeoff"] + 0.5 * (marks["land"] - marks["takeoff"]) < t < marks["land"]
    ]
    print(
        f"\ntakeoff_and_land: modes {[m.name for m in order]}; height over the hold's second half "
        f"{min(hold, default=float('nan')):.2f} .. {max(hold, default=float('nan')):.2f} m; "
        f"last height {seen['height'][-1][1]:.2f} m"
    )
    # PX4's sequence for these calls: TAKEOFF, then HOLD once at the altitude, then LAND
    assert [m for m in order if m in (Mode.TAKEOFF, Mode.HOLD, Mode.LAND)][-3:] == [
        Mode.TAKEOFF,
        Mode.HOLD,
        Mode.LAND,
    ], order
    assert len(hold) >= 3 and all(abs(h - 2.5) < 0.3 for h in hold), hold
    assert any(v for _, v in seen["in_air"]) and seen["in_air"][-1][1] is False, seen["in_air"][-5:]
    assert any(v for _, v in seen["armed"]) and seen["armed"][-1][1] is False, seen["armed"][-5:]
    assert abs(seen["height"][-1][1]) < 0.3, seen["height"][-3:]


def test_goto_example_flies_to_the_location_and_holds_there(tmp_path):
    """``goto.py``'s calls: the global-position wait, the home's AMSL altitude from
    ``telemetry.home()``, ``action.arm()``, ``action.takeoff()``, one second, then
    ``action.goto_location(lat, lon, home AMSL + h, 0)``. The example's target is
    near PX4's default home; here it is 24 m north and 10 m west of this config's
    home, 6 m up. Judged from MAVSDK's telemetry: the vehicle reaches it and holds
    it, in HOLD."""
    goal_ned = (START[0] + 24.0, START[1] - 10.0, -6.0)
    lat, lon, _ = HOME.to_global(goal_ned)
    Mode = mavsdk.telemetry.FlightMode

    async def example(pair):
        drone = await connected(pair)
        t = drone.telemetry
        try:
            async for h in t.health():
                if h.is_global_position_ok:
                    break
            async for home in t.home():
                absolute_altitude = home.absolute_altitude_m
                break
            await drone.action.arm()
            await drone.action.takeoff()
            await asyncio.sleep(1.0)
            await drone.action.goto_location(lat, lon, absolute_altitude + 6.0, 0.0)
            track, end = [], time.monotonic() + 45.0
            async for p in t.position():
                track.append(
                    (time.monotonic(), distance_m(p.latitude_deg, p.longitude_deg, lat, lon), p.relative_altitude_m)
                )
                there = [r for r in track if r[1] < 1.0 and abs(r[2] - 6.0) < 0.5]
                if (there and track[-1][0] - there[0][0] > 3.0) or time.monotonic() > end:
                    break  # there for 3 s of wall, or out of time
            mode = await anext(aiter(t.flight_mode()))
        finally:
            drone._stop_mavsdk_server()
        return track, mode

    with Pair(quad_config(tmp_path), speed=SPEED) as pair:
        track, mode = run(example(pair), timeout_s=100.0)
    arrived = next((k for k, r in enumerate(track) if r[1] < 1.0 and abs(r[2] - 6.0) < 0.5), None)
    print(
        f"\ngoto: start {track[0][1]:.1f} m from the goal; arrived after {track[arrived][0] - track[0][0]:.1f} s wall"
        if arrived is not None
        else f"\ngoto: never arrived; closest {min(r[1] for r in track):.1f} m"
    )
    assert track[0][1] > 20.0  # it did have somewhere to go
    assert arrived is not None, track[-5:]
    # held there: every later report within the acceptance radius (PX4's NAV_ACC_RAD is 2 m; the
    # GNSS noise is 0.3 m, 1 sigma) and the height within 0.5 m
    assert all(r[1] < 2.0 and abs(r[2] - 6.0) < 0.5 for r in track[arrived:]), track[arrived:]
    assert mode == Mode.HOLD, mode
