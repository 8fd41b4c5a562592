"""Allocation: from the attitude law's torques and a thrust to actuator outputs.

The rig takes the torques themselves (channels 0-2 of HIL_ACTUATOR_CONTROLS).
The quadrotor takes four normalised motor commands: the desired collective
thrust and body torques ``[T, tau_x, tau_y, tau_z]`` are mapped to rotor
thrusts by the inverse of the airframe's allocation matrix
(``sitl.dynamics.quadrotor.allocation_matrix``, PX4 quad-x numbering), clipped
to ``[0, T_max]`` per rotor, and turned into commands with the airframe's
thrust curve ``T = T_max c^2``. Clipping is plain: when a rotor saturates the
torque is not what was asked (PX4's desaturation, "airmode", is not
modelled), and the observer sees the shortfall as part of Delta2.
"""

from __future__ import annotations

import numpy as np

from sitl.dynamics import quadrotor as quad


class RigMixer:
    outputs = 3

    def mix(self, torque, thrust_norm):
        return np.asarray(torque, dtype=float)


class QuadMixer:
    outputs = 4

    def __init__(self, params: quad.QuadrotorParams):
        self.p = params
        self.inverse = np.linalg.inv(quad.allocation_matrix(params))
        self.t_max = params.max_motor_thrust_n
        #: normalised collective thrust for hover: weight over the four rotors' maximum
        self.hover_thrust = params.mass_kg * params.gravity_m_s2 / params.max_total_thrust_n

    def mix(self, torque, thrust_norm):
        """Motor commands in [0, 1] for body torques (N m) and a collective
        thrust given as a fraction of the maximum total thrust."""
        total = float(np.clip(thrust_norm, 0.0, 1.0)) * self.p.max_total_thrust_n
        rotors = self.inverse @ np.concatenate([[total], np.asarray(torque, dtype=float)])
        rotors = np.clip(rotors, 0.0, self.t_max)
        return np.sqrt(rotors / self.t_max)

    def level_thrust(self, roll: float, pitch: float) -> float:
        """Hover thrust tilted to hold altitude roughly: the vehicle has no
        altitude loop, so modes without a thrust setpoint use this."""
        c = max(np.cos(roll) * np.cos(pitch), 0.5)
        return min(self.hover_thrust / c, 1.0)
