"""Whether a takeoff-mission-landing flight flew what it claims, from its .tlog alone.

The vehicle's own account of where it was (LOCAL_POSITION_NED, at its
stream rate on the ground link; GLOBAL_POSITION_INT besides), where home is
(HOME_POSITION: latitude, longitude and home's place in the local frame, so
the mission's global waypoints land in the same frame as the positions),
what it reported reached (MISSION_ITEM_REACHED), its landed state
(EXTENDED_SYS_STATE) and whether the paper's law was the one flying
(NAMED_VALUE_FLOAT ``PPC_ACTIVE`` while armed) is read by :func:`read_track`;
:func:`judge` holds it against the flight's claims:

* it took off to MIS_TAKEOFF_ALT: the height above home at the end of
  AUTO.TAKEOFF and when the mission started within NAV_MC_ALT_RAD of it,
  and never above that band before;
* it passed each waypoint, in order, within the item's acceptance radius
  horizontally and NAV_MC_ALT_RAD vertically (the navigator's own test),
  in the logged positions, and reported each reached;
* it landed and disarmed: disarmed in AUTO.LAND, on the ground (landed state
  ON_GROUND, the last height within :data:`LANDED_HEIGHT_M` of home's);
* the PPC law flew throughout (every ``PPC_ACTIVE`` sample while armed is 1);
* it flew the modes it was meant to, with no failsafe, fallback or error
  (:mod:`ppc_mav.analysis.events`).

Times are the simulation clock (``time_boot_ms``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from sitl.geo import MapProjection

from ..autopilot.topics import MissionItem
from .events import FlightEvents, autopilot_messages, check_flew

M = mavutil.mavlink
ARMED_FLAG = M.MAV_MODE_FLAG_SAFETY_ARMED
#: landed: the last logged height within this of home's (the quadrotor rests on the ground it armed on)
LANDED_HEIGHT_M = 0.1


@dataclass
class Track:
    """What the log says of the flight's path (local NED, m; times s of simulation)."""

    t: np.ndarray  #: (N,) LOCAL_POSITION_NED times
    ned: np.ndarray  #: (N, 3) LOCAL_POSITION_NED positions
    home: tuple[float, float, float, float, float, float] | None  #: lat, lon, alt (AMSL), x, y, z (local), last logged
    reached: list[tuple[float | None, int]] = field(default_factory=list)  #: (t, seq) of MISSION_ITEM_REACHED
    landed_states: list[tuple[float | None, int]] = field(default_factory=list)  #: (t, MAV_LANDED_STATE)
    ppc_active: list[float] = field(default_factory=list)  #: PPC_ACTIVE values logged while armed
    global_positions: int = 0  #: GLOBAL_POSITION_INT messages

    def local_of(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """A point's (north, east) in the local frame, through home's coordinates in both."""
        lat0, lon0, _, x0, y0, _ = self.home
        n, e = MapProjection(lat0, lon0).project(lat_deg, lon_deg)
        return x0 + n, y0 + e

    def height(self) -> np.ndarray:
        """Height above home, m, per position sample."""
        return self.home[5] - self.ned[:, 2]


def read_track(path: str | Path) -> Track:
    t_list, ned, home = [], [], None
    track = Track(np.zeros(0), np.zeros((0, 3)), None)
    now = None
    armed = False
    for m in autopilot_messages(path):
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            now = m.time_boot_ms * 1e-3
            t_list.append(now)
            ned.append((m.x, m.y, m.z))
        elif kind == "ATTITUDE":
            now = m.time_boot_ms * 1e-3
        elif kind == "GLOBAL_POSITION_INT":
            track.global_positions += 1
        elif kind == "HOME_POSITION":
            home = (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3, m.x, m.y, m.z)
        elif kind == "HEARTBEAT" and m.autopilot != M.MAV_AUTOPILOT_INVALID:
            armed = bool(m.base_mode & ARMED_FLAG)
        elif kind == "MISSION_ITEM_REACHED":
            track.reached.append((now, int(m.seq)))
        elif kind == "EXTENDED_SYS_STATE":
            track.landed_states.append((now, int(m.landed_state)))
        elif kind == "NAMED_VALUE_FLOAT" and m.name == "PPC_ACTIVE" and armed:
            track.ppc_active.append(float(m.value))
    track.t = np.array(t_list, dtype=float)
    track.ned = np.array(ned, dtype=float).reshape(-1, 3)
    track.home = home
    return track


def phases(events: FlightEvents) -> dict[str, tuple[float, float]]:
    """(start, end) in simulation time of each armed mode's first run; the last ends at +inf."""
    out: dict[str, tuple[float, float]] = {}
    changes = events.modes
    for k, (t, armed, mode) in enumerate(changes):
        if not armed or mode in out or t is None:
            continue
        end = changes[k + 1][0] if k + 1 < len(changes) and changes[k + 1][0] is not None else math.inf
        out[mode] = (t, end)
    return out


@dataclass
class Verdict:
    lines: list[str]  #: the judgement for a person, one claim a line
    problems: list[str]  #: what does not hold; empty when the flight flew what it claims
    waypoints: list[dict]  #: per waypoint: local target, closest approach, when passed

    def as_dict(self) -> dict:
        return {"lines": self.lines, "problems": self.problems, "waypoints": self.waypoints}


def judge(
    track: Track,
    events: FlightEvents,
    items: list[MissionItem],
    takeoff_alt_m: float,
    alt_rad_m: float,
    expected_modes: list[str],
) -> Verdict:
    """Hold ``track`` and ``events`` to the claims in the module docstring; ``items``
    are the waypoints uploaded (NAV_WAYPOINT, altitude above home, acceptance radius
    in param2), ``takeoff_alt_m`` and ``alt_rad_m`` the vehicle's MIS_TAKEOFF_ALT and
    NAV_MC_ALT_RAD."""
    lines: list[str] = []
    problems: list[str] = []
    flew = check_flew(events, expected_modes)
    if flew:
        problems.append(flew)
    if track.home is None or len(track.t) == 0:
        problems.append("no HOME_POSITION or no LOCAL_POSITION_NED in the log: nothing to judge the path by")
        return Verdict(lines, problems, [])
    t, h = track.t, track.height()
    ph = phases(events)

    # the takeoff
    if "AUTO.TAKEOFF" in ph:
        t0, t1 = ph["AUTO.TAKEOFF"]
        sel = (t >= t0) & (t <= t1)
        end = float(h[sel][-1]) if sel.any() else math.nan
        before_mission = t < ph.get("AUTO.MISSION", (math.inf,))[0]
        held = float(h[before_mission][-1]) if before_mission.any() else math.nan
        top = float(np.max(h[before_mission])) if before_mission.any() else math.nan
        lines.append(
            f"takeoff: {end:.2f} m above home when AUTO.TAKEOFF ended at t = {t1:.2f} s, {held:.2f} m when the "
            f"mission started, at most {top:.2f} m (MIS_TAKEOFF_ALT {takeoff_alt_m:g} m, +-{alt_rad_m:g} m "
            "NAV_MC_ALT_RAD)"
        )
        for what, value in (("the takeoff ended", end), ("the mission started", held)):
            if not abs(value - takeoff_alt_m) <= alt_rad_m:
                problems.append(f"{what} at {value:.2f} m above home, not at MIS_TAKEOFF_ALT {takeoff_alt_m:g} m")
        if not top <= takeoff_alt_m + alt_rad_m:
            problems.append(f"it climbed to {top:.2f} m before the mission, above MIS_TAKEOFF_ALT {takeoff_alt_m:g} m")
    else:
        problems.append("it never flew AUTO.TAKEOFF armed")

    # the waypoints, in order, within the mission
    m0, m1 = ph.get("AUTO.MISSION", (t[0], t[-1]))
    in_mission = (t >= m0) & (t <= m1)
    reached = {seq for _, seq in track.reached}
    start = 0
    report = []
    for item in items:
        n, e = track.local_of(item.lat_deg, item.lon_deg)
        radius = item.param2
        d = np.hypot(track.ned[:, 0] - n, track.ned[:, 1] - e)
        dz = np.abs(h - item.alt_m)
        inside = in_mission & (d <= radius) & (dz <= alt_rad_m)
        inside[:start] = False
        later = np.flatnonzero(inside)
        closest = int(np.argmin(np.where(in_mission, d, np.inf))) if in_mission.any() else None
        entry = {
            "seq": item.seq,
            "north_m": n,
            "east_m": e,
            "alt_m": item.alt_m,
            "radius_m": radius,
            "closest_m": float(d[closest]) if closest is not None else None,
            "passed_t_s": float(t[later[0]]) if later.size else None,
            "reported_reached": item.seq in reached,
        }
        report.append(entry)
        where = f"waypoint {item.seq} ({n:.1f} N, {e:.1f} E, {item.alt_m:g} m)"
        if later.size:
            start = int(later[0])
            lines.append(
                f"{where}: passed at t = {t[start]:.2f} s, {d[start]:.2f} m from it, closest {entry['closest_m']:.2f} m "
                f"(acceptance radius {radius:g} m)"
            )
        else:
            got = "never in the mission" if closest is None else f"closest {d[closest]:.2f} m, {dz[closest]:.2f} m off"
            problems.append(f"{where} not passed within {radius:g} m and {alt_rad_m:g} m after the one before: {got}")
        if item.seq not in reached:
            problems.append(f"the vehicle never reported {where} reached (MISSION_ITEM_REACHED)")

    # the landing and the disarm
    last_armed = events.modes[-1] if events.modes else (None, True, "")
    states = track.landed_states
    on_ground = bool(states) and states[-1][1] == M.MAV_LANDED_STATE_ON_GROUND
    lines.append(
        f"landing: {'disarmed' if not last_armed[1] else 'still armed'} in {last_armed[2] or 'no mode'} at "
        f"t = {last_armed[0] if last_armed[0] is not None else math.nan:.2f} s, {float(h[-1]):.2f} m above home, "
        f"landed state {'ON_GROUND' if on_ground else (states[-1][1] if states else 'never sent')}"
    )
    if last_armed[1] or last_armed[2] != "AUTO.LAND":
        problems.append("it did not end disarmed in AUTO.LAND")
    if not abs(float(h[-1])) <= LANDED_HEIGHT_M:
        problems.append(f"it ended {float(h[-1]):.2f} m above home, not on the ground")
    if not on_ground:
        problems.append("its last landed state is not ON_GROUND")

    # the paper's law
    active = np.array(track.ppc_active)
    lines.append(f"PPC law: active in {int(np.sum(active == 1.0))} of {active.size} PPC_ACTIVE samples while armed")
    if active.size == 0 or not np.all(active == 1.0):
        problems.append("the PPC law was not engaged throughout (PPC_ACTIVE)")
    return Verdict(lines, problems, report)
