"""Wire facts the two processes and the ground tools share, each written once.

Numbers a MAVLink peer must agree on that pymavlink's dialect does not name
(or names by bit position only), and the layouts of the two
``DEBUG_FLOAT_ARRAY`` messages this project defines. The producers (the
autopilot's telemetry, the SITL) and the consumers (the log analysis, the
ground client, the tests) import them from here.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink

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
