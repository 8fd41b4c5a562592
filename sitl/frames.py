"""Rotation conventions: quaternions, direction cosines, 3-2-1 Euler angles.

The one place they are written: the SITL's physics, the autopilot and the
ground tools all import them from here (a module of plain math beside the
physics package, so importing it loads no plant).

Frames are MAVLink's: world NED (x north, y east, z down), body FRD (x forward,
y right, z down). A quaternion q = [w, x, y, z] (Hamilton product, scalar first)
rotates body to world: v_world = q (x) [0, v_body] (x) q^*, i.e. R(q) v_body.

Euler angles are the ZYX (3-2-1) Tait-Bryan angles of MAVLink's ATTITUDE
message: R = Rz(yaw) Ry(pitch) Rx(roll), roll and yaw in (-pi, pi],
pitch in [-pi/2, pi/2]. Positive roll is right wing down, positive pitch nose
up, positive yaw clockwise seen from above (towards east from north).

Everything here is scalar math on 3- and 4-vectors (plain floats in, floats or
small new ndarrays out): the functions are called once per control step, where
numpy's per-call overhead on tiny arrays would dominate.
"""

from __future__ import annotations

import math
from math import fmod

import numpy as np

__all__ = [
    "quat_multiply",
    "quat_to_dcm",
    "quat_body_z",
    "quat_rate",
    "dcm_to_quat",
    "quat_to_euler",
    "euler_to_quat",
    "body_rates_to_euler_rates",
    "euler_rates_to_body_rates",
    "body_rates_of",
    "wrap_pi",
    "unwrap_angle",
    "course_over_ground",
    "SINGULARITY_TOLERANCE_RAD",
]

_TWO_PI = 2.0 * math.pi

SINGULARITY_TOLERANCE_RAD = 1e-6
"""Distance from pitch = +-pi/2 (gimbal lock) within which the Euler-rate map is refused, rad."""


def _four(name: str, q) -> tuple[float, float, float, float]:
    items = q.tolist() if isinstance(q, np.ndarray) else list(q)
    if len(items) != 4:
        raise ValueError(f"{name} must have 4 entries [w, x, y, z], got {q!r}")
    return items[0], items[1], items[2], items[3]


def _three(name: str, v) -> tuple[float, float, float]:
    if type(v) is tuple and len(v) == 3:  # the hot path's form: nothing to convert
        return v
    items = v.tolist() if isinstance(v, np.ndarray) else list(v)
    if len(items) != 3:
        raise ValueError(f"{name} must have 3 entries, got {v!r}")
    return items[0], items[1], items[2]


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product a (x) b, a new (4,) ndarray.

        (a (x) b)_w   = a_w b_w - a_v . b_v
        (a (x) b)_xyz = a_w b_v + b_w a_v + a_v x b_v

    Composition of rotations: if a rotates frame B to A and b rotates C to B,
    a (x) b rotates C to A.
    """
    aw, ax, ay, az = _four("a", a)
    bw, bx, by, bz = _four("b", b)
    return np.array(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        )
    )


def quat_to_dcm(q) -> np.ndarray:
    """Direction cosine matrix R(q), body FRD -> world NED, a new (3, 3) ndarray.

    With s = 2 / |q|^2 (so q need not be exactly unit; it must be non-zero):

        R = [[1 - s(y^2+z^2),  s(xy - wz),      s(xz + wy)    ],
             [s(xy + wz),      1 - s(x^2+z^2),  s(yz - wx)    ],
             [s(xz - wy),      s(yz + wx),      1 - s(x^2+y^2)]]

    Column j is body axis j expressed in NED; v_ned = R @ v_frd.
    """
    w, x, y, z = _four("q", q)
    n2 = w * w + x * x + y * y + z * z
    if not n2 > 0.0 or not math.isfinite(n2):
        raise ValueError(f"q must be a finite, non-zero quaternion, got {q!r}")
    s = 2.0 / n2
    return np.array(
        (
            (1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)),
            (s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)),
            (s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)),
        )
    )


def quat_body_z(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    """The body z axis (FRD: down) in NED for a unit q: the third column of
    :func:`quat_to_dcm` with s = 2, ``(2(xz + wy), 2(yz - wx), 1 - 2(x^2 + y^2))``.
    Floats in, a tuple out (the quadrotor's derivative calls it each stage)."""
    return 2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy)


