"""The attitude controller (PX4's ``mc_att_control``): the paper's PPC law, the baseline as fallback.

Each step takes the measurement ``x = [y; y']`` (Euler angles ZYX and their
rates, (2, 3), rad and rad/s) and the reference ``[yd, yd', yd'']`` (3, 3)
as arguments and keeps the law's own state; it returns the torque command
``u`` (N m, on :attr:`AttitudeControl.u`) and, on a fault, a
:class:`~.topics.MavlinkLog` for the facade to say. It sends nothing and
reads no clock.

A fault is a non-finite command, or, for the PPC law, a normalised error
``z1 = e / rho`` (the paper's transformed error, eq. (8)) that left the open
interval (-1, 1): the prescribed bounds no longer hold, so the law's
guarantee is void and the baseline PID flies from that step on. The command
sent is never NaN.
"""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as M

from ..control.baseline import BaselineController, BaselineParams
from ..kernels.controller import ppc_controller
from .topics import MavlinkLog

#: default baseline used as the fallback when the scenario flies the PPC law
FALLBACK_BASELINE = BaselineParams(
    angle_p=(6.5, 6.5, 2.8),
    rate_p=(40.0, 40.0, 20.0),
    rate_i=(80.0, 80.0, 40.0),
    rate_d=(0.0, 0.0, 0.0),
    integrator_limit=(5.0, 5.0, 5.0),
    rate_limit_rad_s=(3.84, 3.84, 3.49),
)


class AttitudeControl:
    """The laws a flight may use (``"ppc"`` when the scenario has one, ``"baseline"`` always),
    the one engaged (:attr:`active`, None while disarmed) and its state."""

    def __init__(self, kind: str, ctrl_params, baseline_params, model):
        self.kind = kind  #: the scenario's law: "ppc" or "baseline"
        self.ctrl_params = ctrl_params
        self.baseline_params = baseline_params
        self.model = model
        self.active: str | None = None
        self.ctrl = self.ctrl_state = None
        self.u = np.zeros(3)  #: the last torque command, N m
        self.diag = None  #: the engaged law's diagnostics of the last step
        self.next_control_t = 0.0  #: simulation time the next step is due, s
        self.build()

    def build(self) -> None:
        """(Re)build the laws from :attr:`ctrl_params` and :attr:`baseline_params`;
        an engaged law keeps its state (its parameters change, not its history)."""
        ppc = None
        if self.kind == "ppc":
            # compiled where it covers the case (compiled now, not in the middle of arming)
            ppc = ppc_controller(self.ctrl_params, self.model)
        self.controllers = {"ppc": ppc, "baseline": BaselineController(self.baseline_params, self.model)}
        if self.active is not None:
            self.ctrl = self.controllers[self.active]

    def set_params(self, ctrl_params, baseline_params) -> None:
        """New gains from the parameter table (``ctrl_params`` None: the PPC law's unchanged)."""
        if ctrl_params is not None:
            self.ctrl_params = ctrl_params
        self.baseline_params = baseline_params
        self.build()

    def engage(self, which: str, t: float, x: np.ndarray, ref: np.ndarray) -> None:
        """Start ``which`` law from the state ``x`` and reference ``ref`` at ``t``;
        ValueError when the law cannot start there (e.g. outside its funnel)."""
        ctrl = self.controllers[which]
        self.ctrl_state = ctrl.init(t, x, ref)
        self.ctrl = ctrl
        self.active = which
        self.next_control_t = t

    def disengage(self) -> None:
        self.active = None
        self.u = np.zeros(3)

    def due(self, t: float) -> bool:
        return t + 1e-9 >= self.next_control_t

    def restart_funnel(self, t: float, x: np.ndarray, ref: np.ndarray) -> MavlinkLog | None:
        """A new reference (a mode change): the funnel starts again from the error now."""
        if self.active is None:
            return None
        try:
            self.ctrl_state = self.ctrl.restart_funnel(self.ctrl_state, t, x, ref)
        except ValueError as exc:
            return self._fallback(f"funnel restart failed: {exc}", t, x, ref)
        return None

    def step(self, t: float, x: np.ndarray, ref: np.ndarray, rate_hz: float) -> MavlinkLog | None:
        """One step of the engaged law at ``t``; the next is due ``1 / rate_hz`` later."""
        with np.errstate(all="ignore"):
            u, state, diag = self.ctrl.step(self.ctrl_state, t, x, ref)
        fault = log = None
        if not np.all(np.isfinite(u)):
            fault = "non-finite command"
        elif self.active == "ppc" and not np.all(np.abs(diag.z[0]) < 1.0):
            fault = "error left the prescribed bounds"
        if fault:
            log = self._fallback(fault, t, x, ref)
        else:
            self.u, self.ctrl_state, self.diag = u, state, diag
        self.next_control_t = t + 1.0 / rate_hz
        return log

    def _fallback(self, why: str, t: float, x: np.ndarray, ref: np.ndarray) -> MavlinkLog:
        """Controller fault: the baseline flies from here; the command is never NaN."""
        self.engage("baseline", t, x, ref)
        u, self.ctrl_state, self.diag = self.ctrl.step(self.ctrl_state, t, x, ref)
        self.u = u if np.all(np.isfinite(u)) else np.zeros(3)
        return MavlinkLog(M.MAV_SEVERITY_CRITICAL, f"PPC fault: {why}; baseline engaged"[:50], "controller_fault")

    @property
    def degraded(self) -> bool:
        """The scenario's PPC law was replaced by the fallback in flight."""
        return self.active == "baseline" and self.kind == "ppc"
