"""The multicopter's position loop, in front of the paper's attitude law.

After PX4's ``flight_mode_manager`` (which setpoint source flies: the
navigator, the offboard setpoint, a hold), ``mc_pos_control`` (the position
controller, :mod:`.posctl`, with its takeoff state machine and hover-thrust
estimator) and ``land_detector`` (:mod:`.land_detector`). Each update, at the
position rate, takes the local position and gives the attitude setpoint
(ZYX Euler angles, rad) and the collective thrust (normalised) that the
attitude loop then tracks through the REF_FILT_W filter; it also publishes
the land detector's :class:`~.topics.VehicleLandDetected`.

Which setpoint flies, by mode (custom-mode numbers of :mod:`.modes`):

* AUTO.TAKEOFF, AUTO.LAND, AUTO.RTL, AUTO.LOITER, AUTO.MISSION (with a
  mission uploaded), POSCTL: the navigator's (:mod:`.navigator`), started
  when the mode is entered or the vehicle armed in it. POSCTL without sticks
  is a position hold, as PX4's with the sticks centred.
* ALTCTL: the altitude at entry held, the horizontal uncontrolled (level
  attitude: the vehicle drifts with its velocity, as PX4's with the sticks
  centred).
* OFFBOARD with a SET_POSITION_TARGET_* stream: that setpoint.

Whichever flies, its yaw moves at most MPC_YAWRAUTO_MAX (PX4's default,
45 deg/s) towards the yaw asked for (:func:`~.posctl.limit_yaw_rate`). PX4
limits so in its auto modes only; in OFFBOARD its yaw setpoint goes to the
attitude controller in one step, which then turns at up to MC_YAWRATE_MAX
(200 deg/s). Here the paper's law must keep the yaw error inside its funnel
(0.1 rad wide in steady state for configs/quad_x_ppc.toml) with this
airframe's 0.2 N m of yaw torque, and a 90 deg step in offboard left the
funnel at once (the law faulted and the baseline, its yaw demand clipped with
roll and pitch in the mixer, lost the vehicle), so the limit holds in
OFFBOARD too.

Idle on the ground (PX4's takeoff state machine): while landed and no climb
is asked for, or at "maybe landed" while landing, the motors idle at
MPC_THR_MIN, level, the integrators reset.

Pure Python with explicit state; no I/O, no clock: every call carries ``t``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from . import land_detector as ldet
from . import modes, posctl
from .navigator import Navigator, NavigatorParams
from .topics import NAN, HomePosition, TrajectorySetpoint, VehicleLandDetected, VehicleLocalPosition

M_ = modes.MODES
NAVIGATED = frozenset(M_[k] for k in ("AUTO.TAKEOFF", "AUTO.LAND", "AUTO.RTL", "AUTO.LOITER", "POSCTL"))
MISSION, OFFBOARD, ALTCTL, TAKEOFF = M_["AUTO.MISSION"], M_["OFFBOARD"], M_["ALTCTL"], M_["AUTO.TAKEOFF"]
LAND, RTL, LOITER, POSCTL = M_["AUTO.LAND"], M_["AUTO.RTL"], M_["AUTO.LOITER"], M_["POSCTL"]


@dataclass(frozen=True, slots=True)
class PositionOutput:
    """One update of the loop: what the attitude loop tracks."""

    euler_rad: tuple[float, float, float]  #: roll, pitch, yaw setpoint (ZYX), rad
    thrust: float  #: collective thrust, normalised
    setpoint: TrajectorySetpoint  #: what the position controller flew


class PositionLoop:
    """See the module docstring. ``home`` is the navigator's (where RTL returns)."""

    def __init__(
        self,
        nav_params: NavigatorParams,
        pos_params: posctl.PositionControlParams,
        ld_params: ldet.LandDetectorParams,
        home: HomePosition,
    ):
        self.nav = Navigator(nav_params, home)
        self.pos_params = pos_params
        self.ld_params = ld_params
        self.hte_params = posctl.HoverThrustParams()
        self.hte = posctl.hover_thrust_initial(pos_params, self.hte_params)
        self.pc_state = posctl.initial_state(pos_params)
        self.acc_filter = posctl.AccelerationFilter()
        self.ld_state = ldet.LandDetectorState()
        self.detected = VehicleLandDetected(0.0, True, True, True)
        self.altitude_hold: tuple[float, float] | None = None  # ALTCTL: (z, yaw) held
        self.takeoff_alt_m: float | None = None  # NAV_TAKEOFF's altitude above home, None: MIS_TAKEOFF_ALT
        self.reposition: tuple | None = None  # DO_REPOSITION's (x, y, z) target for AUTO.LOITER
        self.out: PositionOutput | None = None
        self.last_t: float | None = None
        self.yaw_sp: float | None = None  # the yaw setpoint flown last, rad (None: none flown yet)

    # ------------------------------------------------------------------ parameters
    def set_params(self, nav_params=None, pos_params=None, ld_params=None) -> None:
        if nav_params is not None:
            self.nav.params = nav_params
            self.nav.cruise_m_s = nav_params.xy_cruise_m_s
        if pos_params is not None:
            self.pos_params = pos_params
        if ld_params is not None:
            self.ld_params = ld_params

    # ------------------------------------------------------------------ modes
    def flies(self, mode: int, offboard_position: bool) -> bool:
        """Whether ``mode`` is flown by this loop (else the attitude-only reference flies)."""
        if mode in NAVIGATED or mode == ALTCTL:
            return True
        if mode == MISSION:
            return bool(self.nav.mission)
        return mode == OFFBOARD and offboard_position

    def start(self, mode: int, lpos: VehicleLocalPosition) -> None:
        """The behaviour of ``mode`` from the state ``lpos`` (a mode entered, or an arming in it)."""
        nav = self.nav
        self.altitude_hold = None
        if mode == TAKEOFF:
            nav.takeoff(lpos, self.takeoff_alt_m)
        elif mode == LAND:
            nav.land(lpos)
        elif mode == RTL:
            nav.rtl(lpos)
        elif mode == LOITER:
            target, self.reposition = self.reposition, None
            nav.loiter(lpos, target)
        elif mode == POSCTL:
            nav.loiter(lpos)
        elif mode == MISSION and nav.mission:
            nav.start_mission(lpos)
        elif mode == ALTCTL:
            self.altitude_hold = (lpos.position_ned_m[2], lpos.heading_rad)
        nav.last_position_sp = None
        self.yaw_sp = None

    def reset(self) -> None:
        """At arming: the integrators from zero, the land detector from landed."""
        self.pc_state = posctl.PositionControlState(hover_thrust=self.pc_state.hover_thrust)
        self.ld_state = ldet.LandDetectorState()
        self.detected = VehicleLandDetected(self.detected.timestamp_s, True, True, True)
        self.last_t = None
        self.yaw_sp = None

    def takeoff_done(self, lpos: VehicleLocalPosition) -> bool:
        """The takeoff has reached its altitude (within NAV_MC_ALT_RAD): PX4 then holds (AUTO.LOITER)."""
        task = self.nav.task
        if self.nav.phase != "takeoff" or not task.line.done:
            return False
        return abs(lpos.position_ned_m[2] - task.line.target[2]) <= self.nav.params.mc_alt_rad_m

    # ------------------------------------------------------------------ the update
    def setpoint(self, t: float, mode: int, lpos: VehicleLocalPosition, offboard: TrajectorySetpoint | None):
        if mode == OFFBOARD:
            return offboard
        if mode == ALTCTL:
            z, yaw = self.altitude_hold if self.altitude_hold is not None else (lpos.position_ned_m[2], NAN)
            return TrajectorySetpoint(t, position_ned_m=(NAN, NAN, z), yaw_rad=yaw)
        return self.nav.step(t, lpos, self.detected.landed)

    def update(
        self,
        t: float,
        mode: int,
        lpos: VehicleLocalPosition,
        rates_xy_rad_s: float,
        offboard: TrajectorySetpoint | None = None,
        attitude_rad=(0.0, 0.0),
    ) -> PositionOutput:
        """One update at ``t`` (s) in ``mode``; ``lpos`` without its
        acceleration (this loop's filter gives it); ``rates_xy_rad_s`` the
        norm of the roll and pitch body rates; ``attitude_rad`` the measured
        roll and pitch (the hover-thrust estimator's vertical thrust)."""
        dt = 0.0 if self.last_t is None else max(t - self.last_t, 0.0)
        self.last_t = t
        self.acc_filter = self.acc_filter.update(lpos.velocity_ned_m_s, dt)
        lpos = VehicleLocalPosition(
            lpos.timestamp_s,
            lpos.position_ned_m,
            lpos.velocity_ned_m_s,
            self.acc_filter.acceleration,
            heading_rad=lpos.heading_rad,
        )
        sp = self.setpoint(t, mode, lpos, offboard)
        p = self.pos_params
        if math.isfinite(sp.yaw_rad):
            prev = self.yaw_sp if self.yaw_sp is not None else lpos.heading_rad
            self.yaw_sp = posctl.limit_yaw_rate(sp.yaw_rad, prev, p.yaw_rate_max_rad_s, dt)
            if self.yaw_sp != sp.yaw_rad:
                sp = replace(sp, yaw_rad=self.yaw_sp)
        else:
            self.yaw_sp = None
        att, self.pc_state, out = posctl.update(p, self.pc_state, lpos, sp, dt)
        thrust = att.collective_thrust
        euler = (att.roll_rad, att.pitch_rad, att.yaw_rad)
        landed = self.detected.landed
        waiting = landed and not posctl.wants_takeoff(sp, lpos)
        touching_down = self.detected.maybe_landed and self.nav.phase != "takeoff" and mode != OFFBOARD
        touching_down = touching_down and (self.nav.phase == "land" or type(self.nav.task).__name__ == "_Idle")
        if waiting or touching_down:
            thrust = p.thr_min
            euler = (0.0, 0.0, att.yaw_rad)
            self.pc_state = posctl.PositionControlState(hover_thrust=self.pc_state.hover_thrust)
        # the hover thrust is learnt in the air only (on the ground, the ground holds the vehicle up)
        height_m = self.nav.home.position_ned_m[2] - lpos.position_ned_m[2]
        if not self.detected.ground_contact and height_m > 0.3:
            tilt = math.cos(attitude_rad[0]) * math.cos(attitude_rad[1])
            self.hte = posctl.estimate_hover_thrust(
                self.hte_params, self.hte, thrust * tilt, self.acc_filter.acceleration[2], dt
            )
            self.pc_state = posctl.PositionControlState(self.pc_state.vel_int, self.hte.hover_thrust)
        vz_sp = sp.velocity_ned_m_s[2]
        self.detected, self.ld_state = ldet.update(
            self.ld_params,
            self.ld_state,
            t,
            armed=True,
            lpos=lpos,
            rates_xy_rad_s=rates_xy_rad_s,
            thrust=thrust,
            hover_thrust=self.pc_state.hover_thrust,
            climb_rate_controlled=True,
            setpoint_vz_m_s=vz_sp if math.isfinite(vz_sp) else out.velocity_sp_ned_m_s[2],
        )
        self.out = PositionOutput(euler, thrust, sp)
        return self.out


