"""The multicopter land detector, after PX4's ``MulticopterLandDetector``.

Three stages, each the previous one plus more, each true only once its
condition has held for LNDMC_TRIG_TIME / 3 (and false at once when it fails):

1. **ground contact**: low thrust -- at most 30 % of the way from MPC_THR_MIN
   to the hover thrust (60 % while the hover-thrust estimate is valid) --,
   no vertical motion (|v_z| <= LNDMC_Z_VEL_MAX, 2.5 times wider once maybe
   landed), no horizontal motion (|v_xy| <= LNDMC_XY_VEL_MAX) and, while the
   climb rate is controlled, a commanded descent (the trajectory's v_z above
   a small threshold) until maybe landed;
2. **maybe landed**: ground contact, and thrust at most 10 % of the way from
   MPC_THR_MIN to hover, and no rotation (|(p, q)| <= LNDMC_ROT_MAX, 2.5
   times wider once maybe landed);
3. **landed**: maybe landed held once more for the stage time. (PX4's
   position controller idles the motors at "maybe landed", so what keeps
   the conditions true in stage 3 is the absence of motion.)

Disarmed, the vehicle is landed. With PX4's defaults the three stages take
1 s in all after touchdown. The ground-effect and free-fall branches, the
distance-sensor check and the no-velocity fallback (8 s at minimum thrust) are
not modelled: the SITL always has a velocity.

The landed state as MAVLink reports it (EXTENDED_SYS_STATE.landed_state,
MAV_LANDED_STATE) is :func:`landed_state`: on ground when landed, otherwise in
air -- or taking off / landing while the navigator flies a takeoff / landing,
as PX4 reports it from the current position-setpoint type.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from .topics import LandedState, VehicleLandDetected, VehicleLocalPosition

#: a commanded v_z above this (m/s, NED down) counts as descending (PX4's
#: DESCENT_TRAJECTORY_VZ_THRESHOLD is of this size; our value)
DESCENT_VZ_THRESHOLD_M_S = 0.1


@dataclass(frozen=True)
class LandDetectorParams:
    """PX4's land-detector parameters and their defaults."""

    trig_time_s: float = field(default=1.0, metadata={"px4": "LNDMC_TRIG_TIME"})
    z_vel_max_m_s: float = field(default=0.25, metadata={"px4": "LNDMC_Z_VEL_MAX"})
    xy_vel_max_m_s: float = field(default=1.5, metadata={"px4": "LNDMC_XY_VEL_MAX"})
    rot_max_rad_s: float = field(default=math.radians(20.0), metadata={"px4": "LNDMC_ROT_MAX (deg/s)"})
    thr_min: float = field(default=0.12, metadata={"px4": "MPC_THR_MIN"})

    def __post_init__(self):
        for name in ("trig_time_s", "z_vel_max_m_s", "xy_vel_max_m_s", "rot_max_rad_s", "thr_min"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"land detector {name}: must be finite and > 0, got {v!r}")


@dataclass(frozen=True, slots=True)
class _Hysteresis:
    """False -> true only after the condition held ``delay`` seconds; true -> false at once."""

    state: bool = True
    since_s: float | None = None  #: when the condition last became true, while the state is still false

    def update(self, condition: bool, now: float, delay: float) -> _Hysteresis:
        if not condition:
            return _Hysteresis(False, None)
        if self.state:
            return self
        since = now if self.since_s is None else self.since_s
        return _Hysteresis(now - since >= delay, since)


@dataclass(frozen=True, slots=True)
class LandDetectorState:
    ground_contact: _Hysteresis = _Hysteresis()
    maybe_landed: _Hysteresis = _Hysteresis()
    landed: _Hysteresis = _Hysteresis()


def update(
    params: LandDetectorParams,
    state: LandDetectorState,
    now: float,
    *,
    armed: bool,
    lpos: VehicleLocalPosition,
    rates_xy_rad_s: float,
    thrust: float,
    hover_thrust: float,
    climb_rate_controlled: bool,
    setpoint_vz_m_s: float,
    hover_estimate_valid: bool = False,
):
    """One update: ``(VehicleLandDetected, new state)``.

    ``thrust``: the collective thrust commanded (normalised); ``rates_xy_rad_s``:
    the norm of the roll and pitch body rates; ``setpoint_vz_m_s``: the
    trajectory setpoint's v_z (NED, NaN when not given)."""
    stage = params.trig_time_s / 3.0
    if not armed:
        true = _Hysteresis(True, None)
        s = LandDetectorState(true, true, true)
        return VehicleLandDetected(now, True, True, True), s
    maybe = state.maybe_landed.state
    landed = state.landed.state
    vx, vy, vz = lpos.velocity_ned_m_s
    z_limit = params.z_vel_max_m_s * (2.5 if maybe else 1.0)
    vertical_movement = not lpos.v_z_valid or abs(vz) > z_limit
    horizontal_movement = lpos.v_xy_valid and math.hypot(vx, vy) > params.xy_vel_max_m_s
    low_fraction = 0.6 if hover_estimate_valid else 0.3
    low_thrust = thrust <= params.thr_min + (hover_thrust - params.thr_min) * low_fraction
    contact = low_thrust
    if climb_rate_controlled and not maybe and not landed:
        descending = math.isfinite(setpoint_vz_m_s) and setpoint_vz_m_s > DESCENT_VZ_THRESHOLD_M_S
        contact = contact and descending
    contact = contact and not horizontal_movement and not vertical_movement
    gc = state.ground_contact.update(contact, now, stage)

    rot_limit = params.rot_max_rad_s * (2.5 if maybe else 1.0)
    min_thrust = thrust <= params.thr_min + (hover_thrust - params.thr_min) * 0.1
    ml = state.maybe_landed.update(min_thrust and rates_xy_rad_s <= rot_limit and gc.state, now, stage)
    ld = state.landed.update(ml.state, now, stage)
    new = replace(state, ground_contact=gc, maybe_landed=ml, landed=ld)
    return VehicleLandDetected(now, gc.state, ml.state, ld.state), new


def landed_state(detected: VehicleLandDetected, phase: str | None = None) -> LandedState:
    """MAV_LANDED_STATE: ``phase`` is the navigator's ``"takeoff"`` or ``"land"`` (or None)."""
    if detected.landed:
        return LandedState.ON_GROUND
    if phase == "takeoff":
        return LandedState.TAKEOFF
    if phase == "land":
        return LandedState.LANDING
    return LandedState.IN_AIR
