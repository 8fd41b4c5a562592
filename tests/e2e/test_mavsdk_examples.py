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

and the flights of ``takeoff_and_land.py``, ``goto.py``, ``offboard_attitude.py``,
``offboard_position_ned.py`` and ``mission.py``, each judged from what MAVSDK's own
telemetry reports and, for the last three, from the vehicle's onboard ULog: the
paper's PPC law flew every control step (``ppc_internals.active``), with
``ppc-mav analyze``'s metrics of the flight printed.
"""

from __future__ import annotations

import asyncio
import math
import socket
import sys
import time
from pathlib import Path

import pytest

from sitl.geo import MapProjection, distance_m

from .onboard_metrics import ppc_log, print_ppc
from .pair import CONFIGS, Pair

pytestmark = pytest.mark.timeout(120)
mavsdk = pytest.importorskip("mavsdk_grpc", reason="the gRPC API: pip install mavsdk-grpc (in the test extra)")

# A home away from PX4's default and a start away from the origin: what the
# client reads must come from the SITL's config, not from a default.
HOME = MapProjection(-35.363262, 149.165237, 584.0)
START = (3.0, -4.0, 0.0)
CLI = [sys.executable, "-m", "ppc_mav.cli"]
SPEED = 2.0  # PX4's 10 s GNSS check (EKF2_REQ_GPS_H) in 5 s of wall time
#: the two long flights (offboard_position_ned: 45 s of setpoints; mission: about 40 s) at four
#: times real time; every wait in them is on the vehicle's clock (Flight.sleep), so a machine
#: too loaded to keep this pace makes them slower, not different
LONG_SPEED = 4.0
ATT_TOL_DEG = 2.0  # offboard_attitude: roll and pitch within this of the setpoint, a second after it
POS_TOL_M = 0.5  # offboard_position_ned: within this of each setpoint at the end of its time
YAW_TOL_DEG = 3.0  # ... and its heading within this of the setpoint's yaw
MISSION_SCALE = 0.5  # mission: the example's distances from home, scaled
MISSION_ALT_M = 10.0  # ... and its altitude (the example's is 25 m)
WP_TOL_M = 1.0  # mission: the track passes within this of each waypoint, and lands within it of the launch point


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


class Flight:
    """What MAVSDK's telemetry reports through a flight, each report stamped with
    the vehicle's clock: the time of its last attitude report (ATTITUDE_QUATERNION's
    time_boot_ms, the simulation clock). The examples wait in seconds of a real-time
    PX4 SITL; :meth:`sleep` waits as long on this clock, so a loaded machine, which
    slows the lockstep pair below SPEED, does not shorten what the vehicle flies."""

    def __init__(self, drone):
        self.now: float | None = None
        self.seen: dict[str, list] = {"att": []}
        t = drone.telemetry
        self.tasks = [asyncio.ensure_future(self._clock(t.attitude_euler()))]

    async def _clock(self, stream):
        async for e in stream:
            self.now = e.timestamp_us * 1e-6
            self.seen["att"].append((self.now, (e.roll_deg, e.pitch_deg, e.yaw_deg)))

    def watch(self, name: str, stream, value=lambda v: v):
        self.seen[name] = []

        async def loop():
            async for v in stream:
                if self.now is not None:
                    self.seen[name].append((self.now, value(v)))

        self.tasks.append(asyncio.ensure_future(loop()))

    async def sleep(self, seconds: float) -> float:
        """``seconds`` of the vehicle's clock; returns the time it ends at."""
        while self.now is None:
            await asyncio.sleep(0.02)
        end = self.now + seconds
        while self.now < end:
            await asyncio.sleep(0.02)
        return self.now

    async def until(self, cond, seconds: float) -> bool:
        """Until ``cond()`` or ``seconds`` of the vehicle's clock."""
        while self.now is None:
            await asyncio.sleep(0.02)
        end = self.now + seconds
        while self.now < end:
            if cond():
                return True
            await asyncio.sleep(0.05)
        return cond()

    def last(self, name: str):
        return self.seen[name][-1][1] if self.seen[name] else None

    def order(self, name: str) -> list:
        """The values of ``name`` in the order they came, repeats folded."""
        values = [v for _, v in self.seen[name]]
        return [v for i, v in enumerate(values) if i == 0 or v != values[i - 1]]

    def between(self, name: str, t0: float, t1: float) -> list:
        """What came from ``t0`` until (not at) ``t1``: a report stamped ``t1`` may be
        the answer to what the example did at ``t1``."""
        return [v for t, v in self.seen[name] if t0 <= t < t1]

    def over(self, name: str, t0: float, t1: float) -> set:
        """The values ``name`` had from ``t0`` to ``t1``: the one reported last
        before ``t0`` and those reported in between (for a state like the mode)."""
        before = [v for t, v in self.seen[name] if t < t0]
        return set(before[-1:] + self.between(name, t0, t1))

    def stop(self):
        for task in self.tasks:
            task.cancel()


