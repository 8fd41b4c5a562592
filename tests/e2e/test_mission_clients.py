"""Missions and the auto modes flown by real ground clients against the real
quadrotor pair (configs/quad_x_ppc.toml, two processes, UDP), judged from
the SITL's ground truth (DEBUG_FLOAT_ARRAY 'TRUTH', NED metres from the
SITL's origin, where the vehicle starts; waypoints are placed on the Earth
through the SITL's home, PX4's default).

* MAVProxy, headless, driven on its stdin as a person types: ``wp load`` of a
  QGC WPL 110 file (takeoff, three waypoints, land), ``wp list``, the mission
  flown to its landing; then TAKEOFF and LAND; then MAVProxy's own ``takeoff``,
  ``guided`` (DO_REPOSITION) away and RTL back to where it armed. MAVProxy's
  ``mode NAME`` cannot send a mode to any PX4 vehicle (its mode command hands
  pymavlink's PX4 mode table entry, a (base_mode, main, sub) tuple, to
  ``set_mode``, which packs it as a float and fails before anything is sent);
  the test types it, checks that MAVProxy says so and the vehicle is left
  as it was, then types ``long DO_SET_MODE`` with that very table entry: the
  command MAVProxy meant to send (docs/ground-tools.md).
* pymavlink: a mission of four waypoints uploaded with the mission protocol
  (MISSION_COUNT, MISSION_REQUEST_INT, MISSION_ITEM_INT, MISSION_ACK), started
  with MISSION_START, each waypoint passed within its acceptance radius; then
  OFFBOARD with position setpoints, the stream stopped: the setpoint-loss
  failsafe holds position (HOLD) within HOLD_RADIUS_M; pymavlink's own
  ``set_mode("LAND")`` lands it and COM_DISARM_LAND disarms.

Before arming, each waits as a PX4 user does: SYS_STATUS says the GNSS and
the position estimate are present and healthy, and HOME_POSITION has come.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from ppc_mav.autopilot import modes
from ppc_mav.mavlink.wire import TRUTH, TRUTH_COMPONENT
from sitl.geo import MapProjection

from .onboard_metrics import ppc_log, ppc_logs, print_ppc
from .pair import Pair, command

M = mavutil.mavlink
pytestmark = pytest.mark.timeout(300)  # a loaded machine runs the pair below real time
HOME = MapProjection()  #: the SITL's home (PX4's default; quad_x_ppc.toml sets none)
ACCEPT_RADIUS_M = 1.0  #: each waypoint's acceptance radius (MISSION_ITEM param2)
ALT_RAD_M = 0.8  #: NAV_MC_ALT_RAD, PX4's default: the vertical acceptance
HOLD_RADIUS_M = 0.5  #: how far the failsafe's hold may wander from where it began
LANDED_RADIUS_M = 0.5  #: a landing lands this close to where it was asked for
READY = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
NAMES = {v: k for k, v in modes.MODES.items()}
LOST = "Failsafe: offboard setpoints lost, HOLD"
#: one item of MAVProxy's ``wp list``: command frame lat lon alt p1=...
LISTED = re.compile(r"(\d+) (\d+) (-?\d+\.\d+) (-?\d+\.\d+) (-?\d+\.\d+) p1=")


class Flight:
    """The vehicle's telemetry and the SITL's truth, folded into what the tests judge."""

    def __init__(self, conn, sysid: int):
        self.conn = conn
        self.sysid = sysid
        self.foreign = 0  #: messages from other systems (another pair's link may reach this port)
        self.foreign_systems: set[int] = set()
        self.armed = None
        self.mode = None
        self.texts: list[str] = []
        self.ppc_active: list[float] = []
        self.truth = None  #: true NED position, m
        self.now = -math.inf  #: simulation time of the last truth, s
        self.track: list[tuple] = []  #: (t, x, y, z) of the truth while armed
        self.sensors = (0, 0)  #: SYS_STATUS (present, health)
        self.home = None
        self.reached: list[tuple] = []  #: (seq, simulation time, truth position) at each MISSION_ITEM_REACHED
        self.modes: list[str] = []  #: the modes the heartbeats said, in order, each once
        self.acks: list[int] = []  #: MISSION_ACK types
        self.said: list[tuple] = []  #: (simulation time, STATUSTEXT)
        self.params: dict[str, float] = {}  #: PARAM_VALUEs seen

    def pump(self, seconds: float, until=None) -> bool:
        """Read for up to ``seconds`` (wall); True once ``until(self)`` holds (with none: at the end)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.idle()
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            self.see(m)
            if until is not None and until(self):
                return True
        return until is None

    def idle(self) -> None:
        """Called between reads (at least every 50 ms): what a ground program sends on its own clock."""

    def see(self, m) -> None:
        if m.get_srcSystem() != self.sysid:
            self.foreign += 1
            self.foreign_systems.add(m.get_srcSystem())
            return
        kind = m.get_type()
        if kind == "HEARTBEAT" and m.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1:
            self.armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            self.mode = m.custom_mode
            name = NAMES.get(self.mode, str(self.mode))
            if not self.modes or self.modes[-1] != name:
                self.modes.append(name)
        elif kind == "NAMED_VALUE_FLOAT" and m.name == "PPC_ACTIVE" and self.armed:
            self.ppc_active.append(m.value)
        elif kind == "DEBUG_FLOAT_ARRAY" and m.name == "TRUTH" and m.get_srcComponent() == TRUTH_COMPONENT:
            a, b = TRUTH["position"]
            self.truth, self.now = tuple(m.data[a:b]), m.time_usec * 1e-6
            if self.armed:
                self.track.append((self.now, *self.truth))
        elif kind == "SYS_STATUS":
            self.sensors = (m.onboard_control_sensors_present, m.onboard_control_sensors_health)
        elif kind == "HOME_POSITION":
            self.home = m
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.append((m.seq, self.now, self.truth))
        elif kind == "MISSION_ACK":
            self.acks.append(m.type)
        elif kind == "STATUSTEXT":
            self.texts.append(m.text)
            self.said.append((sim_now(self), m.text))
        elif kind == "PARAM_VALUE":
            self.params[m.param_id] = m.param_value

    def position_ready(self) -> bool:
        present, health = self.sensors
        return present & READY == READY and health & READY == READY and self.home is not None

    def in_mode(self, name: str):
        return lambda w: w.mode == modes.MODES[name]

    def disarmed(self) -> bool:
        return self.armed is False

    def track_since(self, t0: float) -> list[tuple]:
        return [p for p in self.track if p[0] >= t0]