# ---------------------------------------------------------------------- parameters
#: PX4 parameters whose table value is in degrees (PX4's unit) and field in radians
DEGREES = posctl.DEGREES | {"LNDMC_ROT_MAX"}
#: PX4's COM_DISARM_LAND default: disarm 2 s after the land detector says landed
COM_DISARM_LAND_S = 2.0


def _fields_by_px4(cls) -> dict[str, str]:
    """PX4 name -> field name of a parameter dataclass (the land detector's
    MPC_THR_MIN is the position controller's: one parameter)."""
    out = {}
    for f in fields(cls):
        name = f.metadata.get("px4", "").split(" ")[0]
        if name and not (cls is ldet.LandDetectorParams and name == "MPC_THR_MIN"):
            out[name] = f.name
    return out


GROUPS = (
    ("nav", NavigatorParams),
    ("pos", posctl.PositionControlParams),
    ("ld", ldet.LandDetectorParams),
)


def param_specs(nav: NavigatorParams, pos: posctl.PositionControlParams, ld: ldet.LandDetectorParams, spec, real32):
    """The multicopter's parameters by their PX4 names, with PX4's defaults
    (``spec`` builds one: the autopilot's ParamSpec). Ranges are wide; the
    dataclasses' own checks refuse what cannot fly."""
    values = {"nav": nav, "pos": pos, "ld": ld}
    out = [spec("COM_DISARM_LAND", real32, COM_DISARM_LAND_S, -1.0, 20.0, "disarm after landing; < 0: never", "s")]
    for key, cls in GROUPS:
        for px4, name in _fields_by_px4(cls).items():
            v = getattr(values[key], name)
            v = math.degrees(v) if px4 in DEGREES else v
            lo = -1.0 if px4 == "RTL_LAND_DELAY" else 0.0
            out.append(spec(px4, real32, float(v), lo, max(1000.0, float(v)), f"PX4's {px4}"))
    return out


def params_from_values(values: dict, nav, pos, ld):
    """(nav, pos, ld) parameter dataclasses from the table's values; ValueError names what is wrong."""
    current = {"nav": nav, "pos": pos, "ld": ld}
    out = {}
    for key, cls in GROUPS:
        changes = {}
        for px4, name in _fields_by_px4(cls).items():
            v = float(values[px4])
            changes[name] = math.radians(v) if px4 in DEGREES else v
        if cls is ldet.LandDetectorParams:
            changes["thr_min"] = float(values["MPC_THR_MIN"])
        out[key] = replace(current[key], **changes)
    return out["nav"], out["pos"], out["ld"]


def is_param(name: str) -> bool:
    return name == "COM_DISARM_LAND" or any(name in _fields_by_px4(cls) for _, cls in GROUPS)