async def wait_for_position_estimate(drone):
    """The examples' wait: ``telemetry.health()`` until global and home position are ok."""
    async for h in drone.telemetry.health():
        if h.is_global_position_ok and h.is_home_position_ok:
            return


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
    ``action.takeoff()``, its ten seconds (of the vehicle's clock), ``action.land()``;
    then, as a user does, until the vehicle disarms itself (COM_DISARM_LAND, 2 s after
    landing). Judged from MAVSDK's telemetry: the flight modes in PX4's order, the height
    held at MIS_TAKEOFF_ALT (2.5 m, PX4's default) over the hold's second half, in air then
    landed, and disarmed."""
    Mode = mavsdk.telemetry.FlightMode

    async def example(pair):
        drone = await connected(pair)
        t = drone.telemetry
        f = Flight(drone)
        f.watch("height", t.position(), lambda p: p.relative_altitude_m)
        f.watch("mode", t.flight_mode())
        f.watch("in_air", t.in_air(), bool)
        f.watch("armed", t.armed(), bool)
        marks = {}
        try:
            await wait_for_position_estimate(drone)
            await drone.action.arm()
            await drone.action.takeoff()
            marks["takeoff"] = f.now
            marks["land"] = await f.sleep(10.0)
            await drone.action.land()
            await f.until(lambda: f.last("armed") is False, 40.0)
            await f.sleep(0.5)  # the last telemetry after the disarm
        finally:
            f.stop()
            drone._stop_mavsdk_server()
        return f, marks

    with Pair(quad_config(tmp_path), speed=SPEED) as pair:
        f, marks = run(example(pair), timeout_s=100.0)
    seen = f.seen
    order = f.order("mode")
    hold = f.between("height", marks["takeoff"] + 0.5 * (marks["land"] - marks["takeoff"]), marks["land"])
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


def test_offboard_attitude_example_reaches_each_attitude_then_holds_and_lands(tmp_path):
    """``offboard_attitude.py``'s calls: the health wait, ``action.arm()``, an attitude
    setpoint at zero thrust, ``offboard.start()``, then four setpoints of two seconds each
    (level at 70 % thrust, roll +30 deg and -30 deg at 60 %, level at 60 %),
    ``offboard.stop()`` and ``action.land()``. Judged from MAVSDK's telemetry: the vehicle
    climbs at 70 %, over the second half of each setpoint's two seconds roll and pitch are
    within ATT_TOL_DEG of it, in OFFBOARD; the stop leaves OFFBOARD for HOLD, as PX4 does,
    and the land descends in LAND. From the onboard log: the paper's law flew every step."""
    Mode = mavsdk.telemetry.FlightMode
    Attitude = mavsdk.offboard.Attitude
    setpoints = [(0.0, 0.7), (30.0, 0.6), (-30.0, 0.6), (0.0, 0.6)]  # (roll deg, thrust)

    async def example(pair):
        drone = await connected(pair)
        f = Flight(drone)
        f.watch("mode", drone.telemetry.flight_mode())
        f.watch("height", drone.telemetry.position(), lambda p: p.relative_altitude_m)
        marks = []
        try:
            await wait_for_position_estimate(drone)
            await drone.action.arm()
            await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
            await drone.offboard.start()
            for roll, thrust in setpoints:
                await drone.offboard.set_attitude(Attitude(roll, 0.0, 0.0, thrust))
                t0 = f.now
                marks.append((roll, t0, await f.sleep(2.0)))
            await drone.offboard.stop()
            t_stop = f.now
            await drone.action.land()
            t_land = f.now
            await f.sleep(3.0)  # the example ends here; the descent has begun
        finally:
            f.stop()
            drone._stop_mavsdk_server()
        return f, marks, t_stop, t_land

    with Pair(quad_config(tmp_path), speed=SPEED, extra=["--log-dir", str(tmp_path / "log")]) as pair:
        wall = time.monotonic()
        f, marks, t_stop, t_land = run(example(pair), timeout_s=100.0)
        wall = time.monotonic() - wall
    log = ppc_log(tmp_path / "log", tmp_path / "an")
    order = f.order("mode")
    print(f"\noffboard_attitude: {wall:.1f} s wall; modes {[m.name for m in order]}")
    errors = []
    for roll, t0, t1 in marks:
        att = f.between("att", t0 + 0.5 * (t1 - t0), t1)
        modes = f.over("mode", t0 + 0.5 * (t1 - t0), t1)
        worst = max(max(abs(r - roll), abs(p)) for r, p, _ in att)
        errors.append((roll, len(att), worst, modes))
        print(f"  roll setpoint {roll:+5.1f} deg: {len(att)} reports over the second half, worst error {worst:.2f} deg")
    up = f.between("height", marks[0][1], marks[0][2])
    descent = f.between("height", t_land, math.inf)
    print(
        f"  height {up[0]:.2f} -> {up[-1]:.2f} m at 70 % thrust; after the land {descent[0]:.2f} -> {max(descent):.2f} -> {descent[-1]:.2f} m"
    )
    print_ppc("offboard_attitude", log)
    for roll, n, worst, modes in errors:
        assert n >= 3 and worst < ATT_TOL_DEG and modes == {Mode.OFFBOARD}, (roll, n, worst, modes)
    assert up[-1] - up[0] > 1.0, up  # 70 % is well above the hover thrust: it climbs
    assert order[-3:] == [Mode.OFFBOARD, Mode.HOLD, Mode.LAND], order
    assert Mode.HOLD in f.over("mode", t_stop, t_land + 1.0)
    # LAND descends: it first brakes the climb the last setpoint left it in (the height can still
    # rise after the command), then comes down, so the descent is measured from the highest point
    assert descent[-1] < max(descent) - 0.5, descent
    assert log["ppc_share"] == 1.0, log["ppc_share"]


@pytest.mark.timeout(240)  # under load the lockstep pair runs slower than LONG_SPEED
def test_offboard_position_ned_example_reaches_each_position_and_heading(tmp_path):
    """``offboard_position_ned.py``'s calls: the health wait, ``action.arm()``, a
    position setpoint at the origin, ``offboard.start()``, then four NED position and
    yaw setpoints held 10, 10, 15 and 10 s (up 5 m; 5 m north facing east; 10 m east;
    back south to the ground facing south), ``offboard.stop()``. Judged from MAVSDK's
    telemetry (``position_velocity_ned``, the local frame the setpoints are in): at the
    end of each setpoint's time the vehicle is within POS_TOL_M of it and its heading
    within YAW_TOL_DEG, in OFFBOARD throughout; the stop leaves OFFBOARD for HOLD."""
    Mode = mavsdk.telemetry.FlightMode
    PositionNedYaw = mavsdk.offboard.PositionNedYaw
    setpoints = [((0.0, 0.0, -5.0), 0.0, 10.0), ((5.0, 0.0, -5.0), 90.0, 10.0)]
    setpoints += [((5.0, 10.0, -5.0), 90.0, 15.0), ((0.0, 10.0, 0.0), 180.0, 10.0)]

    async def example(pair):
        drone = await connected(pair)
        f = Flight(drone)
        f.watch("mode", drone.telemetry.flight_mode())
        f.watch(
            "ned",
            drone.telemetry.position_velocity_ned(),
            lambda p: (p.position.north_m, p.position.east_m, p.position.down_m),
        )
        marks = []
        try:
            await wait_for_position_estimate(drone)
            start = f.last("ned")
            await drone.action.arm()
            await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
            await drone.offboard.start()
            for ned, yaw, seconds in setpoints:
                await drone.offboard.set_position_ned(PositionNedYaw(*ned, yaw))
                t0 = f.now
                marks.append((ned, yaw, t0, await f.sleep(seconds)))
            await drone.offboard.stop()
            t_stop = f.now
            await f.sleep(1.0)
        finally:
            f.stop()
            drone._stop_mavsdk_server()
        return f, marks, start, t_stop

    with Pair(quad_config(tmp_path), speed=LONG_SPEED, extra=["--log-dir", str(tmp_path / "log")]) as pair:
        wall = time.monotonic()
        f, marks, start, t_stop = run(example(pair), timeout_s=150.0)
        wall = time.monotonic() - wall
    log = ppc_log(tmp_path / "log", tmp_path / "an")
    order = f.order("mode")
    print(f"\noffboard_position_ned: {wall:.1f} s wall; start {start}; modes {[m.name for m in order]}")
    ends = []
    for ned, yaw, t0, t1 in marks:
        p = f.between("ned", t1 - 0.5, t1)[-1]
        heading = f.between("att", t1 - 0.5, t1)[-1][2]
        miss = math.dist(p, ned)
        dyaw = abs((heading - yaw + 180.0) % 360.0 - 180.0)
        ends.append((ned, miss, dyaw, f.over("mode", t0 + 1.0, t1)))
        print(
            f"  setpoint {ned} yaw {yaw:5.1f}: at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}), {miss:.2f} m off, "
            f"heading {heading:6.1f} deg ({dyaw:.1f} off)"
        )
    print_ppc("offboard_position_ned", log)
    for ned, miss, dyaw, modes in ends:
        assert miss < POS_TOL_M and dyaw < YAW_TOL_DEG and modes == {Mode.OFFBOARD}, (ned, miss, dyaw, modes)
    assert order[-2:] == [Mode.OFFBOARD, Mode.HOLD], order
    assert log["ppc_share"] == 1.0, log["ppc_share"]


@pytest.mark.timeout(240)  # under load the lockstep pair runs slower than LONG_SPEED
def test_mission_example_flies_its_waypoints_returns_and_lands(tmp_path):
    """``mission.py``'s calls: three fly-through waypoints at 10 m/s,
    ``mission.set_return_to_launch_after_mission(True)``, ``mission.upload_mission()``,
    the health wait, ``action.arm()``, ``mission.start_mission()``, then
    ``telemetry.in_air()`` until it has been in the air and is no longer. The example's
    waypoints lie 33 to 45 m from PX4's default home at 25 m; here they lie at the same
    bearings from this config's home at MISSION_SCALE of those distances, at 10 m, and
    RTL_RETURN_ALT / RTL_DESCEND_ALT are set to that altitude first (PX4's 60 m and 30 m
    would take a minute more), so the flight is about 45 s of simulation. Judged from
    MAVSDK's telemetry: the mission progress runs to its end, the track passes within
    WP_TOL_M of each waypoint in order at its altitude, then the RTL item brings the
    vehicle back: it lands within WP_TOL_M of where it took off, and disarms."""
    Mode = mavsdk.telemetry.FlightMode
    MissionItem = mavsdk.mission.MissionItem
    example_waypoints = [
        (47.398039859999997, 8.5455725400000002),
        (47.398036222362471, 8.5450146439425509),
        (47.397825620791885, 8.5450092830163271),
    ]
    px4_home = MapProjection()
    goals = []
    for lat, lon in example_waypoints:
        n, e = px4_home.project(lat, lon)
        goals.append((START[0] + MISSION_SCALE * n, START[1] + MISSION_SCALE * e, -MISSION_ALT_M))
    nan = float("nan")
    items = [
        MissionItem(
            *HOME.to_global(g)[:2],
            MISSION_ALT_M,
            10.0,
            True,
            nan,
            nan,
            MissionItem.CameraAction.NONE,
            nan,
            nan,
            nan,
            nan,
            nan,
            MissionItem.VehicleAction.NONE,
        )
        for g in goals
    ]

    async def example(pair):
        drone = await connected(pair)
        f = Flight(drone)
        f.watch("mode", drone.telemetry.flight_mode())
        f.watch("progress", drone.mission.mission_progress(), lambda m: (m.current, m.total))
        f.watch("pos", drone.telemetry.position(), lambda p: (p.latitude_deg, p.longitude_deg, p.relative_altitude_m))
        f.watch("armed", drone.telemetry.armed(), bool)
        try:
            for name in ("RTL_RETURN_ALT", "RTL_DESCEND_ALT"):
                await drone.param.set_param_float(name, MISSION_ALT_M)
            await drone.mission.set_return_to_launch_after_mission(True)
            await drone.mission.upload_mission(mavsdk.mission.MissionPlan(items))
            await wait_for_position_estimate(drone)
            await drone.action.arm()
            await drone.mission.start_mission()
            t_start = f.now
            was_in_air = False
            async for in_air in drone.telemetry.in_air():
                was_in_air = was_in_air or in_air
                if (was_in_air and not in_air) or f.now > t_start + 120.0:
                    break
            t_landed = f.now
            await f.until(lambda: f.last("armed") is False, 5.0)  # COM_DISARM_LAND, 2 s
        finally:
            f.stop()
            drone._stop_mavsdk_server()
        return f, t_start, t_landed

    with Pair(quad_config(tmp_path), speed=LONG_SPEED, extra=["--log-dir", str(tmp_path / "log")]) as pair:
        wall = time.monotonic()
        f, t_start, t_landed = run(example(pair), timeout_s=150.0)
        wall = time.monotonic() - wall
    log = ppc_log(tmp_path / "log", tmp_path / "an")
    order = f.order("mode")
    progress = f.order("progress")
    track = f.between("pos", t_start, math.inf)
    print(
        f"\nmission: {wall:.1f} s wall, {t_landed - t_start:.1f} s of simulation from the start to landing; "
        f"modes {[m.name for m in order]}; progress {progress}"
    )
    k, passes = 0, []
    for g in goals:
        lat, lon, _ = HOME.to_global(g)
        d = [(distance_m(p[0], p[1], lat, lon), abs(p[2] - MISSION_ALT_M), i) for i, p in enumerate(track)]
        d = [x for x in d if x[2] >= k]
        closest = min(d)
        k = closest[2]
        passes.append(closest[:2])
        print(f"  waypoint {g[:2]}: closest {closest[0]:.2f} m, at {closest[1]:.2f} m from its altitude")
    launch = HOME.to_global(START)
    landed_off = distance_m(track[-1][0], track[-1][1], launch[0], launch[1])
    print(f"  landed {landed_off:.2f} m from the launch point, height {track[-1][2]:.2f} m")
    print_ppc("mission", log)
    assert progress[-1] == (len(items), len(items)), progress
    assert [c for c, _ in progress] == sorted({c for c, _ in progress}), progress  # in order, none skipped back
    assert all(dist < WP_TOL_M and dz < 1.0 for dist, dz in passes), passes
    # the RTL is the mission's last item (NAV_RETURN_TO_LAUNCH), flown in AUTO.MISSION to the end
    assert order[-1] == Mode.MISSION and Mode.MISSION in order, order
    assert landed_off < WP_TOL_M and abs(track[-1][2]) < 0.3, track[-3:]
    assert f.last("armed") is False
    assert log["ppc_share"] == 1.0, log["ppc_share"]
