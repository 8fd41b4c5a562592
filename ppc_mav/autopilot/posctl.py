"""The position controller, in the style of PX4's ``PositionControl`` (mc_pos_control).

Cascade, all in the local NED frame, one update every ``dt`` seconds:

1. Position P: ``v_sp = v_ff + K_p (p_sp - p)`` per axis (NaN position
   components add nothing). The horizontal part is limited to MPC_XY_VEL_MAX,
   giving the position term priority over the feed-forward (PX4's
   ``constrainXY``); the vertical to [-MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN].
2. Velocity PID on acceleration: ``a_sp = a_ff + K_vp e_v + I - K_vd a``,
   with ``e_v = v_sp - v``, ``a`` the measured (filtered) acceleration and
   ``I' = K_vi e_v'`` an integrator with two anti-windups: vertically it stops
   while the thrust is at its limit in the error's direction; horizontally it
   is fed back the acceleration that saturation took away (tracking
   anti-windup, gain 2 / K_vp; Rundqwist 1990, as PX4).
3. Acceleration to attitude and thrust: the body z axis points along
   ``(-a_x, -a_y, g)`` (normalised), limited to MPC_TILTMAX_AIR from
   vertical; the collective thrust scales with the hover thrust ``T_h``,
   ``T = (a_z T_h / g - T_h) / cos(tilt)`` (so ``a = 0`` gives ``T_h``
   level), then saturated to [MPC_THR_MIN, MPC_THR_MAX] vertically and what
   thrust is left horizontally.
4. The thrust vector and the yaw setpoint give the attitude setpoint
   (PX4's ``bodyzToAttitude``): body x is the yaw direction made orthogonal to
   body z. It goes out as a quaternion and as ZYX Euler angles, which is what
   the paper's attitude law tracks.

The hover thrust ``T_h`` is estimated in flight (:func:`estimate_hover_thrust`,
after PX4's ``mc_hover_thrust_estimator``: a one-state Kalman filter on the
vertical acceleration), starting from MPC_THR_HOVER.

Where this differs from PX4: no MPC_THR_XY_MARG (horizontal thrust margin when
vertical thrust saturates), no MPC_ACC_DECOUPLE, no velocity low-pass or notch
filters (the SITL's velocity is exact); the acceleration used for the D term is
whatever the caller passes in ``VehicleLocalPosition.acceleration_ned_m_s2``
(:class:`AccelerationFilter` gives PX4's MPC_VELD_LP first-order filter).

Pure functions and explicit state: nothing here keeps time or does I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

from sitl.frames import dcm_to_quat, quat_to_euler, wrap_pi

from .topics import TrajectorySetpoint, VehicleAttitudeSetpoint, VehicleLocalPosition

G = 9.80665  #: PX4's CONSTANTS_ONE_G, m/s^2


#: parameters PX4 gives in degrees (or deg/s) whose fields here are radians
DEGREES = frozenset({"MPC_TILTMAX_AIR", "MPC_YAWRAUTO_MAX"})


def _px4(name: str, doc: str):
    return {"px4": name, "doc": doc}


@dataclass(frozen=True)
class PositionControlParams:
    """Gains and limits. Defaults are PX4's (mc_pos_control parameter files)."""

    xy_p_per_s: float = field(default=0.95, metadata=_px4("MPC_XY_P", "horizontal position gain, (m/s)/m"))
    z_p_per_s: float = field(default=1.0, metadata=_px4("MPC_Z_P", "vertical position gain, (m/s)/m"))
    xy_vel_p_per_s: float = field(
        default=1.8, metadata=_px4("MPC_XY_VEL_P_ACC", "horizontal velocity P, (m/s^2)/(m/s)")
    )
    xy_vel_i_per_s2: float = field(default=0.4, metadata=_px4("MPC_XY_VEL_I_ACC", "horizontal velocity I, (m/s^2)/m"))
    xy_vel_d: float = field(default=0.2, metadata=_px4("MPC_XY_VEL_D_ACC", "horizontal velocity D, (m/s^2)/(m/s^2)"))
    z_vel_p_per_s: float = field(default=4.0, metadata=_px4("MPC_Z_VEL_P_ACC", "vertical velocity P, (m/s^2)/(m/s)"))
    z_vel_i_per_s2: float = field(default=2.0, metadata=_px4("MPC_Z_VEL_I_ACC", "vertical velocity I, (m/s^2)/m"))
    z_vel_d: float = field(default=0.0, metadata=_px4("MPC_Z_VEL_D_ACC", "vertical velocity D, (m/s^2)/(m/s^2)"))
    xy_vel_max_m_s: float = field(default=12.0, metadata=_px4("MPC_XY_VEL_MAX", "horizontal speed limit, m/s"))
    z_vel_max_up_m_s: float = field(default=3.0, metadata=_px4("MPC_Z_VEL_MAX_UP", "climb rate limit, m/s"))
    z_vel_max_dn_m_s: float = field(default=1.5, metadata=_px4("MPC_Z_VEL_MAX_DN", "descent rate limit, m/s"))
    tilt_max_rad: float = field(
        default=math.radians(45.0), metadata=_px4("MPC_TILTMAX_AIR", "tilt limit (PX4: deg), rad")
    )
    thr_hover: float = field(default=0.5, metadata=_px4("MPC_THR_HOVER", "initial hover thrust, normalised"))
    thr_min: float = field(default=0.12, metadata=_px4("MPC_THR_MIN", "minimum collective thrust, normalised"))
    thr_max: float = field(default=1.0, metadata=_px4("MPC_THR_MAX", "maximum collective thrust, normalised"))
    yaw_rate_max_rad_s: float = field(
        default=math.radians(45.0), metadata=_px4("MPC_YAWRAUTO_MAX", "yaw setpoint slew limit (PX4: deg/s), rad/s")
    )

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{f.metadata['px4']} ({f.name}): must be finite and >= 0, got {v!r}")
        if self.xy_vel_p_per_s <= 0.0:
            raise ValueError(
                f"MPC_XY_VEL_P_ACC: must be > 0 (the anti-windup gain is 2 / it), got {self.xy_vel_p_per_s}"
            )
        if not 0.0 < self.tilt_max_rad < math.pi / 2:
            raise ValueError(
                f"MPC_TILTMAX_AIR: must be within (0, 90) deg, got {math.degrees(self.tilt_max_rad):.6g} deg"
            )
        if self.yaw_rate_max_rad_s <= 0.0:
            raise ValueError(f"MPC_YAWRAUTO_MAX: must be > 0, got {math.degrees(self.yaw_rate_max_rad_s):.6g} deg/s")
        if not 0.0 < self.thr_min < self.thr_hover < self.thr_max <= 1.0:
            raise ValueError(
                f"thrust: need 0 < MPC_THR_MIN ({self.thr_min}) < MPC_THR_HOVER ({self.thr_hover}) "
                f"< MPC_THR_MAX ({self.thr_max}) <= 1"
            )

    @classmethod
    def px4_names(cls) -> dict[str, str]:
        """PX4 parameter name -> field name."""
        return {f.metadata["px4"]: f.name for f in fields(cls)}

    def with_px4(self, **values) -> PositionControlParams:
        """A copy with some parameters set by their PX4 names (:data:`DEGREES` in degrees, as PX4)."""
        names = self.px4_names()
        changes = {}
        for k, v in values.items():
            if k not in names:
                raise ValueError(f"unknown position-control parameter {k!r}; one of: {', '.join(sorted(names))}")
            changes[names[k]] = math.radians(v) if k in DEGREES else float(v)
        return replace(self, **changes)