def horizontal(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def judge_waypoints(points, reached, track, alt_m: float) -> None:
    """Each waypoint ``points[i]`` (NED north, east; ``alt_m`` above home), mission
    item i + 1, by the truth: where the vehicle was when it said the item was
    reached, and its closest pass while flying that leg (from the previous
    item's REACHED to the next one's)."""
    ends = [r[1] for r in reached] + [math.inf]
    for i, (n, e) in enumerate(points, start=1):
        _, _, there = reached[i]
        leg = [p for p in track if ends[i - 1] <= p[0] <= ends[i + 1]]
        closest = min(math.hypot(x - n, y - e) for _, x, y, _z in leg)
        print(
            f"WP{i} ({n:.0f}, {e:.0f}): at MISSION_ITEM_REACHED {horizontal(there, (n, e)):.3f} m horizontally, "
            f"{abs(there[2] + alt_m):.3f} m vertically; closest pass on its leg {closest:.3f} m"
        )
        assert horizontal(there, (n, e)) <= ACCEPT_RADIUS_M and abs(there[2] + alt_m) <= ALT_RAD_M
        assert closest <= ACCEPT_RADIUS_M


def stayed(w: Flight, point, radius_m: float, seconds: float) -> bool:
    """The truth has been within ``radius_m`` of ``point`` for the last ``seconds`` of simulation."""
    if not w.track or w.track[0][0] > w.now - seconds:
        return False
    for p in reversed(w.track):
        if p[0] < w.now - seconds:
            return True
        if math.dist(p[1:], point) >= radius_m:
            return False
    return True


def sim_now(w: Flight) -> float:
    return w.now


def said_at(w: Flight, text: str) -> float | None:
    """Simulation time at which the vehicle first said ``text``."""
    return next((t for t, s in w.said if s == text), None)


# ---------------------------------------------------------------------- MAVProxy
class Mavproxy:
    """MAVProxy as a person runs it: master on the vehicle's ground link, an
    output for a second program (here the test's watcher), commands typed on
    its stdin; everything it prints is kept."""

    def __init__(self, pair: Pair, workdir: Path, out_port: int):
        exe = Path(sys.executable).with_name("mavproxy.py")
        cmd = [
            sys.executable,
            str(exe),
            f"--master=udpin:127.0.0.1:{pair.gcs_port}",
            f"--out=udpout:127.0.0.1:{out_port}",
            "--nowait",
            "--default-modules=param,arm,mode,cmdlong,wp",
            f"--target-system={pair.sysid}",
            f"--state-basedir={workdir}",
        ]
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=workdir
        )
        self.lines: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line)

    def output(self) -> str:
        return "".join(self.lines)

    def type(self, line: str) -> int:
        """Type ``line``; returns where its output starts in :attr:`lines`."""
        start = len(self.lines)
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return start

    def said(self, text: str, since: int = 0) -> bool:
        return any(text in line for line in self.lines[since:])

    def close(self) -> str:
        try:
            if self.proc.poll() is None:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.flush()
                self.proc.wait(timeout=15)
        except (BrokenPipeError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        self.reader.join(timeout=5)
        return self.output()


def wpl_110(items) -> str:
    """A QGC WPL 110 file: one row per item (seq, current, frame, command,
    param1-4, lat, lon, alt, autocontinue), tab-separated."""
    rows = ["QGC WPL 110"]
    for seq, (frame, cmd, p1, p2, lat, lon, alt) in enumerate(items):
        rows.append(
            "\t".join(
                str(v) for v in (seq, int(seq == 0), frame, cmd, p1, p2, 0, 0, f"{lat:.8f}", f"{lon:.8f}", alt, 1)
            )
        )
    return "\n".join(rows) + "\n"


def test_mavproxy_wp_load_list_mission_to_landing_then_takeoff_land_and_rtl(tmp_path):
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    points = [(5.0, 0.0), (5.0, 5.0), (0.0, 5.0)]  # NED metres from home; 3 m above it
    geo = [HOME.reproject(*p) for p in points]
    items = [(rel, M.MAV_CMD_NAV_TAKEOFF, 0, 0, HOME.lat0_deg, HOME.lon0_deg, 3.0)]
    items += [(rel, M.MAV_CMD_NAV_WAYPOINT, 0, ACCEPT_RADIUS_M, lat, lon, 3.0) for lat, lon in geo]
    items += [(rel, M.MAV_CMD_NAV_LAND, 0, 0, *geo[-1], 0.0)]
    plan = tmp_path / "square.txt"
    plan.write_text(wpl_110(items))
    t_start = time.monotonic()

    with Pair("quad_x_ppc.toml", speed=3.0, extra=["--log-dir", str(tmp_path / "log")]) as pair:
        watcher = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=254, dialect="common")
        out_port = watcher.port.getsockname()[1]
        mp = Mavproxy(pair, tmp_path, out_port)
        w = Flight(watcher, pair.sysid)
        try:
            assert w.pump(40.0, until=lambda w: w.mode is not None and mp.said("Received")), mp.output()
            assert w.pump(40.0, until=Flight.position_ready), (w.sensors, mp.output())

            at = mp.type(f"wp load {plan}")
            assert w.pump(15.0, until=lambda w: mp.said("Loaded 5 waypoints in", at) and w.acks), mp.output()
            assert w.acks and w.acks[-1] == M.MAV_MISSION_ACCEPTED, w.acks
            at = mp.type("wp list")
            assert w.pump(15.0, until=lambda w: mp.said("Saved 5 waypoints", at)), mp.output()
            listed = [m.groups() for line in mp.lines[at:] if (m := LISTED.search(line))]
            print("\nwp list:\n" + "".join(" ".join(r) + "\n" for r in listed), end="")
            assert [int(r[0]) for r in listed] == [i[1] for i in items], listed
            for row, item in zip(listed, items):
                assert abs(float(row[2]) - item[4]) < 2e-7 and abs(float(row[3]) - item[5]) < 2e-7, (row, item)
                assert abs(float(row[4]) - item[6]) < 1e-3, (row, item)

            def set_mode(name: str, until):
                """``mode NAME`` as typed (MAVProxy cannot send it to a PX4 vehicle: checked), then
                the DO_SET_MODE pymavlink's PX4 table holds for NAME, which MAVProxy meant to send."""
                before = w.mode
                at = mp.type(f"mode {name}")
                assert w.pump(5.0, until=lambda w: mp.said("required argument is not a float", at)), mp.output()
                assert w.mode == before  # nothing reached the vehicle
                base, main, sub = mavutil.px4_map[name]
                at = mp.type(f"long DO_SET_MODE {base} {main} {sub}")
                assert w.pump(10.0, until=lambda w: mp.said("DO_SET_MODE: ACCEPTED", at)), mp.output()
                assert w.pump(60.0, until=until), (name, w.modes, w.said)

            def arm():
                mp.type("arm throttle")
                assert w.pump(20.0, until=lambda w: w.armed is True), mp.output()

            # RTL's climb made short (PX4's 60 m would take most of a minute)
            mp.type("param set RTL_RETURN_ALT 4")
            assert w.pump(10.0, until=lambda w: w.params.get("RTL_RETURN_ALT") == 4.0), mp.output()

            # 1. the mission, from the ground: MISSION, then arm
            set_mode("MISSION", until=w.in_mode("AUTO.MISSION"))
            t_arm = time.monotonic()
            arm()
            assert w.pump(150.0, until=Flight.disarmed), (w.reached, w.texts[-5:])
            mission_wall = time.monotonic() - t_arm
            mission_track = list(w.track)
            reached = list(w.reached)

            # 2. TAKEOFF (asked for on the ground, flown at arming), then LAND where it is
            t0 = sim_now(w)
            set_mode("TAKEOFF", until=w.in_mode("AUTO.TAKEOFF"))
            arm()
            assert w.pump(30.0, until=w.in_mode("AUTO.LOITER"))  # PX4 holds when the takeoff is done
            assert w.pump(10.0, until=lambda w: w.truth[2] < -2.3)
            land_at = w.truth
            set_mode("LAND", until=Flight.disarmed)
            land_track = w.track_since(t0)

            # 3. MAVProxy's own ``takeoff 5`` (NAV_TAKEOFF, param7 5 m: AMSL for PX4, below home, so
            # PX4 climbs to MIS_TAKEOFF_ALT and says so), ``guided`` (DO_REPOSITION) to the first
            # home, then RTL: up to RTL_RETURN_ALT, back to home -- where this flight armed (PX4 sets
            # home at arming) --, down
            t0, armed_at = sim_now(w), w.truth
            arm()
            at = mp.type("takeoff 5")
            assert w.pump(10.0, until=lambda w: mp.said("NAV_TAKEOFF: ACCEPTED", at)), mp.output()
            assert w.pump(30.0, until=w.in_mode("AUTO.LOITER"))
            assert "Using minimum takeoff altitude: 2.50 m" in w.texts, w.texts
            mp.type(f"guided {HOME.lat0_deg:.7f} {HOME.lon0_deg:.7f} 2.5")
            assert w.pump(30.0, until=lambda w: horizontal(w.truth, (0.0, 0.0)) < 0.3), w.texts[-5:]
            set_mode("RTL", until=Flight.disarmed)
            rtl_track = w.track_since(t0)
        finally:
            out = mp.close()
            watcher.close()
    wall = time.monotonic() - t_start

    # the mission: each item reached once, in order; each waypoint within its radius, by the truth
    assert [r[0] for r in reached] == [0, 1, 2, 3, 4], reached
    sim = mission_track[-1][0] - mission_track[0][0]
    print(
        f"mission: {sim:.1f} s simulated in {mission_wall:.1f} s wall (speed 3 asked); "
        f"whole test {w.now:.1f} s simulated in {wall:.1f} s wall"
    )
    judge_waypoints(points, reached, mission_track, 3.0)
    top = -min(z for *_, z in mission_track)
    last = mission_track[-1]
    print(f"mission: top {top:.2f} m; landed {horizontal(last[1:], points[-1]):.3f} m from its LAND point")
    assert 2.5 < top < 3.6  # the takeoff item's 3 m
    assert horizontal(last[1:], points[-1]) <= LANDED_RADIUS_M and abs(last[3]) < 0.1
    # TAKEOFF then LAND: up to MIS_TAKEOFF_ALT, down where it was
    top = -min(z for *_, z in land_track)
    down = land_track[-1]
    print(f"TAKEOFF/LAND: top {top:.2f} m; landed {horizontal(down[1:], land_at):.3f} m from where LAND was asked")
    assert 2.2 < top < 2.8 and horizontal(down[1:], land_at) <= LANDED_RADIUS_M and abs(down[3]) < 0.1
    # TAKEOFF, away, then RTL: up to RTL_RETURN_ALT (4 m), back to this flight's home, landed there
    top = -min(z for *_, z in rtl_track)
    down = rtl_track[-1]
    home_ned = HOME.project(w.home.latitude * 1e-7, w.home.longitude * 1e-7)  # the last HOME_POSITION
    away = max(horizontal(p[1:], armed_at) for p in rtl_track)
    print(
        f"TAKEOFF/guided/RTL: {away:.2f} m away at most, top {top:.2f} m; landed {horizontal(down[1:], armed_at):.3f} m"
        f" from where it armed (HOME_POSITION {horizontal(home_ned, armed_at):.3f} m from there)"
    )
    print(f"sysid {w.sysid}; messages from other systems on the link, ignored: {w.foreign} {sorted(w.foreign_systems)}")
    assert horizontal(home_ned, armed_at) < 0.1  # home was set at arming
    assert away > 4.5 and 3.6 < top < 4.5
    assert horizontal(down[1:], armed_at) <= LANDED_RADIUS_M and abs(down[3]) < 0.1
    for mode in ("AUTO.MISSION", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.LAND", "AUTO.RTL"):
        assert mode in w.modes, w.modes
    assert w.texts.count("Landing detected, disarming") == 3, w.texts
    assert not any(t.startswith("PPC fault") for t in w.texts)
    assert w.ppc_active and all(v == 1.0 for v in w.ppc_active)  # the paper's law flew throughout
    assert "Detected vehicle" in out
    # and by the vehicle's own logs, one per arming (mission, takeoff/land, takeoff/RTL), at the control rate
    for k, log in enumerate(ppc_logs(tmp_path / "log", tmp_path / "an", count=3)):
        print_ppc(f"MAVProxy flight {k + 1}", log)
        assert log["ppc_share"] == 1.0, log["ppc_share"]


# ---------------------------------------------------------------------- pymavlink
class Gcs(Flight):
    """pymavlink as a ground station's own program: a heartbeat each second
    and, while :attr:`setpoint` is set, a position setpoint every 50 ms."""

    def __init__(self, conn, sysid: int):
        super().__init__(conn, sysid)
        self.setpoint = None  #: NED position streamed in OFFBOARD, or None
        self.next_hb = self.next_sp = 0.0

    def idle(self) -> None:
        now = time.monotonic()
        if now >= self.next_hb:
            self.next_hb = now + 1.0
            self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if self.setpoint is not None and now >= self.next_sp:
            self.next_sp = now + 0.05
            position_only = 0b110111111000
            x, y, z = self.setpoint
            self.conn.mav.set_position_target_local_ned_send(
                0, self.conn.target_system, 1, M.MAV_FRAME_LOCAL_NED, position_only, x, y, z, 0, 0, 0, 0, 0, 0, 0, 0
            )


def upload(w: Gcs, items) -> list[int]:
    """The mission protocol's upload, ground side: MISSION_COUNT, then each
    MISSION_ITEM_INT the vehicle asks for, until its MISSION_ACK. Returns the
    sequence numbers asked for, in order."""
    conn = w.conn
    conn.mav.mission_count_send(conn.target_system, 1, len(items), M.MAV_MISSION_TYPE_MISSION)
    asked = []
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        w.idle()
        m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=0.1)
        if m is None or m.get_srcSystem() != w.sysid:
            continue
        if m.get_type() == "MISSION_ACK":
            w.acks.append(m.type)
            return asked
        asked.append(m.seq)
        frame, cmd, p1, p2, lat, lon, alt = items[m.seq]
        conn.mav.mission_item_int_send(
            conn.target_system, 1, m.seq, frame, cmd, int(m.seq == 0), 1, p1, p2, 0, math.nan,
            int(round(lat * 1e7)), int(round(lon * 1e7)), alt, M.MAV_MISSION_TYPE_MISSION,
        )  # fmt: skip
    raise AssertionError(f"no MISSION_ACK; asked for {asked}")


