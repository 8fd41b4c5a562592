"""Wire facts the two processes and the ground tools share, each written once.

Numbers a MAVLink peer must agree on that pymavlink's dialect does not name
(or names by bit position only), and the layouts of the two
``DEBUG_FLOAT_ARRAY`` messages this project defines. The producers (the
autopilot's telemetry, the SITL) and the consumers (the log analysis, the
ground client, the tests) import them from here.
"""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import common as mavlink

from sitl.frames import course_over_ground

#: Component id of the SITL's ground-truth messages (HIL_STATE_QUATERNION and
#: DEBUG_FLOAT_ARRAY 'TRUTH'); the autopilot is component 1 (MAV_COMP_ID_AUTOPILOT1).
TRUTH_COMPONENT = 200

#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming or disarming past the
#: checks (the MAVLink command's documented magic number).
FORCE_ARM_MAGIC = 21196

#: SET_ATTITUDE_TARGET.type_mask bits (ATTITUDE_TARGET_TYPEMASK, from pymavlink's
#: dialect): the body roll, pitch and yaw rates, the thrust, the attitude quaternion.
IGNORE_ROLL_RATE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
IGNORE_PITCH_RATE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
IGNORE_YAW_RATE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
IGNORE_THRUST = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
IGNORE_ATTITUDE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE

#: MAV_PARAM_TYPE of the parameters this project uses.
INT32, REAL32 = mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32

#: Length of DEBUG_FLOAT_ARRAY.data (MAVLink common: float[58]).
DEBUG_FLOAT_ARRAY_LEN = 58

#: Index ranges of DEBUG_FLOAT_ARRAY 'PPC'.data (array_id 0, from the
#: autopilot), each over (roll, pitch, yaw); the rest of the 58 floats is NaN.
INTERNALS = {
    "y": (0, 3),  # attitude used by the controller, unwrapped Euler angles, rad
    "yd": (3, 6),  # reference, rad
    "e": (6, 9),  # tracking error y - yd, rad
    "chi_lower": (9, 12),  # prescribed lower bound, rad
    "chi_upper": (12, 15),  # prescribed upper bound, rad
    "z1": (15, 18),  # transformed error (26)
    "z2": (18, 21),  # second error variable
    "delta_hat": (21, 24),  # observer estimate of Delta2, rad/s^2
    "w_norm": (24, 27),  # NN weight norm per axis
    "v": (27, 30),  # commanded input
    "u": (30, 33),  # applied input
    "gamma": (33, 36),  # saturation compensator
    "x2": (36, 39),  # Euler-angle rates used by the controller, rad/s
}
INTERNALS_SIZE = 39

#: Index ranges of DEBUG_FLOAT_ARRAY 'TRUTH'.data (array_id 1, from
#: :data:`TRUTH_COMPONENT`); the rest of the 58 floats is NaN.
TRUTH = {
    "delta2": (0, 3),  # true lumped disturbance Delta2 (eq. 74), rad/s^2
    "euler": (3, 6),  # true Euler angles, rad
    "euler_rates": (6, 9),  # true Euler-angle rates, rad/s
    "position": (9, 12),  # NED position, m
    "velocity": (12, 15),  # NED velocity, m/s
}
TRUTH_SIZE = 15


def sim_time_us(t_s: float) -> int:
    """SYSTEM_TIME.time_unix_usec of the SITL's state at simulation time ``t_s``:
    the step's time in microseconds (ATTITUDE's milliseconds are too coarse above 1 kHz)."""
    return int(round(t_s * 1e6))


def time_boot_ms(t_s: float) -> int:
    """The time_boot_ms of the SITL's state messages at simulation time ``t_s`` (uint32, wraps)."""
    return int(t_s * 1000) & 0xFFFFFFFF


def sim_time_s(time_us: int) -> float:
    """The simulation time (s) the autopilot reads from a state's SYSTEM_TIME.time_unix_usec."""
    return time_us * 1e-6


def pack_floats(layout: dict, values: dict) -> list[float]:
    """DEBUG_FLOAT_ARRAY.data for ``values`` (name -> sequence) under
    ``layout``: each range filled, the rest NaN, 58 floats."""
    data = [float("nan")] * DEBUG_FLOAT_ARRAY_LEN
    for name, (start, stop) in layout.items():
        data[start:stop] = [float(v) for v in values[name]]
    return data


def encode_value(value, param_type: int) -> float:
    """The float that carries ``value`` in PARAM_VALUE / PARAM_SET: an INT32's
    bytes reinterpreted as a float (the byte-wise encoding PX4 uses)."""
    if param_type == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(carried: float, param_type: int):
    """The value a PARAM_VALUE's or PARAM_SET's float carries, for the declared type."""
    if param_type == INT32:
        return struct.unpack("<i", struct.pack("<f", carried))[0]
    return float(carried)


