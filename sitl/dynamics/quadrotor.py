"""6-DOF rigid-body quadrotor with four first-order motors, PX4 "quad x" layout.

State X (17,), MAVLink frames (world NED, body FRD):

    X = [p (3, m, NED), v (3, m/s, NED), q (4, [w, x, y, z], body -> world),
         omega (3, rad/s, FRD), w_m (4, motor speeds, rad/s)]

Input: normalised motor commands c (4,), clipped to [0, 1].

Geometry (PX4 quad x numbering and spin directions; d = l / sqrt(2)):

    motor  position (x fwd, y right)  spin seen from above
      1    (+d, +d) front right       CCW
      2    (-d, -d) rear left         CCW
      3    (+d, -d) front left        CW
      4    (-d, +d) rear right        CW

Motors: w_m_i' = (w_max c_i - w_m_i) / tau_m, so the commanded *speed* is linear
in c and the static thrust T_i = k_f w_m_i^2 is quadratic in c
(T_i = T_max c_i^2). This is how PX4's Gazebo motor plugin maps an actuator
output to a rotor speed; in PX4's thrust-curve terms it is THR_MDL_FAC = 1
(rel_thrust = rel_signal^2). A mixer that allocates thrusts must therefore
command c_i = sqrt(T_i / T_max) (see :func:`thrust_to_command`).

Forces and torques (r_i = (x_i, y_i, 0) the rotor positions, thrust -T_i e_z):

    tau = sum_i r_i x (-T_i e_z) = sum_i (-y_i T_i, x_i T_i, 0) + (0, 0, tau_z)
    tau_x = d (-T1 + T2 + T3 - T4)    left rotors (y < 0) roll right wing down
    tau_y = d ( T1 - T2 + T3 - T4)    front rotors pitch nose up
    tau_z = kappa (T1 + T2 - T3 - T4),  kappa = k_m / k_f (m)

Yaw reaction sign. FRD z points down, so a propeller spinning CCW seen from
above has angular velocity along -z. Air drag on it acts along +z; the motor
drives it with a torque along -z to hold its speed, and the equal and opposite
reaction on the airframe is along +z: a positive (clockwise seen from above)
yaw torque Q_i = +k_m w_i^2. CW rotors give -k_m w_i^2. This matches PX4's
control allocator (CA_ROTORn_KM > 0 for CCW rotors) and Gazebo's motor plugin
(moment = -turning_direction * k_m * T in FLU, turning_direction = +1 for CCW).

Dynamics (in the air):

    p' = v
    v' = g e_z + R(q) (-(sum_i T_i) e_z) / m - c_d v / m
    q' = 1/2 q (x) [0, omega]
    J omega' = tau - omega x J omega + tau_dist(t, X)
    w_m' = (w_max c - w_m) / tau_m

Not modelled: rotor inertia (gyroscopic and motor-acceleration torques),
blade flapping, rotor drag, rotational air damping, ground effect.

Ground contact. The ground is the plane p_z = 0 (NED, so the air is p_z < 0).
The vehicle is *held* by the ground when p_z >= 0, v_z >= 0 and the free
vertical acceleration a_z (gravity, thrust, drag) is >= 0, i.e. it is on or in
the ground, not rising, and thrust does not exceed its weight component. Held,
the ground supplies whatever force and torque keep it there: v_z' = 0, and the
horizontal velocity and body rates decay with time constant tau_g
(v_xy' = -v_xy / tau_g, omega' = -omega / tau_g), motor and disturbance torques
being absorbed by the landing gear. Impacts are inelastic: after every step the
caller applies :func:`normalise_state`, which clamps p_z to 0 and a downward v_z
to 0. A vehicle at rest on the ground with motors off therefore has X' = 0
exactly, and lift-off happens as soon as thrust exceeds weight (a_z < 0).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from ..checks import non_negative, positive, positive_triple, readonly
from ..disturbances import NoDisturbance
from ..frames import euler_to_quat, quat_body_z, quat_rate, quat_to_euler

__all__ = [
    "QuadrotorParams",
    "allocation_matrix",
    "hover_command",
    "hover_motor_speed",
    "motor_thrusts",
    "thrust_to_command",
    "derivative",
    "normalise_state",
    "initial_state",
    "QuadrotorModel",
    "QuadrotorPlant",
    "STATE_SIZE",
    "ENTRY_NAME",
]

TorqueDisturbance = Callable[[float, np.ndarray], np.ndarray]

STATE_SIZE = 17
"""Length of the state X = [p (3), v (3), q (4), omega (3), w_m (4)]."""

# Slices of X, for readers (the hot path unpacks scalars instead).
POSITION, VELOCITY, QUATERNION, RATES, MOTORS = (
    slice(0, 3),
    slice(3, 6),
    slice(6, 10),
    slice(10, 13),
    slice(13, 17),
)

HOVER_MARGIN = 1.2
"""Required ratio of maximum total thrust to weight (below it the vehicle cannot manoeuvre)."""


class _Coefficients(NamedTuple):
    """Scalars of the hot path, derived once per parameter set.

    :func:`derivative` unpacks these positionally: keep its unpack in this order.
    """

    k_f: float
    w_max: float
    inv_tau_m: float
    inv_mass: float
    drag_per_mass: float
    g: float
    d: float
    kappa: float
    inv_jx: float
    inv_jy: float
    inv_jz: float
    jy_minus_jz: float
    jz_minus_jx: float
    jx_minus_jy: float
    ground: bool
    inv_tau_g: float


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters of the quadrotor; defaults are a ~1.5 kg, 0.25 m-arm vehicle.

    Attributes:
        mass_kg: m, kg, > 0. Default 1.5: PX4 Gazebo "iris".
        inertia_kg_m2: principal inertias (Jx, Jy, Jz) about FRD, kg m^2, each > 0
            (the body axes are taken as principal). Default (0.029125, 0.029125,
            0.055225): PX4 Gazebo "iris".
        arm_length_m: l, centre to rotor axis, m, > 0; rotors at +-45 deg.
            Default 0.25: PX4 Gazebo "x500" (rotors at (+-0.174, +-0.174) m,
            l = 0.246 m), rounded.
        thrust_coefficient: k_f, T = k_f w^2, N/(rad/s)^2, > 0. Default 5.84e-6:
            "iris" motorConstant.
        moment_ratio_m: kappa = k_m / k_f, reaction torque per thrust, m, >= 0.
            Default 0.016: "x500" momentConstant (iris has 0.06, which is high
            for its propellers).
        max_motor_speed_rad_s: w_max, rotor speed at c = 1, rad/s, > 0.
            Default 1100: "iris" maxRotVelocity.
        motor_time_constant_s: tau_m, s, > 0. Default 0.02: a round number
            between the Gazebo plugins' timeConstantUp 0.0125 and
            timeConstantDown 0.025 (one constant keeps the motor linear).
        linear_drag_n_s_m: c_d, translational drag force per speed, N/(m/s),
            >= 0. Default 0.1: a round-number choice.
        gravity_m_s2: g, m/s^2, >= 0 (0 for free-space tests). Default
            9.80665 (standard gravity).
        ground_contact: whether the ground plane p_z = 0 exists. Default True.
        ground_damping_s: tau_g, decay time of horizontal velocity and body
            rates while held by the ground, s, > 0. Default 0.02: a round-number
            choice, fast against the dynamics yet stable for RK4 steps up to
            ~0.05 s (2.78 tau_g).

    Raises:
        ValueError: naming the field, for a non-finite or out-of-range value, or
            if 4 k_f w_max^2 <= 1.2 m g (the vehicle could not hover with margin).
    """

    mass_kg: float = 1.5
    inertia_kg_m2: tuple[float, float, float] = (0.029125, 0.029125, 0.055225)
    arm_length_m: float = 0.25
    thrust_coefficient: float = 5.84e-6
    moment_ratio_m: float = 0.016
    max_motor_speed_rad_s: float = 1100.0
    motor_time_constant_s: float = 0.02
    linear_drag_n_s_m: float = 0.1
    gravity_m_s2: float = 9.80665
    ground_contact: bool = True
    ground_damping_s: float = 0.02

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "mass_kg", positive("mass_kg", self.mass_kg))
        s(self, "inertia_kg_m2", positive_triple("inertia_kg_m2", self.inertia_kg_m2))
        s(self, "arm_length_m", positive("arm_length_m", self.arm_length_m))
        s(self, "thrust_coefficient", positive("thrust_coefficient", self.thrust_coefficient))
        s(self, "moment_ratio_m", non_negative("moment_ratio_m", self.moment_ratio_m))
        s(self, "max_motor_speed_rad_s", positive("max_motor_speed_rad_s", self.max_motor_speed_rad_s))
        s(self, "motor_time_constant_s", positive("motor_time_constant_s", self.motor_time_constant_s))
        s(self, "linear_drag_n_s_m", non_negative("linear_drag_n_s_m", self.linear_drag_n_s_m))
        s(self, "gravity_m_s2", non_negative("gravity_m_s2", self.gravity_m_s2))
        if not isinstance(self.ground_contact, bool):
            raise ValueError(f"ground_contact must be a bool, got {self.ground_contact!r}")
        s(self, "ground_damping_s", positive("ground_damping_s", self.ground_damping_s))
        weight = self.mass_kg * self.gravity_m_s2
        if self.max_total_thrust_n <= HOVER_MARGIN * weight:
            raise ValueError(
                f"thrust_coefficient, max_motor_speed_rad_s: maximum total thrust 4 k_f w_max^2 = "
                f"{self.max_total_thrust_n:.4g} N must exceed {HOVER_MARGIN} x weight m g = "
                f"{HOVER_MARGIN * weight:.4g} N (mass_kg = {self.mass_kg}), else the vehicle cannot hover with margin"
            )

    @property
    def moment_coefficient(self) -> float:
        """k_m = kappa k_f, Q = k_m w^2, N m/(rad/s)^2."""
        return self.moment_ratio_m * self.thrust_coefficient

    @property
    def max_motor_thrust_n(self) -> float:
        """T_max = k_f w_max^2, one motor at c = 1, N."""
        return self.thrust_coefficient * self.max_motor_speed_rad_s**2

    @property
    def max_total_thrust_n(self) -> float:
        """4 T_max, N."""
        return 4.0 * self.max_motor_thrust_n

    @cached_property
    def _c(self) -> _Coefficients:
        jx, jy, jz = self.inertia_kg_m2
        return _Coefficients(
            k_f=self.thrust_coefficient,
            w_max=self.max_motor_speed_rad_s,
            inv_tau_m=1.0 / self.motor_time_constant_s,
            inv_mass=1.0 / self.mass_kg,
            drag_per_mass=self.linear_drag_n_s_m / self.mass_kg,
            g=self.gravity_m_s2,
            d=self.arm_length_m / math.sqrt(2.0),
            kappa=self.moment_ratio_m,
            inv_jx=1.0 / jx,
            inv_jy=1.0 / jy,
            inv_jz=1.0 / jz,
            jy_minus_jz=jy - jz,
            jz_minus_jx=jz - jx,
            jx_minus_jy=jx - jy,
            ground=self.ground_contact,
            inv_tau_g=1.0 / self.ground_damping_s,
        )


