"""What the SITL flies: the paper's rig or the 6-DOF quadrotor, behind one
small interface the SITL process steps and reads.

* ``inputs``: how many HIL_ACTUATOR_CONTROLS channels it takes (3 torques for
  the rig, 4 normalised motor commands for the quadrotor).
* ``advance(t, u, dt, substeps, armed)``: one physics step with ``u`` held.
* ``attitude()``: Euler angles (rad) and FRD body rates (rad/s), what
  ATTITUDE carries (``attitude_values()``: the same six numbers as floats);
  ``position()``: NED position and velocity, or None.
* ``truth(t, u)``: the true state and the true lumped disturbance Delta2 of the
  controller's nominal attitude model, for analysis.
"""

from __future__ import annotations

import math

import numpy as np

from .checks import integer
from .dynamics import paper_attitude
from .dynamics import quadrotor as quad
from .frames import body_rates_of, body_rates_to_euler_rates, euler_rates_to_body_rates, euler_to_quat
from .integrators import zoh_step


def advance_within(air, t, u, dt, substeps, armed, limit) -> bool:
    """``air.advance``, kept only when every value of the new state is within
    ``limit`` in magnitude (False for NaN, so a non-finite state fails too):
    whether it was. The SITL's divergence test, for any airframe; the rig
    with a compiled step does it in the same call (:meth:`Rig.advance_within`)."""
    before = air.state()
    air.advance(t, u, dt, substeps, armed)
    if all(abs(v) < limit for v in air.x.tolist()):
        return True
    air.x = before
    return False


class Rig:
    """The paper's attitude model (72)-(74) as a rotation-only test rig.

    Its state is the Euler angles and their rates, unwrapped. While disarmed it
    is clamped (a vehicle on the ground does not spin up in the wind).

    ``step_kernel``: a compiled :func:`~sitl.dynamics.paper_attitude.rk4_zoh_kernel`
    (the SITL passes numba's where numba is installed). It is used when the
    plant's disturbance has a kernel form and gives the numpy path's numbers
    bit for bit; otherwise, or without it, the numpy path steps the plant.
    ``within_kernel``: the same step with the SITL's divergence test and the
    next ATTITUDE's values in one call
    (:func:`ppc_mav.kernels.rig.rig_step_within`), for :meth:`advance_within`.
    """

    inputs = 3

    def __init__(self, plant, model, initial_state, step_kernel=None, within_kernel=None):
        self.plant, self.model = plant, model
        self.x = np.array(initial_state, dtype=float)
        coef = paper_attitude.kernel_coefficients(plant) if step_kernel is not None else None
        self.step_kernel = step_kernel if coef is not None else None
        self.within_kernel = within_kernel if self.step_kernel is not None else None
        self._coef = coef
        self._checked = None  # the (dt, substeps) last validated
        self._values = (None, ())  # (the state, its attitude_values) of the last advance_within

    def advance(self, t, u, dt, substeps, armed):
        if not armed:
            return
        u = np.asarray(u[:3], dtype=float)
        if self.step_kernel is None:
            self.x = zoh_step(self.plant.derivative, t, self.x, u, dt, substeps)
            return
        self._check(dt, substeps)
        out = np.empty(6)
        self.step_kernel(float(t), self.x, u, float(dt), int(substeps), self._coef, out)
        self.x = out

    def _check(self, dt, substeps) -> None:
        if self._checked != (dt, substeps):  # zoh_step's checks, once per value
            if not (dt > 0.0 and math.isfinite(dt)):
                raise ValueError(f"dt must be finite and > 0, got {dt!r}")
            integer("substeps", substeps, 1)
            self._checked = (dt, substeps)

    def advance_within(self, t, u, dt, substeps, armed, limit) -> bool:
        """:func:`advance_within`; with ``within_kernel``, the step, the test
        and the next ATTITUDE's values are one compiled call."""
        if self.within_kernel is None or not armed:
            return advance_within(self, t, u, dt, substeps, armed, limit)
        self._check(dt, substeps)
        out = np.empty(12)
        u = np.asarray(u[:3], dtype=float)
        if not self.within_kernel(float(t), self.x, u, float(dt), int(substeps), self._coef, float(limit), out):
            return False
        self.x = out[:6]
        self._values = (self.x, tuple(out[6:].tolist()))
        return True

    def attitude(self):
        x = self.x.tolist()
        return self.x[:3], euler_rates_to_body_rates(x[:3], x[3:])

    def attitude_values(self) -> tuple:
        of, values = self._values
        if of is self.x:  # advance_within made them
            return values
        roll, pitch, yaw, *rates = self.x.tolist()
        return (roll, pitch, yaw, *body_rates_of((roll, pitch, yaw), tuple(rates)))

    def position(self):
        return None

    def truth(self, t, u):
        euler = self.x[:3]
        delta = self.plant.true_lumped(t, self.x, np.asarray(u[:3], dtype=float), self.model)[1]
        rates = euler_rates_to_body_rates(tuple(euler), tuple(self.x[3:]))
        return {
            "q": euler_to_quat(*euler),
            "body_rates": rates,
            "euler": euler,
            "euler_rates": self.x[3:],
            "delta2": delta,
            "position": np.zeros(3),
            "velocity": np.zeros(3),
        }

    def state(self):
        return self.x.copy()