def quat_rate(qw, qx, qy, qz, wx, wy, wz) -> tuple[float, float, float, float]:
    """q' = 1/2 q (x) [0, omega] (:func:`quat_multiply`), body rates omega in
    rad/s (FRD): the attitude kinematics, floats in, a tuple out."""
    return (
        0.5 * (-qx * wx - qy * wy - qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy + qz * wx - qx * wz),
        0.5 * (qw * wz + qx * wy - qy * wx),
    )


def dcm_to_quat(r) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) with w >= 0 of a rotation matrix ``r`` (body
    FRD -> world NED, ``r[i][j]``, the inverse of :func:`quat_to_dcm` for a
    unit q), by Shepperd's method: the largest of 4w^2, 4x^2, 4y^2, 4z^2,

        4w^2 = 1 + tr R,   4x^2 = 1 + R11 - R22 - R33   (and so on),

    gives one component by a square root and the others from the off-diagonal
    sums and differences divided by it, so nothing is divided by a small number.
    """
    tr = r[0][0] + r[1][1] + r[2][2]
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = (0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    elif r[0][0] > r[1][1] and r[0][0] > r[2][2]:
        s = math.sqrt(1.0 + r[0][0] - r[1][1] - r[2][2]) * 2.0
        q = ((r[2][1] - r[1][2]) / s, 0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s)
    elif r[1][1] > r[2][2]:
        s = math.sqrt(1.0 + r[1][1] - r[0][0] - r[2][2]) * 2.0
        q = ((r[0][2] - r[2][0]) / s, (r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s)
    else:
        s = math.sqrt(1.0 + r[2][2] - r[0][0] - r[1][1]) * 2.0
        q = ((r[1][0] - r[0][1]) / s, (r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s)
    if q[0] < 0.0:
        q = tuple(-c for c in q)
    return tuple(float(c) for c in q)


def wrap_pi(a):
    """Angle a (rad) wrapped into (-pi, pi]; a float for a scalar, a new ndarray for an array.

    Scalars use :func:`wrap_pi_float`, which is exact (no rounding beyond that
    of the float 2 pi), so wrap_pi(a) == a for every a already in (-pi, pi].
    """
    if isinstance(a, float) or np.ndim(a) == 0:  # a float (numpy's too) without asking numpy
        return wrap_pi_float(float(a))
    a = np.asarray(a, dtype=float)
    r = a - _TWO_PI * np.round(a / _TWO_PI)
    r = np.where(r <= -math.pi, r + _TWO_PI, r)
    return np.where(r > math.pi, r - _TWO_PI, r)


def wrap_pi_float(a: float) -> float:
    """:func:`wrap_pi` of one float, in plain arithmetic (the compiled
    kernels inline it): ``math.remainder(a, 2 pi)``, the IEEE remainder (in
    [-pi, pi], the quotient rounded half to even), built from ``fmod``, then
    -pi moved to +pi. Both are exact, so the two agree bit for bit
    (``tests/test_frames.py``); non-finite ``a`` fails as ``math.fmod`` does."""
    r = fmod(a, _TWO_PI)  # exact: a - trunc(a / 2 pi) 2 pi, |r| < 2 pi
    m = abs(r)
    # past half the divisor, or on it with an odd quotient (fmod by 4 pi tells): the next quotient
    if m > math.pi or (m == math.pi and abs(fmod(a, 2.0 * _TWO_PI)) != m):
        r -= math.copysign(_TWO_PI, r)  # exact (Sterbenz): pi <= |r| < 2 pi
    return r + _TWO_PI if r <= -math.pi else r


def unwrapped(previous: float, wrapped: float) -> float:
    """``previous + wrap_pi(wrapped - previous)`` of finite floats, in plain
    arithmetic (:func:`unwrap_angle` checks its arguments first)."""
    return previous + wrap_pi_float(wrapped - previous)


def course_over_ground(v_north: float, v_east: float) -> float:
    """The direction of horizontal motion, rad clockwise from north (toward
    east), in (-pi, pi]: atan2(v_E, v_N) of an NED velocity (m/s); NaN when
    the horizontal speed is 0, where no direction is defined. The SITL's
    HIL_GPS, its GNSS fix and the autopilot's GPS_RAW_INT all take it from here."""
    return math.atan2(v_east, v_north) if math.hypot(v_north, v_east) > 0.0 else math.nan