def allocation_matrix(p: QuadrotorParams) -> np.ndarray:
    """A with [T_total, tau_x, tau_y, tau_z] = A [T1, T2, T3, T4], a new (4, 4) ndarray.

        A = [[ 1,      1,      1,      1    ],     N
             [-d,      d,      d,     -d    ],     m      (d = l / sqrt(2))
             [ d,     -d,      d,     -d    ],     m
             [ kappa,  kappa, -kappa, -kappa]]     m      (kappa = k_m / k_f)

    Thrusts in N, torques in N m about FRD body axes (see the module docstring
    for the geometry and the yaw sign).
    """
    d, k = p._c.d, p._c.kappa
    return np.array(
        (
            (1.0, 1.0, 1.0, 1.0),
            (-d, d, d, -d),
            (d, -d, d, -d),
            (k, k, -k, -k),
        )
    )


def hover_motor_speed(p: QuadrotorParams) -> float:
    """Motor speed at which four equal thrusts carry the weight, sqrt(m g / (4 k_f)), rad/s."""
    return math.sqrt(p.mass_kg * p.gravity_m_s2 / (4.0 * p.thrust_coefficient))


def hover_command(p: QuadrotorParams) -> float:
    """Normalised command c_h with 4 k_f (w_max c_h)^2 = m g, i.e. hover_motor_speed / w_max."""
    return hover_motor_speed(p) / p.max_motor_speed_rad_s


