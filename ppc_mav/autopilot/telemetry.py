"""Telemetry: which messages stream, how often, and the controller's internals.

Streams run on the simulation clock: a stream with interval ``T`` is sent at
the first state update at or after its due time, then is due ``T`` later.
SET_MESSAGE_INTERVAL changes an interval at run time (-1 stops a stream, 0
restores the default).

The controller's internals go out as ``DEBUG_FLOAT_ARRAY`` named ``PPC``
(array_id 0), which MAVProxy graphs as ``DEBUG_FLOAT_ARRAY.data[i]``; the
layout is :data:`ppc_mav.mavlink.wire.INTERNALS` (per axis roll, pitch, yaw). A few headline
values also go as ``NAMED_VALUE_FLOAT``: ``PPC_MARGIN`` (min over axes of
1 - |z1|), ``PPC_SAT`` (fraction of channels at the bound), ``PPC_ACTIVE``
(1 while the PPC law flies, 0 when the fallback does), ``PPC_RHO_R/P/Y``.

The builders below are functions from the vehicle's state (records of
:mod:`.topics`, arrays with their units) to pymavlink message objects, which
the facade encodes; the position ones are in :mod:`.position_telemetry`.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.frames import euler_rates_to_body_rates, euler_to_quat, wrap_pi

from ..mavlink.wire import INTERNALS, INTERNALS_SIZE
from ..mavlink.wire import time_boot_ms as _ms
from . import modes
from .topics import LandedState, VehicleLocalPosition

M = mavlink

MSG = {
    "HEARTBEAT": mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    "SYS_STATUS": mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    "EXTENDED_SYS_STATE": mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    "ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
    "ATTITUDE_QUATERNION": mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    "ATTITUDE_TARGET": mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET,
    "LOCAL_POSITION_NED": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "ACTUATOR_OUTPUT_STATUS": mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS,
    "DEBUG_FLOAT_ARRAY": mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY,
    "SYSTEM_TIME": mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
    "NAMED_VALUE_FLOAT": mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
}


def default_intervals(rates, has_position: bool) -> dict[int, float]:
    """{message id: interval s} from the configured rates (0 Hz = off)."""
    by_name = {
        "HEARTBEAT": rates.heartbeat,
        "SYS_STATUS": rates.sys_status,
        "EXTENDED_SYS_STATE": rates.extended_sys_state,
        "ATTITUDE": rates.attitude,
        "ATTITUDE_QUATERNION": rates.attitude_quaternion,
        "ATTITUDE_TARGET": rates.attitude_target,
        "LOCAL_POSITION_NED": rates.local_position_ned if has_position else 0.0,
        "ACTUATOR_OUTPUT_STATUS": rates.actuator_output_status,
        "DEBUG_FLOAT_ARRAY": rates.internals,
        "SYSTEM_TIME": rates.system_time,
        "NAMED_VALUE_FLOAT": rates.headlines,
    }
    return {MSG[k]: (1.0 / hz if hz > 0 else math.inf) for k, hz in by_name.items()}


class Schedule:
    """Due times of the streams on the simulation clock.

    :meth:`take_due` runs every control step and finds nothing due in nearly
    all of them, so the earliest due time of a running stream is kept and
    checked first. Change ``interval`` and ``due`` through :meth:`set_interval`.
    """

    def __init__(self, defaults: dict[int, float]):
        self.defaults = dict(defaults)
        self.interval = dict(defaults)
        self.due = {k: 0.0 for k in defaults}
        self._update_next()

    def _update_next(self) -> None:
        self._next = min((self.due[k] for k, i in self.interval.items() if i != math.inf), default=math.inf)

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics; False for a message we cannot stream."""
        if msg_id not in self.defaults:
            return False
        if interval_us == -1:
            self.interval[msg_id] = math.inf
        elif interval_us == 0:
            self.interval[msg_id] = self.defaults[msg_id]
        elif interval_us > 0:
            self.interval[msg_id] = interval_us * 1e-6
        else:
            return False
        self.due[msg_id] = 0.0
        self._update_next()
        return True

    def take_due(self, t: float) -> list[int]:
        """The streams due at ``t`` (s), each moved on to its next due time."""
        if t + 1e-9 < self._next:
            return []
        out = []
        for k, interval in self.interval.items():
            if interval != math.inf and t + 1e-9 >= self.due[k]:
                out.append(k)
                # Stay on the interval's grid; after a gap, restart from now.
                nxt = self.due[k] + interval
                self.due[k] = nxt if nxt > t else t + interval
        self._update_next()
        return out

    def interval_us(self, msg_id: int) -> float:
        i = self.interval.get(msg_id, math.inf)
        return -1.0 if i == math.inf else i * 1e6