def unwrap_angle(previous_unwrapped: float, wrapped: float) -> float:
    """The angle congruent to ``wrapped`` mod 2 pi that is nearest ``previous_unwrapped``, rad.

        unwrap(a_prev, a) = a_prev + wrap_pi(a - a_prev)

    Feeding each new wrapped sample (e.g. MAVLink yaw in (-pi, pi]) with the
    previous result gives a continuous angle across the +-180 deg cut, provided
    consecutive samples differ by less than pi.
    """
    prev = float(previous_unwrapped)
    a = float(wrapped)
    if not (math.isfinite(prev) and math.isfinite(a)):
        raise ValueError(f"angles must be finite, got previous_unwrapped={previous_unwrapped!r}, wrapped={wrapped!r}")
    return unwrapped(prev, a)


def quat_to_euler(q) -> tuple[float, float, float]:
    """ZYX (3-2-1) Euler angles (roll, pitch, yaw) of q, rad, as in MAVLink ATTITUDE.

    With the (scale-invariant) entries of R(q) times |q|^2:

        roll  = atan2(R32, R33) = atan2(2(wx + yz), w^2 - x^2 - y^2 + z^2)
        pitch = atan2(-R31, hypot(R11, R21)) = asin(2(wy - xz) / |q|^2)
        yaw   = atan2(R21, R11) = atan2(2(wz + xy), w^2 + x^2 - y^2 - z^2)

    The atan2/hypot form of pitch keeps full precision near +-pi/2, where asin
    loses half the digits. roll and yaw are in (-pi, pi], pitch in [-pi/2, pi/2].
    At pitch = +-pi/2 roll and yaw are not separately defined; the formulas
    then return some valid split.
    """
    w, x, y, z = _four("q", q)
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    r11 = ww + xx - yy - zz
    r21 = 2.0 * (w * z + x * y)
    r31 = 2.0 * (x * z - w * y)
    r32 = 2.0 * (w * x + y * z)
    r33 = ww - xx - yy + zz
    roll = math.atan2(r32, r33)
    pitch = math.atan2(-r31, math.hypot(r11, r21))
    yaw = math.atan2(r21, r11)
    # atan2 returns -pi for (-0.0, negative); the MAVLink range is (-pi, pi].
    if roll <= -math.pi:
        roll = math.pi
    if yaw <= -math.pi:
        yaw = math.pi
    return roll, pitch, yaw