def motor_thrusts(x: np.ndarray, p: QuadrotorParams) -> np.ndarray:
    """Thrusts T_i = k_f w_m_i^2 of state ``x`` (17,), a new (4,) ndarray, N."""
    w = np.asarray(x, dtype=float)[MOTORS]
    return p.thrust_coefficient * w * w


def thrust_to_command(thrust_n, p: QuadrotorParams) -> np.ndarray:
    """Steady-state command giving thrusts ``thrust_n`` (4,), N: c = sqrt(T / T_max), clipped to [0, 1].

    The inverse of the static motor map T = T_max c^2 (what a mixer needs).
    """
    t = np.clip(np.asarray(thrust_n, dtype=float) / p.max_motor_thrust_n, 0.0, 1.0)
    return np.sqrt(t)


def _floats(v) -> list:
    # tolist() hands back Python floats: scalar arithmetic on those is several
    # times faster than on numpy float64 items.
    return v.tolist() if isinstance(v, np.ndarray) else [float(e) for e in v]


def derivative(
    t: float,
    x: np.ndarray,
    c: np.ndarray,
    p: QuadrotorParams,
    torque_disturbance: TorqueDisturbance | None = None,
) -> np.ndarray:
    """X' of the quadrotor (module docstring), a new (17,) ndarray.

    Args:
        t: time, s.
        x: state (17,) = [p, v, q, omega, w_m] (m, m/s, -, rad/s, rad/s).
        c: motor commands (4,), clipped to [0, 1]; must be finite.
        p: parameters.
        torque_disturbance: optional ``d(t, x) -> (3,)``, an external body
            torque in N m (FRD), added to J omega' in the air.

    Raises:
        ValueError: if ``x`` does not have 17 entries, ``c`` 4, or ``c`` holds
            a NaN or infinity (a broken command is an error, not "motor off").
    """
    (_, _, pz, vn, ve, vd, qw, qx, qy, qz, wx, wy, wz, m1, m2, m3, m4) = _floats(x)
    c1, c2, c3, c4 = _floats(c)
    if not math.isfinite(c1 + c2 + c3 + c4):
        raise ValueError(f"motor commands must be finite, got {c!r}")
    # Clip to [0, 1] inline: four helper calls would cost more than the rest of a line.
    c1 = 0.0 if c1 < 0.0 else (1.0 if c1 > 1.0 else c1)
    c2 = 0.0 if c2 < 0.0 else (1.0 if c2 > 1.0 else c2)
    c3 = 0.0 if c3 < 0.0 else (1.0 if c3 > 1.0 else c3)
    c4 = 0.0 if c4 < 0.0 else (1.0 if c4 > 1.0 else c4)
    # One tuple unpack is cheaper than sixteen attribute look-ups.
    (kf, wm, inv_tau, inv_mass, drag, g, d, kappa, inv_jx, inv_jy, inv_jz, jy_jz, jz_jx, jx_jy, ground, damp) = p._c
    t1, t2, t3, t4 = kf * m1 * m1, kf * m2 * m2, kf * m3 * m3, kf * m4 * m4

    # Specific thrust -T/m along body z, rotated to NED by the third column of R(q).
    f = -(t1 + t2 + t3 + t4) * inv_mass
    zn, ze, zd = quat_body_z(qw, qx, qy, qz)
    an = f * zn - drag * vn
    ae = f * ze - drag * ve
    ad = g + f * zd - drag * vd

    if ground and pz >= 0.0 and vd >= 0.0 and ad >= 0.0:
        # Held by the ground: the normal force cancels a_z, friction and the
        # landing gear bleed off the rest (module docstring, "Ground contact").
        an, ae, ad = -damp * vn, -damp * ve, 0.0
        dwx, dwy, dwz = -damp * wx, -damp * wy, -damp * wz
    else:
        tx = d * (-t1 + t2 + t3 - t4)
        ty = d * (t1 - t2 + t3 - t4)
        tz = kappa * (t1 + t2 - t3 - t4)
        if torque_disturbance is not None:
            ex, ey, ez = _floats(torque_disturbance(t, x))
            tx += ex
            ty += ey
            tz += ez
        # J omega' = tau - omega x J omega, J diagonal.
        dwx = (tx + jy_jz * wy * wz) * inv_jx
        dwy = (ty + jz_jx * wz * wx) * inv_jy
        dwz = (tz + jx_jy * wx * wy) * inv_jz

    dqw, dqx, dqy, dqz = quat_rate(qw, qx, qy, qz, wx, wy, wz)
    return np.array(
        (
            vn,
            ve,
            vd,
            an,
            ae,
            ad,
            dqw,
            dqx,
            dqy,
            dqz,
            dwx,
            dwy,
            dwz,
            (wm * c1 - m1) * inv_tau,
            (wm * c2 - m2) * inv_tau,
            (wm * c3 - m3) * inv_tau,
            (wm * c4 - m4) * inv_tau,
        )
    )