class Quadrotor:
    """The 6-DOF quadrotor (sitl/dynamics/quadrotor.py) with a torque disturbance.

    The true Delta2 it reports is relative to the controller's nominal Euler
    model: the Euler-angle acceleration over the last step (a difference of
    Euler rates, so at the step's resolution) minus ``B_nom tau + f2_nom``,
    with ``tau`` the torque the motors actually produced over that step.
    """

    inputs = 4

    def __init__(self, params: quad.QuadrotorParams, model, euler0, position0, wind=None):
        self.p = params
        self.model = model
        self.plant = quad.QuadrotorPlant(params, wind)
        self.alloc = quad.allocation_matrix(params)
        on_ground = position0[2] >= 0.0
        self.x = quad.initial_state(params, position=position0, euler=euler0, on_ground=on_ground)
        self._last_euler_rates = np.array(self.euler_rates())
        self._delta2 = np.zeros(3)

    def euler_rates(self):
        euler = quad.QuadrotorPlant.euler(self.x)
        return body_rates_to_euler_rates(euler, tuple(quad.QuadrotorPlant.body_rates(self.x)))

    def advance(self, t, u, dt, substeps, armed):
        c = np.clip(np.asarray(u[:4], dtype=float), 0.0, 1.0) if armed else np.zeros(4)
        before = np.array(self.euler_rates())
        h = dt / substeps
        for i in range(substeps):
            self.x = self.plant.normalise(zoh_step(self.plant.derivative, t + i * h, self.x, c, h, 1))
        after = np.array(self.euler_rates())
        torque = (self.alloc @ quad.motor_thrusts(self.x, self.p))[1:]
        nominal = self.model.input_matrix() @ torque + self.model.drift(2, after)
        self._delta2 = (after - before) / dt - nominal

    def advance_within(self, t, u, dt, substeps, armed, limit) -> bool:
        return advance_within(self, t, u, dt, substeps, armed, limit)

    def attitude(self):
        return np.array(quad.QuadrotorPlant.euler(self.x)), np.array(quad.QuadrotorPlant.body_rates(self.x))

    def attitude_values(self) -> tuple:
        euler, rates = self.attitude()
        return (*euler.tolist(), *rates.tolist())

    def position(self):
        return np.array(quad.QuadrotorPlant.position_ned(self.x)), np.array(quad.QuadrotorPlant.velocity_ned(self.x))

    def truth(self, t, u):
        euler, rates = self.attitude()
        pos, vel = self.position()
        return {
            "q": np.array(quad.QuadrotorPlant.quaternion(self.x)),
            "body_rates": rates,
            "euler": euler,
            "euler_rates": np.array(self.euler_rates()),
            "delta2": self._delta2,
            "position": pos,
            "velocity": vel,
        }

    def state(self):
        return self.x.copy()