def euler_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Unit quaternion [w, x, y, z] of R = Rz(yaw) Ry(pitch) Rx(roll), a new (4,) ndarray.

    q = q_z(yaw) (x) q_y(pitch) (x) q_x(roll); with c. = cos(./2), s. = sin(./2):

        w = cr cp cy + sr sp sy      x = sr cp cy - cr sp sy
        y = cr sp cy + sr cp sy      z = cr cp sy - sr sp cy
    """
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return np.array(_half_angle_products(cr, sr, cp, sp, cy, sy))


def _half_angle_products(cr, sr, cp, sp, cy, sy) -> tuple:
    """(w, x, y, z) of :func:`euler_to_quat` from the half angles' cosines and
    sines: floats, or arrays of them (the same products in the same order, so
    the same bits either way)."""
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_to_quat_rows(angles: np.ndarray) -> np.ndarray:
    """:func:`euler_to_quat` of each row (roll, pitch, yaw) of ``angles`` (k, 3),
    as a (k, 4) array, bit for bit: the same libm ``cos``/``sin`` (``math``'s,
    not numpy's own, which may round otherwise) and the same products."""
    half = (0.5 * np.asarray(angles, dtype=float)).ravel().tolist()
    c = np.fromiter(map(math.cos, half), float, len(half)).reshape(-1, 3)
    s = np.fromiter(map(math.sin, half), float, len(half)).reshape(-1, 3)
    return np.stack(_half_angle_products(c[:, 0], s[:, 0], c[:, 1], s[:, 1], c[:, 2], s[:, 2]), axis=1)


def body_rates_to_euler_rates(euler, omega) -> tuple[float, float, float]:
    """Euler-angle rates (roll', pitch', yaw') from body rates omega = [p, q, r], rad/s.

    3-2-1 kinematics, phi = roll, theta = pitch:

        [phi'  ]   [1  sin(phi) tan(theta)  cos(phi) tan(theta)] [p]
        [theta'] = [0  cos(phi)             -sin(phi)          ] [q]
        [psi'  ]   [0  sin(phi)/cos(theta)  cos(phi)/cos(theta)] [r]

    Singular at theta = +-pi/2 (gimbal lock: roll and yaw axes align).

    Args:
        euler: (roll, pitch, yaw), rad.
        omega: body rates (3,), FRD, rad/s.

    Raises:
        ValueError: if |cos(theta)| < sin(1e-6), i.e. pitch within
            ``SINGULARITY_TOLERANCE_RAD`` of +-pi/2 (mod pi).
    """
    phi, theta, _ = _three("euler", euler)
    p, q, r = _three("omega", omega)
    ct = math.cos(theta)
    if gimbal_locked(ct):
        raise ValueError(
            f"euler pitch {theta!r} rad is within {SINGULARITY_TOLERANCE_RAD} rad of +-pi/2, "
            "where the 3-2-1 Euler-rate map is singular"
        )
    return euler_rate_map(phi, theta, ct, p, q, r)


def gimbal_locked(cos_pitch: float) -> bool:
    """|cos(pitch)| < sin(:data:`SINGULARITY_TOLERANCE_RAD`): where
    :func:`body_rates_to_euler_rates` is not defined. Plain arithmetic."""
    return abs(cos_pitch) < math.sin(SINGULARITY_TOLERANCE_RAD)


def euler_rate_map(phi: float, theta: float, cos_theta: float, p: float, q: float, r: float):
    """:func:`body_rates_to_euler_rates` of floats away from gimbal lock, with
    ``cos_theta`` = cos(theta) already taken. Plain arithmetic: the compiled
    kernels inline it."""
    sphi, cphi = math.sin(phi), math.cos(phi)
    q_r = sphi * q + cphi * r  # the body-rate part along the yaw gimbal
    return p + math.tan(theta) * q_r, cphi * q - sphi * r, q_r / cos_theta


def euler_rates_to_body_rates(euler, euler_rates) -> np.ndarray:
    """Body rates [p, q, r] (FRD, rad/s) from Euler-angle rates (roll', pitch', yaw'), a new (3,) ndarray.

    The inverse of :func:`body_rates_to_euler_rates`:

        [p]   [1   0          -sin(theta)         ] [phi'  ]
        [q] = [0   cos(phi)   sin(phi) cos(theta) ] [theta']
        [r]   [0  -sin(phi)   cos(phi) cos(theta) ] [psi'  ]

    This direction is defined everywhere (no division), so it does not raise;
    at theta = +-pi/2 the matrix is rank 2 and cannot be inverted back.
    """
    return np.array(body_rates_of(euler, euler_rates))


def body_rates_of(euler, euler_rates) -> tuple[float, float, float]:
    """:func:`euler_rates_to_body_rates` as a tuple of floats (the SITL's state, every step)."""
    phi, theta, _ = _three("euler", euler)
    dphi, dtheta, dpsi = _three("euler_rates", euler_rates)
    return body_rate_map(phi, theta, dphi, dtheta, dpsi)


def body_rate_map(phi: float, theta: float, dphi: float, dtheta: float, dpsi: float):
    """:func:`body_rates_of` of floats. Plain arithmetic: the compiled kernels inline it."""
    sphi, cphi = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    return (
        dphi - st * dpsi,
        cphi * dtheta + sphi * ct * dpsi,
        -sphi * dtheta + cphi * ct * dpsi,
    )