def statustext_chunks(text: str) -> list[bytes]:
    """STATUSTEXT carries 50 characters; longer texts are cut at 50 here
    (ground tools show the first chunk; chunking is optional in the spec)."""
    raw = text.encode("ascii", "replace")
    return [raw[:50]]


# ---------------------------------------------------------------------- builders
@functools.lru_cache(maxsize=64)  # in every step's actuator message; a handful of (armed, mode) pairs exist
def base_mode(armed: bool, custom_mode: int) -> int:
    """HEARTBEAT.base_mode as PX4 sets it: custom mode and stabilize always,
    armed, guided in OFFBOARD, auto in the AUTO modes."""
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    if armed:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    if custom_mode == modes.MODES["OFFBOARD"]:
        base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
    elif modes.decode(custom_mode)[0] == modes.AUTO:
        base |= M.MAV_MODE_FLAG_AUTO_ENABLED
    return base


def system_state(booted: bool, state_ok: bool, degraded: bool, armed: bool) -> int:
    """MAV_STATE: BOOT before the first SITL state; CRITICAL without a usable
    state (link lost, physics diverged) or with the PPC law replaced by the
    fallback in flight; else ACTIVE armed, STANDBY disarmed."""
    if not booted:
        return M.MAV_STATE_BOOT
    if not state_ok or (armed and degraded):
        return M.MAV_STATE_CRITICAL
    return M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY


def heartbeat(armed: bool, custom_mode: int, state: int):
    return M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base_mode(armed, custom_mode), custom_mode, state, 3
    )


SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_PREARM_CHECK
)


def sys_status(
    state_ok: bool,
    prearm_ok: bool,
    degraded: bool,
    armed: bool,
    rejected,
    position_bits: tuple[int, int, int] = (0, 0, 0),
    battery: tuple[int, int, int] = (0, -1, -1),
):
    """SYS_STATUS: the sensors present, enabled and healthy. The attitude
    sensors are unhealthy without a usable SITL state, attitude stabilisation
    while the fallback flies, the pre-arm bit while a check fails; motor
    outputs are enabled while armed. errors_comm: every frame the ground
    links dropped; errors_count1-4 (autopilot-specific) by kind: signing,
    unknown message id, unknown incompatibility flag, bad CRC (docs/sitl.md),
    from ``rejected`` (the codec's counts by kind). ``position_bits``:
    (present, enabled, health) of the GNSS, position estimate, barometer and
    battery (:func:`.position_telemetry.sys_status_sensors`), or-ed in;
    ``battery``: (voltage mV, current cA, remaining %)."""
    health = SENSORS
    if not state_ok:
        health &= ~(M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_AHRS)
    if not prearm_ok:
        health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
    if armed and degraded:
        health &= ~M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    enabled = SENSORS if armed else SENSORS & ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    counts = [
        min(n, 65535)
        for n in (
            sum(rejected.values()),
            rejected["signing"],
            rejected["unknown_msgid"],
            rejected["incompat_flags"],
            rejected["bad_crc"],
        )
    ]
    present = SENSORS | position_bits[0]
    enabled |= position_bits[1]
    health |= position_bits[2]
    mv, ca, pct = battery
    return M.MAVLink_sys_status_message(present, enabled, health, 0, mv, ca, pct, 0, *counts)


def autopilot_version(sysid: int):
    """AUTOPILOT_VERSION; its capabilities are what the vehicle does take: MAVSDK
    refuses to upload a mission to a vehicle that does not claim MISSION_INT."""
    caps = (
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    )
    version = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0, FIRMWARE_VERSION_TYPE_OFFICIAL
    return M.MAVLink_autopilot_version_message(
        caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x5050434D41560000 + sysid, [0] * 18
    )


