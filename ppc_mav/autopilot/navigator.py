"""The navigator: takeoff, land, return, hold and missions as trajectory setpoints.

After PX4's ``navigator`` module (mission, takeoff, land, rtl, loiter) and the
"auto" flight tasks that turn its waypoints into setpoints. Sans-I/O: every
call carries ``now`` (simulation time, s) and the local position record; the
output is a :class:`~.topics.TrajectorySetpoint` for the position controller.
Events (an item reached, the mission finished, the vehicle landed) are pulled
with :meth:`Navigator.take_events`.

Between two points the setpoint runs along the straight line (:class:`Line`)
with a trapezoidal speed profile: it accelerates at MPC_ACC_HOR, cruises at
MPC_XY_CRUISE (horizontal) and MPC_Z_V_AUTO_UP / MPC_Z_V_AUTO_DN (vertical),
brakes to stop on the target, and waits for the vehicle when it falls more
than MPC_XY_ERR_MAX behind (PX4's "time stretch"). Its acceleration goes to
the position controller as a feed-forward. PX4's own trajectory is
jerk-limited (MPC_JERK_AUTO) and cuts corners at waypoints; this one steps its
acceleration between +-MPC_ACC_HOR and 0 (so the tilt setpoint jumps; the
attitude reference filter smooths it) and stops its setpoint on each waypoint.
Rate-limiting only the feed-forward to the jerk limit was tried and made the
tracking worse (the feed-forward then lags the profile it belongs to).

Behaviours (PX4's, simplified where said):

* **takeoff**: climb vertically above the current point at MPC_TKO_SPEED to
  MIS_TAKEOFF_ALT above home (or the altitude asked), then hold there.
* **land**: hold the horizontal position and descend, at MPC_Z_V_AUTO_DN
  above MPC_LAND_ALT1, blending down to MPC_LAND_SPEED at MPC_LAND_ALT2 and
  below (heights above home); done when the land detector says landed.
* **RTL**: climb to RTL_RETURN_ALT above home (or stay higher), fly home,
  descend to RTL_DESCEND_ALT, wait RTL_LAND_DELAY (-1: hold there), land.
  PX4's return cone (RTL_CONE_ANG) and rally points are not modelled.
* **loiter / reposition**: hold a point (the current one by default).
* **mission**: fly the items in order (:class:`MissionItem`, see
  :data:`SUPPORTED_COMMANDS`): waypoints with their acceptance radius
  (param2, else NAV_ACC_RAD) and NAV_MC_ALT_RAD vertically, hold time
  (param1); takeoff; land; RTL; loiter time; loiter unlimited; change speed.
  After the last item it holds position (PX4 does the same unless the
  mission ends with a landing or RTL).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.geo import PX4_HOME_ALT_M, PX4_HOME_LAT_DEG, PX4_HOME_LON_DEG, MapProjection

from .topics import (
    NAN,
    HomePosition,
    MissionItem,
    MissionResult,
    TrajectorySetpoint,
    VehicleLocalPosition,
)

M = mavlink
NAV_WAYPOINT = M.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = M.MAV_CMD_NAV_LOITER_UNLIM
NAV_LOITER_TIME = M.MAV_CMD_NAV_LOITER_TIME
NAV_RETURN_TO_LAUNCH = M.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LAND = M.MAV_CMD_NAV_LAND
NAV_TAKEOFF = M.MAV_CMD_NAV_TAKEOFF
DO_CHANGE_SPEED = M.MAV_CMD_DO_CHANGE_SPEED
#: the mission items this navigator flies; the mission protocol refuses others
SUPPORTED_COMMANDS = frozenset(
    {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED}
)
#: frames a mission item's position may be in (PX4 takes global frames only in missions)
GLOBAL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
MISSION_FRAME = M.MAV_FRAME_MISSION


@dataclass(frozen=True)
class NavigatorParams:
    """Defaults are PX4's (navigator and mc_pos_control parameter files)."""

    takeoff_alt_m: float = field(default=2.5, metadata={"px4": "MIS_TAKEOFF_ALT"})
    acc_rad_m: float = field(default=10.0, metadata={"px4": "NAV_ACC_RAD"})
    mc_alt_rad_m: float = field(default=0.8, metadata={"px4": "NAV_MC_ALT_RAD"})
    rtl_return_alt_m: float = field(default=60.0, metadata={"px4": "RTL_RETURN_ALT"})
    rtl_descend_alt_m: float = field(default=30.0, metadata={"px4": "RTL_DESCEND_ALT"})
    rtl_land_delay_s: float = field(default=0.0, metadata={"px4": "RTL_LAND_DELAY"})
    tko_speed_m_s: float = field(default=1.5, metadata={"px4": "MPC_TKO_SPEED"})
    land_speed_m_s: float = field(default=0.7, metadata={"px4": "MPC_LAND_SPEED"})
    land_alt1_m: float = field(default=10.0, metadata={"px4": "MPC_LAND_ALT1"})
    land_alt2_m: float = field(default=5.0, metadata={"px4": "MPC_LAND_ALT2"})
    xy_cruise_m_s: float = field(default=5.0, metadata={"px4": "MPC_XY_CRUISE"})
    z_v_auto_up_m_s: float = field(default=3.0, metadata={"px4": "MPC_Z_V_AUTO_UP"})
    z_v_auto_dn_m_s: float = field(default=1.5, metadata={"px4": "MPC_Z_V_AUTO_DN"})
    acc_hor_m_s2: float = field(default=3.0, metadata={"px4": "MPC_ACC_HOR"})
    xy_err_max_m: float = field(default=2.0, metadata={"px4": "MPC_XY_ERR_MAX"})

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise ValueError(f"{f.metadata['px4']}: must be finite, got {v!r}")
            if f.name != "rtl_land_delay_s" and v < 0.0:
                raise ValueError(f"{f.metadata['px4']}: must be >= 0, got {v!r}")
        for name in (
            "tko_speed_m_s",
            "land_speed_m_s",
            "xy_cruise_m_s",
            "z_v_auto_up_m_s",
            "z_v_auto_dn_m_s",
            "acc_hor_m_s2",
            "acc_rad_m",
            "mc_alt_rad_m",
        ):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{self.__dataclass_fields__[name].metadata['px4']}: must be > 0")
        if self.land_alt2_m > self.land_alt1_m:
            raise ValueError(f"MPC_LAND_ALT2 ({self.land_alt2_m}) must not exceed MPC_LAND_ALT1 ({self.land_alt1_m})")
        if self.rtl_land_delay_s < 0.0 and self.rtl_land_delay_s != -1.0:
            raise ValueError(f"RTL_LAND_DELAY: -1 (hold, never land) or >= 0 s, got {self.rtl_land_delay_s}")