@dataclass(frozen=True, slots=True)
class PositionControlState:
    """What the controller carries between updates."""

    vel_int: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: velocity integrator, m/s^2
    hover_thrust: float = 0.5  #: current hover-thrust estimate, normalised


@dataclass(frozen=True, slots=True)
class PositionControlOutput:
    """One update's internals, for telemetry and tests."""

    velocity_sp_ned_m_s: tuple[float, float, float]
    acceleration_sp_ned_m_s2: tuple[float, float, float]
    thrust_sp_ned: tuple[float, float, float]  #: normalised thrust vector in NED (z < 0 is up)
    saturated_z: bool
    saturated_xy: bool


def initial_state(params: PositionControlParams) -> PositionControlState:
    return PositionControlState(hover_thrust=params.thr_hover)


# The update runs in plain floats, not numpy: on these 2- and 3-vectors numpy's
# per-call cost made one update about 230 us, against 1 ms of the attitude loop.
_fin = math.isfinite


def _or0(a: float) -> float:
    return a if _fin(a) else 0.0


def _add_if_finite(setpoint: float, addition: float) -> float:
    """PX4's addIfNotNan: a NaN setpoint takes the addition; a NaN addition adds nothing."""
    if _fin(setpoint):
        return setpoint + addition if _fin(addition) else setpoint
    return addition


