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

The flights those examples go on to make (takeoff, goto, mission, offboard
position) need the position modes; see the closing note of the work.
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
