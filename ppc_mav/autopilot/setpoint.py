"""Attitude setpoints: what SET_ATTITUDE_TARGET asks for, made smooth.

The PPC law needs the reference and its first n derivatives (Assumption 3).
A ground station streams attitudes at 20-50 Hz, so each channel passes through
a critically damped third-order filter,

    r''' = w^3 (r_cmd - r) - 3 w^2 r' - 3 w r''

(three poles at -w), whose state gives ``r, r', r''`` exactly; its bandwidth
``w`` is the parameter REF_FILT_W. Angles are Euler angles (rad); the yaw
command is unwrapped against the filter's state so a setpoint across +-180 deg
turns the short way.

SET_ATTITUDE_TARGET follows the MAVLink spec for ``type_mask``: bit 1/2/4
ignore body roll/pitch/yaw rate, bit 64 ignore thrust, bit 128 ignore
attitude. With the attitude ignored, the body rates are integrated into the
attitude command (rate setpoints); rates are otherwise not used as
feed-forward, the filter provides the derivatives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.dynamics.frames import body_rates_to_euler_rates, quat_to_euler, unwrap_angle

IGNORE_ROLL_RATE, IGNORE_PITCH_RATE, IGNORE_YAW_RATE = 1, 2, 4
IGNORE_THRUST, IGNORE_ATTITUDE = 64, 128


@dataclass
class Setpoint:
    """The last accepted SET_ATTITUDE_TARGET, in SI and Euler angles."""

    t_sim: float  #: simulation time it arrived, s
    euler: np.ndarray | None  #: (3,) rad, None when the attitude is ignored
    body_rates: np.ndarray  #: (3,) rad/s, NaN where ignored
    thrust: float | None  #: normalised [0, 1], None when ignored
    quaternion: tuple  #: as received (w, x, y, z), for ATTITUDE_TARGET
    type_mask: int


def setpoint_from_message(msg, t_sim: float) -> Setpoint:
    mask = int(msg.type_mask)
    q = tuple(float(v) for v in msg.q)
    euler = None if mask & IGNORE_ATTITUDE else np.array(quat_to_euler(q))
    rates = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate], dtype=float)
    for bit, i in ((IGNORE_ROLL_RATE, 0), (IGNORE_PITCH_RATE, 1), (IGNORE_YAW_RATE, 2)):
        if mask & bit:
            rates[i] = math.nan
    thrust = None if mask & IGNORE_THRUST else float(msg.thrust)
    return Setpoint(t_sim=t_sim, euler=euler, body_rates=rates, thrust=thrust, quaternion=q, type_mask=mask)


class ReferenceFilter:
    """Per-channel third-order filter; see the module docstring."""

    def __init__(self, width: int = 3, bandwidth_rad_s: float = 10.0):
        self.bandwidth = bandwidth_rad_s
        self.state = np.zeros((3, width))  # rows: r, r', r''
        self.command = np.zeros(width)

    def reset(self, value) -> None:
        self.state[:] = 0.0
        self.state[0] = value
        self.command = np.array(value, dtype=float)

    def set_command(self, euler, yaw_channel: int | None = 2) -> None:
        cmd = np.array(euler, dtype=float)
        if yaw_channel is not None:
            cmd[yaw_channel] = unwrap_angle(self.state[0, yaw_channel], cmd[yaw_channel])
        self.command = cmd

    def integrate_rates(self, euler_rates, dt: float) -> None:
        """Rate setpoints: move the command by the rates over ``dt``."""
        ok = np.isfinite(euler_rates)
        self.command = self.command + np.where(ok, euler_rates, 0.0) * dt

    def advance(self, dt: float) -> None:
        """Exact discretisation would be nicer; at the 1 kHz control step the
        filter poles (10-30 rad/s) make forward Euler accurate to 1e-3 per
        time constant, and it keeps the filter trivially deterministic."""
        w = self.bandwidth
        r, rd, rdd = self.state
        rddd = w**3 * (self.command - r) - 3 * w * w * rd - 3 * w * rdd
        self.state = self.state + dt * np.vstack([rd, rdd, rddd])

    def derivatives(self, order: int) -> np.ndarray:
        """[r, r', ..., r^(order)] with zeros beyond what the filter has."""
        out = np.zeros((order + 1, self.state.shape[1]))
        k = min(order + 1, 3)
        out[:k] = self.state[:k]
        return out


def euler_rate_setpoint(sp: Setpoint, euler_now) -> np.ndarray:
    """The body-rate part of ``sp`` as Euler-angle rates at the current attitude."""
    rates = np.where(np.isfinite(sp.body_rates), sp.body_rates, 0.0)
    out = np.array(body_rates_to_euler_rates(tuple(euler_now), tuple(rates)))
    return np.where(np.isfinite(sp.body_rates), out, math.nan)