def constrain_xy(v0, v1, limit: float) -> tuple[float, float]:
    """``v0 + v1`` (2-vectors) limited to ``|.| <= limit``, keeping as much of ``v0`` as fits.

    Solves ``|v0 + s u1| = limit`` for ``s >= 0`` (``u1 = v1/|v1|``) when the
    sum is too long but ``v0`` alone is not."""
    a0, a1 = float(v0[0]), float(v0[1])
    b0, b1 = float(v1[0]), float(v1[1])
    if math.hypot(a0 + b0, a1 + b1) <= limit:
        return a0 + b0, a1 + b1
    n0 = math.hypot(a0, a1)
    if n0 >= limit:
        return a0 / n0 * limit, a1 / n0 * limit
    n1 = math.hypot(b0, b1)
    if n0 < 1e-3:
        return b0 / n1 * limit, b1 / n1 * limit
    u0, u1 = b0 / n1, b1 / n1
    m = u0 * a0 + u1 * a1
    s = -m + math.sqrt(m * m - (n0 * n0 - limit * limit))
    return a0 + s * u0, a1 + s * u1


def limit_tilt(body_z, tilt_max_rad: float) -> tuple[float, float, float]:
    """Rotate the unit vector ``body_z`` towards (0, 0, 1) until it is within ``tilt_max_rad``."""
    x, y, z = (float(c) for c in body_z)
    if math.acos(min(max(z, -1.0), 1.0)) <= tilt_max_rad:
        return x, y, z
    nh = math.hypot(x, y)
    if nh < 1e-12:
        return 0.0, 0.0, 1.0
    s = math.sin(tilt_max_rad) / nh
    return x * s, y * s, math.cos(tilt_max_rad)


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def body_z_to_attitude(body_z, yaw_rad: float) -> tuple[tuple[float, float, float, float], tuple[float, float, float]]:
    """Attitude (quaternion w, x, y, z and ZYX Euler angles) with the body z
    axis along ``body_z`` and the heading ``yaw_rad`` (PX4's bodyzToAttitude).

    ``body_z`` is the FRD body z axis in NED coordinates, i.e. the opposite
    of the thrust direction: (0, 0, 1) is level. Body x is the yaw direction
    rotated by 90 deg (``y_C``) crossed with body z, so it lies in the vertical
    plane of the heading; upside down it is flipped to keep the nose forward."""
    x, y, z = (float(c) for c in body_z)
    n = math.sqrt(x * x + y * y + z * z)
    z_b = (0.0, 0.0, 1.0) if n < 1e-9 else (x / n, y / n, z / n)
    y_c = (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0)
    x_b = _cross(y_c, z_b)
    if z_b[2] < 0.0:
        x_b = (-x_b[0], -x_b[1], -x_b[2])
    if abs(z_b[2]) < 1e-6:
        x_b = (0.0, 0.0, 1.0)
    nx = math.sqrt(x_b[0] ** 2 + x_b[1] ** 2 + x_b[2] ** 2)
    x_b = (x_b[0] / nx, x_b[1] / nx, x_b[2] / nx)
    y_b = _cross(z_b, x_b)
    r = ((x_b[0], y_b[0], z_b[0]), (x_b[1], y_b[1], z_b[1]), (x_b[2], y_b[2], z_b[2]))
    q = dcm_to_quat(r)
    return q, quat_to_euler(q)


def limit_yaw_rate(yaw_sp: float, yaw_prev: float, max_rate_rad_s: float, dt: float) -> float:
    """The yaw setpoint moved from the previous one by at most ``max_rate_rad_s * dt``,
    the short way round (PX4's ``FlightTaskAuto::_limitYawRate`` with MPC_YAWRAUTO_MAX)."""
    step = max_rate_rad_s * dt
    d = wrap_pi(yaw_sp - yaw_prev)
    return wrap_pi(yaw_prev + min(max(d, -step), step))


