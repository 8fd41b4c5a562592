"""A whole multicopter in one process, no sockets: navigator -> position
controller -> the paper's PPC attitude law -> mixer -> the 6-DOF quadrotor.

The position side is the vehicle's own :class:`~ppc_mav.autopilot.position_loop.PositionLoop`
(what the facade runs), minus the MAVLink ring: the attitude loop runs at the scenario's control rate
(1 kHz for configs/quad_x_ppc.toml) on the controller the scenario builds
(the numpy reference :class:`~ppc_mav.control.ppc.PPCController`), its
reference the position controller's Euler setpoint through the vehicle's own
:class:`~ppc_mav.autopilot.setpoint.ReferenceFilter` (REF_FILT_W); the
position loop, the navigator, the land detector and the hover-thrust
estimator run at ``position_rate_hz``.

The harness records what the tests judge: the true position, the setpoints,
the PPC transformed error z1 and funnel bounds, the land detector's stages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ppc_mav.autopilot import land_detector as ldet
from ppc_mav.autopilot import modes, posctl
from ppc_mav.autopilot.mixer import QuadMixer
from ppc_mav.autopilot.navigator import NavigatorParams
from ppc_mav.autopilot.position_loop import PositionLoop
from ppc_mav.autopilot.setpoint import ReferenceFilter
from ppc_mav.autopilot.topics import VehicleLocalPosition
from ppc_mav.config.scenario import load_scenario
from ppc_mav.control.ppc import PPCController
from sitl.airframes import Quadrotor
from sitl.dynamics.frames import body_rates_to_euler_rates, unwrap_angle

NAVIGATED = modes.MODES["AUTO.LOITER"]  #: a mode whose setpoint is the navigator's


@dataclass
class Record:
    t: list = field(default_factory=list)
    position: list = field(default_factory=list)
    position_sp: list = field(default_factory=list)
    euler: list = field(default_factory=list)
    euler_sp: list = field(default_factory=list)  #: the posctl's Euler setpoint
    euler_ref: list = field(default_factory=list)  #: the filtered reference the PPC tracks
    margin: list = field(default_factory=list)  #: min over axes of 1 - |z1|
    thrust: list = field(default_factory=list)
    landed: list = field(default_factory=list)
    hover_thrust: list = field(default_factory=list)


class Flight:
    """One vehicle on the ground at the origin, armed at t = 0."""

    def __init__(self, config="configs/quad_x_ppc.toml", nav_params=None, pos_params=None, position_rate_hz=100.0):
        nav_params = nav_params or NavigatorParams()
        pos_params = pos_params or posctl.PositionControlParams()
        self.scenario = s = load_scenario(config)
        self.dt = 1.0 / s.run.control_rate_hz
        self.pos_every = max(1, round(s.run.control_rate_hz / position_rate_hz))
        self.model = s.make_model()
        qp = s.sitl.quadrotor
        self.plant = Quadrotor(qp, self.model, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self.mixer = QuadMixer(qp)
        self.ppc = PPCController(s.controller_params, self.model)
        self.filter = ReferenceFilter(3, s.autopilot.ref_filter_rad_s)
        self.loop = PositionLoop(nav_params, pos_params, ldet.LandDetectorParams(thr_min=pos_params.thr_min), None)
        self.nav = self.loop.nav
        self.pos_params = pos_params
        self.t = 0.0
        self.k = 0
        self.euler = np.zeros(3)
        self.thrust = pos_params.thr_min
        self.att_sp_euler = np.zeros(3)
        self.filter.reset(np.zeros(3))
        x = self._x()
        self.ctrl_state = self.ppc.init(0.0, x, self.filter.derivatives(2))
        self.rec = Record()
        self.faults = []
        self.events = []  #: (t, NavEvent, true position) as the navigator reported them

    def _x(self):
        euler, rates = self.plant.attitude()
        e = [unwrap_angle(p, a) for p, a in zip(self.euler.tolist(), euler.tolist())]
        self.euler = np.array(e)
        self.body_rates = np.array(rates)
        return np.array([e, body_rates_to_euler_rates(tuple(e), tuple(rates))])

    pc_state = property(lambda self: self.loop.pc_state)
    detected = property(lambda self: self.loop.detected)

    def local_position(self) -> VehicleLocalPosition:
        p, v = self.plant.position()
        return VehicleLocalPosition(
            self.t,
            tuple(p.tolist()),
            tuple(v.tolist()),
            self.loop.acc_filter.acceleration,
            heading_rad=float(self.euler[2]),
        )

    # ------------------------------------------------------------------
    def _position_step(self, dt_pos):
        """The vehicle's position loop, as the facade runs it in AUTO.LOITER (the navigator's setpoint)."""
        p, _ = self.plant.position()
        rates_xy = float(math.hypot(self.body_rates[0], self.body_rates[1]))
        out = self.loop.update(self.t, NAVIGATED, self.local_position(), rates_xy, attitude_rad=self.euler[:2])
        for ev in self.nav.take_events():
            self.events.append((self.t, ev, p.copy()))
        self.last_sp = out.setpoint
        self.thrust = out.thrust
        self.att_sp_euler = np.array(out.euler_rad)
        self.filter.set_command(self.att_sp_euler)
        return out.setpoint

    def run(self, seconds: float, until=None):
        """Fly ``seconds`` (or until ``until(flight)`` is true, checked at the position rate)."""
        n = round(seconds / self.dt)
        for _ in range(n):
            x = self._x()
            if self.k % self.pos_every == 0:
                self._position_step(self.pos_every * self.dt)
                if until is not None and until(self):
                    return True
            self.filter.advance(self.dt)
            ref = self.filter.derivatives(2)
            with np.errstate(all="ignore"):
                u, self.ctrl_state, diag = self.ppc.step(self.ctrl_state, self.t, x, ref)
            if not np.all(np.isfinite(u)):
                self.faults.append((self.t, "non-finite"))
                u = np.zeros(3)
            margin = float(np.min(1.0 - np.abs(diag.z[0])))
            if self.k % self.pos_every == 0:
                p, _ = self.plant.position()
                r = self.rec
                r.t.append(self.t)
                r.position.append(p.copy())
                r.position_sp.append(self.last_sp.position_ned_m)
                r.euler.append(self.euler.copy())
                r.euler_sp.append(self.att_sp_euler.copy())
                r.euler_ref.append(ref[0].copy())
                r.thrust.append(self.thrust)
                r.landed.append(self.detected.landed)
                r.hover_thrust.append(self.pc_state.hover_thrust)
            self.rec.margin.append(margin)
            outputs = self.mixer.mix(u, self.thrust)
            self.plant.advance(self.t, outputs, self.dt, 1, True)
            self.k += 1
            self.t = self.k * self.dt
        return until is None