def normalise_state(x: np.ndarray, ground_contact: bool = True) -> np.ndarray:
    """The state after an integration step made consistent, a new (17,) ndarray.

    * q <- q / |q| (the integrator does not know q lives on the unit sphere);
    * with ``ground_contact``: p_z <- min(p_z, 0) and, if the vehicle was at or
      below the ground, v_z <- min(v_z, 0) (an inelastic impact).

    Call it after every step, e.g. ``x = normalise_state(rk4_step(...))``.

    Raises:
        ValueError: if ``x`` does not have 17 entries or |q| is 0 or not finite.
    """
    out = np.array(x, dtype=float)
    if out.shape != (STATE_SIZE,):
        raise ValueError(f"x must have shape ({STATE_SIZE},), got {out.shape}")
    qw, qx, qy, qz = out[QUATERNION].tolist()
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if not (n > 0.0 and math.isfinite(n)):
        raise ValueError(f"attitude quaternion must be finite and non-zero, got {out[QUATERNION]!r}")
    s = 1.0 / n
    out[QUATERNION] = (qw * s, qx * s, qy * s, qz * s)
    if ground_contact and out[2] >= 0.0:
        out[2] = 0.0
        if out[5] > 0.0:
            out[5] = 0.0
    return out


def initial_state(
    p: QuadrotorParams,
    position=(0.0, 0.0, 0.0),
    euler=(0.0, 0.0, 0.0),
    on_ground: bool = True,
) -> np.ndarray:
    """A state at rest, a new (17,) ndarray.

    Args:
        p: parameters (for the hover motor speed).
        position: NED position (3,), m.
        euler: (roll, pitch, yaw), rad.
        on_ground: True: resting on the ground, motors stopped; position[2]
            must then be 0. False: in the air, motors spinning at the hover
            speed (so a hover command holds it); position[2] must be < 0 when
            ``p.ground_contact``.

    Raises:
        ValueError: for a position or euler of the wrong length or not finite,
            or a height inconsistent with ``on_ground``.
    """
    pos = [float(v) for v in position]
    ang = [float(v) for v in euler]
    if len(pos) != 3 or not all(map(math.isfinite, pos)):
        raise ValueError(f"position must be 3 finite floats (NED, m), got {position!r}")
    if len(ang) != 3 or not all(map(math.isfinite, ang)):
        raise ValueError(f"euler must be 3 finite floats (roll, pitch, yaw, rad), got {euler!r}")
    if on_ground and pos[2] != 0.0:
        raise ValueError(f"position z must be 0 (the ground) when on_ground, got {pos[2]!r}")
    if not on_ground and p.ground_contact and pos[2] >= 0.0:
        raise ValueError(f"position z must be < 0 (NED, above the ground) when not on_ground, got {pos[2]!r}")
    x = np.zeros(STATE_SIZE)
    x[POSITION] = pos
    x[QUATERNION] = euler_to_quat(*ang)
    if not on_ground:
        x[MOTORS] = hover_motor_speed(p)
    return x