def update(
    params: PositionControlParams,
    state: PositionControlState,
    lpos: VehicleLocalPosition,
    sp: TrajectorySetpoint,
    dt: float,
):
    """One update: ``(attitude setpoint, new state, output)``; see the module docstring.

    Raises ValueError for a non-finite or negative ``dt`` or a setpoint that
    controls nothing (every position, velocity and acceleration NaN)."""
    if not (_fin(dt) and dt >= 0.0):
        raise ValueError(f"dt must be finite and >= 0, got {dt!r}")
    pos, vel, acc_meas = lpos.position_ned_m, lpos.velocity_ned_m_s, lpos.acceleration_ned_m_s2
    pos_sp, vel_ff, acc_ff = sp.position_ned_m, sp.velocity_ned_m_s, sp.acceleration_ned_m_s2
    if not any(_fin(a) for a in pos_sp + vel_ff + acc_ff):
        raise ValueError("trajectory setpoint controls nothing: position, velocity and acceleration are all NaN")
    p = params
    kp = (p.xy_p_per_s, p.xy_p_per_s, p.z_p_per_s)
    kvp = (p.xy_vel_p_per_s, p.xy_vel_p_per_s, p.z_vel_p_per_s)
    kvi = (p.xy_vel_i_per_s2, p.xy_vel_i_per_s2, p.z_vel_i_per_s2)
    kvd = (p.xy_vel_d, p.xy_vel_d, p.z_vel_d)
    hover = state.hover_thrust

    # 1. position P, velocity limits (NaN where the position is not controlled)
    from_pos = [(s - x) * k for s, x, k in zip(pos_sp, pos, kp)]
    vel_sp = [_add_if_finite(f, a) for f, a in zip(vel_ff, from_pos)]
    if _fin(vel_sp[0]) and _fin(vel_sp[1]):
        f0, f1 = _or0(from_pos[0]), _or0(from_pos[1])
        vel_sp[0], vel_sp[1] = constrain_xy((f0, f1), (vel_sp[0] - f0, vel_sp[1] - f1), p.xy_vel_max_m_s)
    if _fin(vel_sp[2]):
        vel_sp[2] = min(max(vel_sp[2], -p.z_vel_max_up_m_s), p.z_vel_max_dn_m_s)

    # 2. velocity PID -> acceleration (an axis controlled by nothing asks for none)
    vel_int = list(state.vel_int)
    vel_err = [s - v for s, v in zip(vel_sp, vel)]
    acc_sp = [
        _or0(_add_if_finite(f, e * kp_ + i - a * kd))
        for f, e, kp_, i, a, kd in zip(acc_ff, vel_err, kvp, vel_int, acc_meas, kvd)
    ]

    # 3. acceleration -> thrust vector (NED, z < 0 is up thrust)
    bx, by, bz = -acc_sp[0], -acc_sp[1], G
    n = math.sqrt(bx * bx + by * by + bz * bz)
    bx, by, bz = limit_tilt((bx / n, by / n, bz / n), p.tilt_max_rad)
    collective = (acc_sp[2] * hover / G - hover) / bz
    tx, ty, tz = bx * collective, by * collective, bz * collective

    vel_err = [_or0(e) for e in vel_err]
    if (tz >= -p.thr_min and vel_err[2] >= 0.0) or (tz <= -p.thr_max and vel_err[2] <= 0.0):
        vel_err[2] = 0.0  # vertical anti-windup: the thrust is at its limit in the error's direction
    saturated_z = not (-p.thr_max < tz < -p.thr_min)
    tz = min(max(tz, -p.thr_max), -p.thr_min)
    xy_max = math.sqrt(max(p.thr_max**2 - tz * tz, 0.0))
    nxy = math.hypot(tx, ty)
    saturated_xy = nxy > xy_max
    if saturated_xy:
        tx, ty = tx * xy_max / nxy, ty * xy_max / nxy
    # horizontal tracking anti-windup: feed back what the saturation took away
    gx, gy = tx * (G / hover), ty * (G / hover)
    wx, wy = acc_sp[0], acc_sp[1]
    if wx * wx + wy * wy > gx * gx + gy * gy:
        arw = 2.0 / p.xy_vel_p_per_s
        vel_err[0] -= arw * (wx - gx)
        vel_err[1] -= arw * (wy - gy)
    vel_int = [i + e * k * dt for i, e, k in zip(vel_int, vel_err, kvi)]
    vel_int[2] = math.copysign(min(abs(vel_int[2]), G), vel_int[2])  # no more than one g of integral

    # 4. attitude setpoint
    yaw = sp.yaw_rad if _fin(sp.yaw_rad) else lpos.heading_rad
    q, (roll, pitch, yaw_e) = body_z_to_attitude((-tx, -ty, -tz), yaw)
    att = VehicleAttitudeSetpoint(
        timestamp_s=lpos.timestamp_s,
        q_d=q,
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=yaw_e,
        thrust_body=(0.0, 0.0, -math.sqrt(tx * tx + ty * ty + tz * tz)),
        yaw_sp_move_rate_rad_s=sp.yawspeed_rad_s if _fin(sp.yawspeed_rad_s) else 0.0,
    )
    out = PositionControlOutput(
        velocity_sp_ned_m_s=tuple(_or0(v) for v in vel_sp),
        acceleration_sp_ned_m_s2=tuple(acc_sp),
        thrust_sp_ned=(tx, ty, tz),
        saturated_z=saturated_z,
        saturated_xy=saturated_xy,
    )
    return att, PositionControlState(tuple(vel_int), state.hover_thrust), out