# --------------------------------------------------------------------- the line
class Line:
    """A setpoint running from ``start`` to ``target`` (NED, m) along the straight line.

    Speed limits: ``xy_speed`` horizontally, ``up_speed``/``down_speed``
    vertically, whichever binds for the line's direction; acceleration
    ``accel`` (also for braking, so it stops on the target)."""

    def __init__(
        self, start, target, xy_speed: float, up_speed: float, down_speed: float, accel: float, err_max: float = 0.0
    ):
        self.start = np.asarray(start, dtype=float)
        self.target = np.asarray(target, dtype=float)
        d = self.target - self.start
        self.length = float(np.linalg.norm(d))
        self.unit = d / self.length if self.length > 1e-9 else np.zeros(3)
        limits = []
        h = math.hypot(self.unit[0], self.unit[1])
        if h > 1e-9:
            limits.append(xy_speed / h)
        vz = self.unit[2]
        if vz < -1e-9:
            limits.append(up_speed / -vz)
        elif vz > 1e-9:
            limits.append(down_speed / vz)
        self.speed_max = min(limits) if limits else 0.0
        self.accel = accel
        self.err_max = err_max
        self.s = 0.0  # distance run, m
        self.v = 0.0  # speed along the line, m/s

    @property
    def done(self) -> bool:
        return self.s >= self.length

    def advance(self, dt: float, position=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step the setpoint by ``dt``; returns (position, velocity, acceleration)
        setpoints. The acceleration is the profile's own (+-``accel`` or 0),
        a feed-forward as PX4's trajectory generator gives one.

        ``position``: the vehicle's, for the time stretch: the setpoint slows
        linearly with the horizontal lag and stops at ``err_max`` behind."""
        stretch = 1.0
        if position is not None and self.err_max > 0.0:
            p = self.start + self.unit * self.s
            lag = math.hypot(p[0] - position[0], p[1] - position[1])
            stretch = max(0.0, 1.0 - lag / self.err_max)
        remaining = self.length - self.s
        v_brake = math.sqrt(max(2.0 * self.accel * remaining, 0.0))
        v_old = self.v
        self.v = min(self.v + self.accel * dt, self.speed_max * stretch, v_brake)
        self.s = min(self.s + self.v * dt, self.length)
        if self.done:
            self.v = 0.0
        a = (self.v - v_old) / dt if dt > 0.0 else 0.0
        return self.start + self.unit * self.s, self.unit * self.v, self.unit * a


# --------------------------------------------------------------------- tasks
def _setpoint(
    now: float, position, velocity=(NAN, NAN, NAN), yaw=NAN, acceleration=(NAN, NAN, NAN)
) -> TrajectorySetpoint:
    return TrajectorySetpoint(
        now,
        position_ned_m=tuple(float(a) for a in position),
        velocity_ned_m_s=tuple(float(a) for a in velocity),
        acceleration_ned_m_s2=tuple(float(a) for a in acceleration),
        yaw_rad=float(yaw),
    )


class _Goto:
    """Fly a line to a point and hold it there."""

    phase = None

    def __init__(self, nav: Navigator, lpos: VehicleLocalPosition, target, yaw=NAN, from_setpoint=True):
        start = nav.last_position_sp if (from_setpoint and nav.last_position_sp is not None) else lpos.position_ned_m
        p = nav.params
        self.line = Line(
            start, target, nav.cruise_m_s, p.z_v_auto_up_m_s, p.z_v_auto_dn_m_s, p.acc_hor_m_s2, p.xy_err_max_m
        )
        self.yaw = yaw if math.isfinite(yaw) else lpos.heading_rad

    def step(self, nav, now, dt, lpos, landed):
        pos, vel, acc = self.line.advance(dt, lpos.position_ned_m)
        return _setpoint(now, pos, vel, self.yaw, acc), self.line.done


class _Takeoff(_Goto):
    phase = "takeoff"

    def __init__(self, nav, lpos, alt_above_home_m=None):
        alt = nav.params.takeoff_alt_m if alt_above_home_m is None else alt_above_home_m
        x, y, z = lpos.position_ned_m
        target = (x, y, nav.home.position_ned_m[2] - alt)
        super().__init__(nav, lpos, target, from_setpoint=False)
        p = nav.params
        self.line = Line((x, y, z), target, p.xy_cruise_m_s, p.tko_speed_m_s, p.z_v_auto_dn_m_s, p.acc_hor_m_s2)


class _Land:
    phase = "land"
    lands = True  #: done means landed

    def __init__(self, nav, lpos, xy=None):
        x, y, _ = lpos.position_ned_m
        self.xy = (x, y) if xy is None else tuple(xy)
        self.yaw = lpos.heading_rad

    def descent_speed(self, nav, height_m: float) -> float:
        p = nav.params
        if height_m >= p.land_alt1_m:
            return p.z_v_auto_dn_m_s
        if height_m <= p.land_alt2_m:
            return p.land_speed_m_s
        f = (height_m - p.land_alt2_m) / (p.land_alt1_m - p.land_alt2_m)
        return p.land_speed_m_s + f * (p.z_v_auto_dn_m_s - p.land_speed_m_s)

    def step(self, nav, now, dt, lpos, landed):
        height = nav.home.position_ned_m[2] - lpos.position_ned_m[2]
        vz = self.descent_speed(nav, height)
        sp = TrajectorySetpoint(
            now, position_ned_m=(self.xy[0], self.xy[1], NAN), velocity_ned_m_s=(NAN, NAN, vz), yaw_rad=self.yaw
        )
        return sp, landed


class _Hold:
    def __init__(self, position, yaw, seconds=math.inf):
        self.position, self.yaw, self.seconds, self.t0 = tuple(position), yaw, seconds, None

    def step(self, nav, now, dt, lpos, landed):
        if self.t0 is None:
            self.t0 = now
        return _setpoint(now, self.position, (0.0, 0.0, 0.0), self.yaw), now - self.t0 >= self.seconds


class _Sequence:
    """Run sub-tasks one after the other; ``factories`` build each when it starts."""

    def __init__(self, factories, phases):
        self.factories, self.phases, self.i, self.task = list(factories), list(phases), 0, None
        self.lands = self.phases[-1] == "land"

    @property
    def phase(self):
        return self.phases[min(self.i, len(self.phases) - 1)]

    def step(self, nav, now, dt, lpos, landed):
        while True:
            if self.task is None:
                self.task = self.factories[self.i](lpos)
            sp, done = self.task.step(nav, now, dt, lpos, landed)
            if not done or self.i == len(self.factories) - 1:
                return sp, done
            self.i += 1
            self.task = None


def _rtl(nav: Navigator, lpos: VehicleLocalPosition):
    p, home = nav.params, nav.home.position_ned_m
    return_z = min(lpos.position_ned_m[2], home[2] - p.rtl_return_alt_m)  # NED: higher is more negative
    descend_z = max(return_z, home[2] - p.rtl_descend_alt_m)
    steps = [
        lambda lp: _Goto(nav, lp, (lp.position_ned_m[0], lp.position_ned_m[1], return_z), from_setpoint=False),
        lambda lp: _Goto(nav, lp, (home[0], home[1], return_z)),
        lambda lp: _Goto(nav, lp, (home[0], home[1], descend_z)),
    ]
    phases = [None, None, None]
    if p.rtl_land_delay_s != 0.0:
        delay = math.inf if p.rtl_land_delay_s < 0 else p.rtl_land_delay_s
        steps.append(lambda lp: _Hold((home[0], home[1], descend_z), lp.heading_rad, delay))
        phases.append(None)
    steps.append(lambda lp: _Land(nav, lp, (home[0], home[1])))
    phases.append("land")
    return _Sequence(steps, phases)


# --------------------------------------------------------------------- the navigator
@dataclass(frozen=True, slots=True)
class NavEvent:
    kind: str  #: "reached" (seq), "current" (seq), "finished", "landed"
    seq: int = -1


class Navigator:
    """See the module docstring. ``home``: where RTL returns and heights are measured from."""

    def __init__(self, params: NavigatorParams = NavigatorParams(), home: HomePosition | None = None):
        self.params = params
        self.home = home or HomePosition(PX4_HOME_LAT_DEG, PX4_HOME_LON_DEG, PX4_HOME_ALT_M)
        self.projection = MapProjection(self.home.lat_deg, self.home.lon_deg, self.home.alt_m)
        self.cruise_m_s = params.xy_cruise_m_s
        self.task = None
        self.mission: list[MissionItem] = []
        self.mission_seq = 0
        self.mission_reached = -1
        self.mission_finished = False
        self.last_t: float | None = None
        self.last_position_sp = None
        self.events: list[NavEvent] = []

    # ---- commands (each starts a behaviour from the vehicle's state now)
    def takeoff(self, lpos, alt_above_home_m=None):
        self.task = _Takeoff(self, lpos, alt_above_home_m)

    def land(self, lpos):
        self.task = _Land(self, lpos)

    def rtl(self, lpos):
        self.task = _rtl(self, lpos)

    def loiter(self, lpos, position=None, yaw=NAN):
        """Hold ``position`` (NED; the current one when None), flying there on a line."""
        if position is None:
            self.task = _Hold(lpos.position_ned_m, lpos.heading_rad if not math.isfinite(yaw) else yaw)
        else:
            self.task = _Sequence(
                [
                    lambda lp: _Goto(self, lp, position, yaw),
                    lambda lp: _Hold(position, yaw if math.isfinite(yaw) else lp.heading_rad),
                ],
                [None, None],
            )

    def set_mission(self, items: list[MissionItem]):
        self.mission = list(items)
        self.mission_seq = 0
        self.mission_reached = -1
        self.mission_finished = False

    def set_current(self, seq: int):
        if not 0 <= seq < max(len(self.mission), 1):
            raise ValueError(f"mission item {seq} does not exist (the mission has {len(self.mission)})")
        self.mission_seq = seq
        self.mission_finished = False
        self.events.append(NavEvent("current", seq))
        if isinstance(self.task, _MissionTask):
            self.task.item_task = None

    def start_mission(self, lpos):
        if not self.mission:
            raise ValueError("no mission uploaded")
        if self.mission_finished:
            self.mission_seq, self.mission_finished = 0, False
        self.task = _MissionTask()
        self.events.append(NavEvent("current", self.mission_seq))

    @property
    def phase(self) -> str | None:
        return getattr(self.task, "phase", None)

    def mission_result(self, now: float) -> MissionResult:
        return MissionResult(now, self.mission_seq, self.mission_reached, self.mission_finished, len(self.mission))

    def take_events(self) -> list[NavEvent]:
        out, self.events = self.events, []
        return out

    # ---- the step
    def step(self, now: float, lpos: VehicleLocalPosition, landed: bool) -> TrajectorySetpoint:
        """The setpoint for ``now``; with no behaviour started, hold where the vehicle is."""
        dt = 0.0 if self.last_t is None else max(now - self.last_t, 0.0)
        self.last_t = now
        if self.task is None:
            self.task = _Hold(lpos.position_ned_m, lpos.heading_rad)
        sp, done = self.task.step(self, now, dt, lpos, landed)
        if done and getattr(self.task, "lands", False):
            self.events.append(NavEvent("landed"))
            self.task = _Idle()
        pos = sp.position_ned_m
        self.last_position_sp = pos if all(math.isfinite(a) for a in pos) else None
        return sp

    # ---- mission items in the local frame
    def local_target(self, item: MissionItem, lpos: VehicleLocalPosition):
        """The item's position in the local NED frame; NaN lat/lon (or 0/0 for
        takeoff and land, as ground tools send "here") means the current one."""
        x, y, z = lpos.position_ned_m
        here = not (math.isfinite(item.lat_deg) and math.isfinite(item.lon_deg)) or (
            item.command in (NAV_TAKEOFF, NAV_LAND) and item.lat_deg == 0.0 and item.lon_deg == 0.0
        )
        if not here:
            x, y = self.projection.project(item.lat_deg, item.lon_deg)
        if math.isfinite(item.alt_m):
            if item.frame in RELATIVE_FRAMES:
                z = self.home.position_ned_m[2] - item.alt_m
            else:
                z = self.projection.alt0_m - item.alt_m
        return (x, y, z)


class _Idle:
    """After a landing: keep asking for a descent, so the land detector keeps
    seeing "landed" until the commander disarms (COM_DISARM_LAND)."""

    phase = None

    def step(self, nav, now, dt, lpos, landed):
        x, y, _ = lpos.position_ned_m
        return TrajectorySetpoint(
            now,
            position_ned_m=(x, y, NAN),
            velocity_ned_m_s=(NAN, NAN, nav.params.land_speed_m_s),
            yaw_rad=lpos.heading_rad,
        ), False


class _MissionTask:
    """Runs the navigator's mission from ``mission_seq``; done only when it has landed."""

    lands = True

    def __init__(self):
        self.item_task = None
        self.hold_t0 = None
        self.target = None

    @property
    def phase(self):
        return getattr(self.item_task, "phase", None)

    def _start_item(self, nav: Navigator, item: MissionItem, lpos):
        self.hold_t0 = None
        c = item.command
        if c == DO_CHANGE_SPEED:
            if item.param2 > 0.0 and int(item.param1) in (0, 1):  # air or ground speed: the horizontal cruise
                nav.cruise_m_s = float(item.param2)
            return None
        target = nav.local_target(item, lpos)
        self.target = target
        if c == NAV_TAKEOFF:
            alt = nav.home.position_ned_m[2] - target[2]
            return _Takeoff(nav, lpos, alt)
        if c == NAV_LAND:
            return _Sequence(
                [
                    lambda lp: _Goto(nav, lp, (target[0], target[1], lp.position_ned_m[2])),
                    lambda lp: _Land(nav, lp, target[:2]),
                ],
                [None, "land"],
            )
        if c == NAV_RETURN_TO_LAUNCH:
            return _rtl(nav, lpos)
        return _Goto(nav, lpos, target, item.param4)

    def _reached(self, nav: Navigator, item: MissionItem, lpos) -> bool:
        if item.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
            return False  # done when landed
        x, y, z = lpos.position_ned_m
        tx, ty, tz = self.target
        radius = item.param2 if (item.command == NAV_WAYPOINT and item.param2 > 0.0) else nav.params.acc_rad_m
        return math.hypot(x - tx, y - ty) <= radius and abs(z - tz) <= nav.params.mc_alt_rad_m

    def step(self, nav: Navigator, now, dt, lpos, landed):
        while True:
            if nav.mission_seq >= len(nav.mission):
                nav.mission_finished = True
                nav.events.append(NavEvent("finished"))
                # hold on the last item's point (PX4 loiters there) or, with none, here
                nav.task = _Hold(self.target or lpos.position_ned_m, lpos.heading_rad)
                return nav.task.step(nav, now, dt, lpos, landed)
            item = nav.mission[nav.mission_seq]
            if self.item_task is None:
                self.item_task = self._start_item(nav, item, lpos)
                if self.item_task is None:  # an immediate DO item
                    self._advance(nav, item)
                    continue
            sp, done = self.item_task.step(nav, now, dt, lpos, landed)
            if item.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
                if done:
                    self._advance(nav, item)
                    nav.mission_finished = nav.mission_seq >= len(nav.mission)
                    if nav.mission_finished:
                        nav.events.append(NavEvent("finished"))
                    return sp, True  # landed: the navigator goes idle
                return sp, False
            if not (done and self._reached(nav, item, lpos)):
                return sp, False
            if self.hold_t0 is None:
                self.hold_t0 = now
                if nav.mission_reached != item.seq:
                    nav.mission_reached = item.seq
                    nav.events.append(NavEvent("reached", item.seq))
            wait = item.param1 if item.command in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0.0
            if item.command == NAV_LOITER_UNLIM or now - self.hold_t0 < wait:
                return sp, False
            self._advance(nav, item)

    def _advance(self, nav, item):
        if nav.mission_reached != item.seq:
            nav.mission_reached = item.seq
            nav.events.append(NavEvent("reached", item.seq))
        nav.mission_seq += 1
        self.item_task = None
        if nav.mission_seq < len(nav.mission):
            nav.events.append(NavEvent("current", nav.mission_seq))
