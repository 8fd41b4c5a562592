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

from sitl.frames import body_rates_to_euler_rates, quat_to_euler, unwrap_angle

from .. import kernels
from ..mavlink.wire import (
    IGNORE_ATTITUDE,
    IGNORE_PITCH_RATE,
    IGNORE_ROLL_RATE,
    IGNORE_THRUST,
    IGNORE_YAW_RATE,
)
from ..trajectories import harmonic_sums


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
        time constant, and it keeps the filter trivially deterministic.

        In plain floats (it runs every control step; numpy's per-call cost on
        these 3-vectors was 7 us), with numpy's operations in numpy's order:
        ``rddd = w^3 (cmd - r) - 3 w w rd - 3 w rdd``, then ``state + dt
        [rd, rdd, rddd]``, so the numbers are the same bit for bit."""
        w = self.bandwidth
        w3, k2, k1 = w**3, 3 * w * w, 3 * w
        r, rd, rdd = self.state.tolist()
        rddd = [w3 * (c - x) - k2 * v - k1 * a for c, x, v, a in zip(self.command.tolist(), r, rd, rdd)]
        self.state = np.array(
            [
                [x + dt * v for x, v in zip(r, rd)],
                [v + dt * a for v, a in zip(rd, rdd)],
                [a + dt * j for a, j in zip(rdd, rddd)],
            ]
        )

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


class MissionReference:
    """``reference.derivatives(t, 2)`` of a scenario's reference, for the
    control step of AUTO.MISSION: [yd, yd', yd''], (3, m), rad.

    A :class:`~ppc_mav.trajectories.SumOfSines` with fewer than 8 harmonics per
    channel is evaluated by :func:`~ppc_mav.trajectories.harmonic_sums`,
    compiled when numba is installed (plain Python over lists otherwise): its
    numpy form costs about 10 us a step, nearly all per-call overhead on
    (m, h) arrays. The expressions and their order are numpy's (each term as
    it writes it, and sums of fewer than 8 terms added left to right from
    +0.0, as numpy's reduction does), so the result is the same bit for bit;
    ``tests/test_hot_path.py`` compares the two. The zero terms numpy's
    arrays pad a shorter row with are left out: with zero amplitude each adds
    a signed zero, and a sum that starts from +0.0 is never -0.0, so adding
    one changes no bit. Any other reference is asked directly.
    """

    MAX_HARMONICS = 7  # numpy sums 8 or more terms pairwise, in another order

    def __init__(self, reference, compiled: bool = True):
        from ..trajectories import SumOfSines

        self.reference = reference
        self._rows = self._packed = self._kernel = None
        if isinstance(reference, SumOfSines):
            h = max(len(a) for a in reference.amplitude)
            if h <= self.MAX_HARMONICS:
                # a row keeps one term at least: the channel of an empty row is numpy's zero padding alone
                terms = lambda row: [float(v) for v in row] or [0.0]
                phases = reference.phase_rad or [[0.0] * len(a) for a in reference.amplitude]
                offsets = reference.offset or [0.0] * reference.width
                # harmonic_sums' rows: (offset, n, a_1, w_1, p_1, ...)
                self._rows = []
                for c, amp, w, p in zip(offsets, reference.amplitude, reference.frequency_rad_s, phases):
                    harmonics = list(zip(terms(amp), terms(w), terms(p)))
                    self._rows.append([float(c), float(len(harmonics))] + [v for h3 in harmonics for v in h3])
                if compiled and kernels.available():
                    from ..kernels.controller import mission_reference

                    size = max(len(r) for r in self._rows)
                    self._packed = np.array([r + [0.0] * (size - len(r)) for r in self._rows])
                    self._kernel = mission_reference
                    self.derivatives2(0.0)  # compiled (or loaded) now, not at the first state

    def derivatives2(self, t: float) -> np.ndarray:
        if self._rows is None:
            return self.reference.derivatives(t, 2)
        out = np.empty((3, len(self._rows)))
        if self._kernel is not None:
            self._kernel(self._packed, float(t), out)
        else:
            harmonic_sums(self._rows, t, out)
        return out