def param_name(raw) -> str:
    """A param_id field (bytes or str, NUL-padded to 16) as the name it holds."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


def param_id_bytes(raw) -> bytes:
    """A param_id field (bytes or str) as the at most 16 bytes sent back in PARAM_ERROR."""
    if isinstance(raw, bytes):
        return raw.split(b"\x00", 1)[0][:16]
    return str(raw).split("\x00", 1)[0].encode("ascii", "replace")[:16]


# ---------------------------------------------------------------- SITL sensors
# The SITL's GNSS and barometer reach the autopilot as PX4's simulator
# interface receives them (src/modules/simulation/simulator_mavlink,
# SimulatorMavlink.cpp: handle_message_hil_gps, update_sensors), in the state
# datagram of the step they were sampled at.

HIL_GPS = mavlink.MAVLINK_MSG_ID_HIL_GPS  # 113
HIL_SENSOR = mavlink.MAVLINK_MSG_ID_HIL_SENSOR  # 107

#: HIL_SENSOR.fields_updated of a barometer sample: PX4 takes the baro group
#: (SensorSource::BARO = absolute pressure | pressure altitude | temperature,
#: 0x1A00) only when all three bits are set; accel, gyro and mag bits stay
#: clear (the attitude and rates travel in ATTITUDE, as before).
HIL_SENSOR_BARO = (
    mavlink.HIL_SENSOR_UPDATED_ABS_PRESSURE
    | mavlink.HIL_SENSOR_UPDATED_PRESSURE_ALT
    | mavlink.HIL_SENSOR_UPDATED_TEMPERATURE
)

UINT16_UNKNOWN = 65535  # HIL_GPS eph/epv/vel/cog "unknown"
_KELVIN_0C = 273.15


def _u16(value: float, scale: float) -> int:
    if not math.isfinite(value):
        return UINT16_UNKNOWN
    return max(0, min(int(round(value * scale)), UINT16_UNKNOWN - 1))


def _i16(value: float, scale: float) -> int:
    return max(-32767, min(int(round(value * scale)), 32767)) if math.isfinite(value) else 0


def hil_gps_args(
    time_us: int,
    fix_type: int,
    satellites: int,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    velocity_ned_m_s,
    eph_m: float,
    epv_m: float,
) -> tuple:
    """HIL_GPS fields in ``hil_gps_encode`` order, from SI and degrees.

    Scalings (PX4 reads them back so): lat/lon degE7, alt mm AMSL, eph/epv cm
    (PX4: ``gps.eph = eph * 1e-2`` m, an accuracy, not MAVLink's "HDOP x 100"),
    vel and vn/ve/vd cm/s, cog cdeg [0, 36000) (UINT16_MAX unknown),
    satellites_visible (PX4's satellites_used), id 0, yaw 0 (no heading)."""
    if not math.isfinite(lat_deg):  # no fix: zeros, unknown accuracies
        return (time_us, fix_type, 0, 0, 0, UINT16_UNKNOWN, UINT16_UNKNOWN, UINT16_UNKNOWN, 0, 0, 0,
                UINT16_UNKNOWN, satellites, 0, 0)  # fmt: skip
    vn, ve, vd = (float(v) for v in velocity_ned_m_s)
    speed = math.hypot(vn, ve)
    cog = math.degrees(course_over_ground(vn, ve)) % 360.0  # NaN when still
    return (
        time_us,
        fix_type,
        int(round(lat_deg * 1e7)),
        int(round(lon_deg * 1e7)),
        int(round(alt_m * 1000.0)),
        _u16(eph_m, 100.0),
        _u16(epv_m, 100.0),
        _u16(speed, 100.0),
        _i16(vn, 100.0),
        _i16(ve, 100.0),
        _i16(vd, 100.0),
        _u16(cog, 100.0) % 36000 if math.isfinite(cog) else UINT16_UNKNOWN,
        satellites,
        0,
        0,
    )


def hil_gps_values(fields: tuple) -> dict:
    """The inverse of :func:`hil_gps_args`: HIL_GPS fields (``fieldnames``
    order) as SI and degrees; NaN where the field says unknown or there is no fix."""
    time_us, fix_type, lat, lon, alt, eph, epv, _vel, vn, ve, vd, _cog, sats = fields[:13]
    fix = fix_type >= mavlink.GPS_FIX_TYPE_2D_FIX
    nan = math.nan
    return {
        "time_us": time_us,
        "fix_type": fix_type,
        "satellites": sats,
        "lat_deg": lat * 1e-7 if fix else nan,
        "lon_deg": lon * 1e-7 if fix else nan,
        "alt_m": alt * 1e-3 if fix else nan,
        "velocity_ned_m_s": (vn * 1e-2, ve * 1e-2, vd * 1e-2) if fix else (nan, nan, nan),
        "eph_m": eph * 1e-2 if eph != UINT16_UNKNOWN else nan,
        "epv_m": epv * 1e-2 if epv != UINT16_UNKNOWN else nan,
    }


def hil_sensor_baro_args(time_us: int, pressure_pa: float, altitude_m: float, temperature_k: float) -> tuple:
    """HIL_SENSOR fields (``hil_sensor_encode`` order) of a barometer sample:
    abs_pressure hPa (PX4: ``* 100`` to Pa), pressure_alt m, temperature degC,
    fields_updated :data:`HIL_SENSOR_BARO`, id 0; the IMU fields zero."""
    return (time_us, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            pressure_pa / 100.0, 0.0, altitude_m, temperature_k - _KELVIN_0C, HIL_SENSOR_BARO, 0)  # fmt: skip


def hil_sensor_baro_values(fields: tuple) -> dict | None:
    """A HIL_SENSOR's barometer sample in SI (Pa, m, K), or None without the baro group."""
    (time_us, *_imu, abs_pressure, _diff, pressure_alt, temperature, updated, _id) = fields
    if updated & HIL_SENSOR_BARO != HIL_SENSOR_BARO:
        return None
    return {
        "time_us": time_us,
        "pressure_pa": abs_pressure * 100.0,
        "altitude_m": pressure_alt,
        "temperature_k": temperature + _KELVIN_0C,
    }