def wants_takeoff(
    sp: TrajectorySetpoint, lpos: VehicleLocalPosition, climb_m: float = 0.2, climb_rate_m_s: float = 0.3
) -> bool:
    """Whether a vehicle on the ground is asked to leave it: a position
    setpoint more than ``climb_m`` above it, or a commanded climb faster than
    ``climb_rate_m_s``. Until then PX4's takeoff state machine keeps the motors
    at idle ("ready for takeoff") instead of running the position loop against
    the ground, which would wind its integrators up. (The thresholds are ours;
    PX4's Takeoff uses the same two kinds of test.)"""
    z = lpos.position_ned_m[2]
    z_sp, vz_sp = sp.position_ned_m[2], sp.velocity_ned_m_s[2]
    return (math.isfinite(z_sp) and z_sp < z - climb_m) or (math.isfinite(vz_sp) and vz_sp < -climb_rate_m_s)


# --------------------------------------------------------------------- estimators
@dataclass(frozen=True)
class HoverThrustParams:
    """The hover-thrust Kalman filter's noise model (our values; PX4's HTE_* are
    of the same kind: process noise, acceleration noise, an innovation gate)."""

    process_noise_per_s: float = 0.0036  #: std of the hover thrust's random walk, 1/sqrt(s)
    acc_noise_m_s2: float = 0.5  #: std of the vertical acceleration measurement, m/s^2
    initial_std: float = 0.1  #: std of the initial MPC_THR_HOVER guess
    gate_sigma: float = 3.0  #: innovations beyond this many sigma are not used
    bounds: tuple[float, float] = (0.1, 0.9)  #: PX4's MPC_THR_HOVER range


@dataclass(frozen=True, slots=True)
class HoverThrustState:
    hover_thrust: float
    variance: float


def hover_thrust_initial(
    params: PositionControlParams, hte: HoverThrustParams = HoverThrustParams()
) -> HoverThrustState:
    return HoverThrustState(params.thr_hover, hte.initial_std**2)


def estimate_hover_thrust(
    hte: HoverThrustParams, s: HoverThrustState, thrust_vertical: float, acc_down_m_s2: float, dt: float
) -> HoverThrustState:
    """One Kalman step. Model: the vertical (NED, down) acceleration is
    ``a = g - g T_v / T_h`` for a vertical thrust component ``T_v`` (the
    collective times the cosine of the tilt). Linearised, ``H = g T_v / T_h^2``.
    Run it in flight only (on the ground the ground holds the vehicle)."""
    p = s.variance + hte.process_noise_per_s**2 * dt
    th = s.hover_thrust
    predicted = G - G * thrust_vertical / th
    h = G * thrust_vertical / th**2
    innov_var = h * p * h + hte.acc_noise_m_s2**2
    innov = acc_down_m_s2 - predicted
    if innov * innov > hte.gate_sigma**2 * innov_var:
        return HoverThrustState(th, p)
    k = p * h / innov_var
    th = min(max(th + k * innov, hte.bounds[0]), hte.bounds[1])
    return HoverThrustState(th, (1.0 - k * h) * p)


@dataclass(frozen=True, slots=True)
class AccelerationFilter:
    """Velocity derivative through a first-order low-pass (PX4's MPC_VELD_LP, 5 Hz default)."""

    cutoff_hz: float = 5.0
    last_velocity: tuple[float, float, float] | None = None
    acceleration: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def update(self, velocity, dt: float) -> AccelerationFilter:
        v = tuple(float(a) for a in velocity)
        if self.last_velocity is None or dt <= 0.0:
            return replace(self, last_velocity=v)
        alpha = dt / (dt + 1.0 / (2.0 * math.pi * self.cutoff_hz))
        acc = tuple(a + alpha * ((vn - vo) / dt - a) for a, vn, vo in zip(self.acceleration, v, self.last_velocity))
        return replace(self, last_velocity=v, acceleration=acc)