def landed_state(airframe: str, armed: bool, lpos: VehicleLocalPosition) -> LandedState:
    """ON_GROUND or IN_AIR: the quadrotor is in the air above 5 cm or moving
    vertically faster than 0.1 m/s; the rig (no position) while armed."""
    if airframe == "quadrotor":
        airborne = lpos.position_ned_m[2] < -0.05 or abs(lpos.velocity_ned_m_s[2]) > 0.1
    else:
        airborne = armed
    return LandedState.IN_AIR if airborne else LandedState.ON_GROUND


def floats(values) -> list:
    """A float vector's values as floats (an ndarray's without iterating numpy scalars)."""
    if type(values) is np.ndarray and values.dtype.char == "d":
        return values.tolist()
    return [float(v) for v in values]


def attitude(t_s: float, euler, body_rates_rad_s):
    """ATTITUDE: angles wrapped to (-pi, pi], rad; body rates, rad/s."""
    return M.MAVLink_attitude_message(_ms(t_s), *[wrap_pi(a) for a in floats(euler)], *body_rates_rad_s)


def attitude_quaternion(t_s: float, euler, body_rates_rad_s):
    q = euler_to_quat(*[wrap_pi(a) for a in floats(euler)])
    return M.MAVLink_attitude_quaternion_message(_ms(t_s), *q, *body_rates_rad_s, [0.0] * 4)


def attitude_target(t_s: float, ref, thrust: float):
    """ATTITUDE_TARGET from the reference ``[yd, yd', yd'']`` the law tracks:
    the attitude as a quaternion, the body rates of ``yd'``, the thrust."""
    yd, yd1 = floats(ref[0]), floats(ref[1])
    q = euler_to_quat(*[wrap_pi(a) for a in yd])
    rates = euler_rates_to_body_rates(tuple(yd), tuple(yd1))
    return M.MAVLink_attitude_target_message(_ms(t_s), 0, q, *rates, thrust)


def actuator_output_status(t_s: float, outputs):
    act = [0.0] * 32
    act[: len(outputs)] = [float(v) for v in outputs]
    return M.MAVLink_actuator_output_status_message(int(t_s * 1e6), (1 << len(outputs)) - 1, act)


def system_time(t_s: float):
    return M.MAVLink_system_time_message(0, _ms(t_s))


def internals(t_s: float, euler, euler_rates, ref, u, diag):
    """DEBUG_FLOAT_ARRAY "PPC": the law's internals (:data:`INTERNALS`); the
    funnel's entries NaN when ``diag`` is None (disarmed, or no PPC law)."""
    data = [math.nan] * 58
    put = lambda key, values: data.__setitem__(slice(*INTERNALS[key]), floats(values))
    put("y", euler)
    put("yd", ref[0])
    put("e", euler - ref[0])
    put("x2", euler_rates)
    put("u", u)
    if diag is not None:
        put("chi_lower", diag.lower)
        put("chi_upper", diag.upper)
        put("z1", diag.z[0])
        put("z2", diag.z[1])
        put("delta_hat", diag.delta_hat[1])
        put("w_norm", diag.w_norm[1])
        put("v", diag.v)
        put("gamma", diag.gamma)
    values = data[:INTERNALS_SIZE] + [math.nan] * (58 - INTERNALS_SIZE)
    return M.MAVLink_debug_float_array_message(int(t_s * 1e6), b"PPC", 0, values)


def headlines(t_s: float, ppc_active: bool, diag, saturation) -> list:
    """NAMED_VALUE_FLOATs: PPC_ACTIVE, and while the PPC law flies its margin
    (min over axes of 1 - |z1|), the fraction of channels at the saturation
    bound and the funnel half-widths rho per axis."""
    out = [(b"PPC_ACTIVE", 1.0 if ppc_active else 0.0)]
    if diag is not None and ppc_active:
        out.append((b"PPC_MARGIN", float(np.min(1.0 - np.abs(diag.z[0])))))
        frac = float(np.mean(np.abs(diag.v) >= saturation.bound)) if saturation.enabled else 0.0
        out.append((b"PPC_SAT", frac))
        for axis, lo, hi in zip("RPY", diag.lower, diag.upper):
            out.append((f"PPC_RHO_{axis}".encode(), float(hi - lo) / 2.0))
    ms = _ms(t_s)
    return [M.MAVLink_named_value_float_message(ms, name, value) for name, value in out]