class QuadrotorModel:
    """What the attitude controller is given about the airframe: J and the allocation A."""

    def __init__(self, params: QuadrotorParams = QuadrotorParams()) -> None:
        if not isinstance(params, QuadrotorParams):
            raise TypeError(f"params must be QuadrotorParams, got {type(params).__name__}")
        self.params = params
        self._j = readonly(np.diag(params.inertia_kg_m2))
        self._a = readonly(allocation_matrix(params))

    def inertia(self) -> np.ndarray:
        """J = diag(Jx, Jy, Jz), (3, 3), kg m^2, read-only and cached."""
        return self._j

    def allocation_matrix(self) -> np.ndarray:
        """A (4, 4) of :func:`allocation_matrix`, read-only and cached."""
        return self._a


class QuadrotorPlant:
    """The true quadrotor: params ``p`` and an external body torque d(t, x) -> (3,), N m.

    ``torque_disturbance`` defaults to none; it is probed once at construction
    to check it returns shape (3,). Advance with
    ``x = plant.normalise(zoh_step(plant.derivative, t, x, c, dt))``.
    """

    state_size = STATE_SIZE
    input_size = 4

    def __init__(
        self, p: QuadrotorParams = QuadrotorParams(), torque_disturbance: TorqueDisturbance | None = None
    ) -> None:
        if not isinstance(p, QuadrotorParams):
            raise TypeError(f"p must be QuadrotorParams, got {type(p).__name__}")
        if torque_disturbance is not None:
            shape = np.shape(torque_disturbance(0.0, initial_state(p)))
            if shape != (3,):
                raise ValueError(f"torque_disturbance must return shape (3,), got {shape}")
        self.p = p
        # None on the hot path skips a call per derivative; the NoDisturbance
        # stands in for reporting.
        self._dist = torque_disturbance
        self.torque_disturbance = torque_disturbance if torque_disturbance is not None else NoDisturbance(width=3)

    def derivative(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """X' (17,) for motor commands ``u`` (4,); see :func:`derivative`."""
        return derivative(t, x, u, self.p, self._dist)

    def normalise(self, x: np.ndarray) -> np.ndarray:
        """:func:`normalise_state` with this plant's ground setting."""
        return normalise_state(x, self.p.ground_contact)

    def initial_state(self, position=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), on_ground: bool = True) -> np.ndarray:
        """:func:`initial_state` for this plant's parameters."""
        return initial_state(self.p, position, euler, on_ground)

    @staticmethod
    def euler(x: np.ndarray) -> tuple[float, float, float]:
        """(roll, pitch, yaw) of the state's attitude, rad (MAVLink ATTITUDE convention)."""
        return quat_to_euler(np.asarray(x, dtype=float)[QUATERNION])

    @staticmethod
    def quaternion(x: np.ndarray) -> np.ndarray:
        """q [w, x, y, z], body -> NED, a new (4,) ndarray."""
        return np.array(x, dtype=float)[QUATERNION]

    @staticmethod
    def body_rates(x: np.ndarray) -> np.ndarray:
        """omega, FRD, rad/s, a new (3,) ndarray."""
        return np.array(x, dtype=float)[RATES]

    @staticmethod
    def position_ned(x: np.ndarray) -> np.ndarray:
        """p, NED, m, a new (3,) ndarray."""
        return np.array(x, dtype=float)[POSITION]

    @staticmethod
    def velocity_ned(x: np.ndarray) -> np.ndarray:
        """v, NED, m/s, a new (3,) ndarray."""
        return np.array(x, dtype=float)[VELOCITY]

    @staticmethod
    def motor_speeds(x: np.ndarray) -> np.ndarray:
        """w_m, rad/s, a new (4,) ndarray."""
        return np.array(x, dtype=float)[MOTORS]

    def true_torque_disturbance(self, t: float, x: np.ndarray) -> np.ndarray:
        """The external body torque d(t, x) acting in the air, (3,), N m (zeros if none)."""
        return np.asarray(self.torque_disturbance(t, x), dtype=float)


ENTRY_NAME = "quadrotor"