def test_pymavlink_four_waypoint_mission_then_offboard_setpoint_loss_holds_position(tmp_path):
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    points = [(6.0, 0.0), (6.0, 6.0), (0.0, 6.0), (0.0, 0.0)]  # NED metres from home; 3 m above it
    items = [(rel, M.MAV_CMD_NAV_TAKEOFF, 0, 0, HOME.lat0_deg, HOME.lon0_deg, 3.0)]
    items += [(rel, M.MAV_CMD_NAV_WAYPOINT, 0, ACCEPT_RADIUS_M, *HOME.reproject(*p), 3.0) for p in points]
    target = (3.0, 3.0, -3.0)  # the OFFBOARD position setpoint, NED
    t_start = time.monotonic()

    # twice real time: the setpoint stream's 50 ms (wall) stays well inside COM_OF_LOSS_T (1 s of simulation)
    with Pair("quad_x_ppc.toml", speed=2.0, extra=["--log-dir", str(tmp_path / "log")]) as pair:
        w = Gcs(pair.connect(), pair.sysid)
        assert w.pump(40.0, until=Flight.position_ready), w.sensors
        asked = upload(w, items)
        assert asked == list(range(len(items))) and w.acks == [M.MAV_MISSION_ACCEPTED], (asked, w.acks)

        acks = command(w.conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED]
        acks = command(w.conn, M.MAV_CMD_MISSION_START, 0, 0)
        assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED]
        t_mission = time.monotonic()
        assert w.pump(120.0, until=lambda w: [r[0] for r in w.reached] == [0, 1, 2, 3, 4]), (w.reached, w.texts)
        mission_wall = time.monotonic() - t_mission
        mission_track = list(w.track)
        reached = list(w.reached)

        # OFFBOARD with position setpoints: stream first, then the mode through pymavlink's own PX4 table
        w.setpoint = target
        assert w.pump(1.0)
        w.conn.set_mode("OFFBOARD")
        assert w.pump(10.0, until=w.in_mode("OFFBOARD")), w.texts[-5:]
        assert w.pump(30.0, until=lambda w: stayed(w, target, 0.1, 1.0)), w.truth  # a second on the setpoint
        w.setpoint = None  # the ground program stops sending
        t_stop = sim_now(w)
        assert w.pump(10.0, until=lambda w: said_at(w, LOST) is not None), w.texts[-5:]
        t_hold = said_at(w, LOST)
        at_hold = next(p[1:] for p in w.track if p[0] >= t_hold)
        assert w.pump(10.0, until=w.in_mode("AUTO.LOITER")), w.texts[-5:]
        assert w.pump(20.0, until=lambda w: sim_now(w) >= t_hold + 5.0)  # five seconds of the hold
        hold = [p[1:] for p in w.track_since(t_hold)]
        before = [p[1:] for p in w.track if t_stop <= p[0] < t_hold]

        w.conn.set_mode("LAND")
        assert w.pump(60.0, until=Flight.disarmed), w.texts[-5:]
        down = w.truth
    wall = time.monotonic() - t_start

    sim = mission_track[-1][0] - mission_track[0][0]
    print(
        f"\nmission: {sim:.1f} s simulated in {mission_wall:.1f} s wall (speed 2 asked); "
        f"whole test {w.now:.1f} s simulated in {wall:.1f} s wall"
    )
    assert [r[0] for r in reached] == [0, 1, 2, 3, 4]
    judge_waypoints(points, reached, mission_track, 3.0)
    # the setpoint held until COM_OF_LOSS_T ran out, then the failsafe's HOLD where it was
    drift_before = max(math.dist(p, target) for p in before)
    wander = max(math.dist(p, at_hold) for p in hold)
    print(
        f"setpoint loss: HOLD {t_hold - t_stop:.2f} s (simulation) after the last setpoint; "
        f"until then {drift_before:.3f} m from the setpoint at most; in 5 s of HOLD {wander:.3f} m from where it "
        f"began at most ({math.dist(at_hold, target):.3f} m from the setpoint); landed {horizontal(down, at_hold):.3f} m"
        " from the hold"
    )
    assert (
        0.9 <= t_hold - t_stop <= 1.2
    )  # COM_OF_LOSS_T (1 s) after the last setpoint (sent up to 0.1 s of simulation before the last truth read)
    assert drift_before < HOLD_RADIUS_M and wander < HOLD_RADIUS_M
    assert horizontal(down, at_hold) <= LANDED_RADIUS_M and abs(down[2]) < 0.1
    assert "Landing detected, disarming" in w.texts
    assert not any(t.startswith("PPC fault") for t in w.texts)
    assert w.ppc_active and all(v == 1.0 for v in w.ppc_active)
    log = ppc_log(tmp_path / "log", tmp_path / "an")  # and by the vehicle's own log, at the control rate
    print_ppc("pymavlink flight", log)
    assert log["ppc_share"] == 1.0, log["ppc_share"]
