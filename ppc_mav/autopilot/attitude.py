"""The attitude controller (PX4's ``mc_att_control``): the scenario's law, the baseline as fallback.

The scenario's law is the paper's PPC (``[controller] kind = "ppc"``), the
baseline PID, or a controller of the user's (``"package.module:Class"``,
:mod:`ppc_mav.config.registry`, docs/extending.md): all three are flown
through the one protocol, ``init`` / ``step`` (and ``restart_funnel`` where
the law has a funnel), with :class:`~ppc_mav.control.ppc.Diagnostics` as
their record.

Each step takes the measurement ``x = [y; y']`` (Euler angles ZYX and their
rates, (2, 3), rad and rad/s) and the reference ``[yd, yd', yd'']`` (3, 3)
as arguments and keeps the law's own state; it returns the torque command
``u`` (N m, on :attr:`AttitudeControl.u`) and, on a fault, a
:class:`~.topics.MavlinkLog` for the facade to say. It sends nothing and
reads no clock.

A fault is a non-finite command, a step that raised (a user's law), or, for
the PPC law, a normalised error ``z1 = e / rho`` (the paper's transformed
error, eq. (8)) that left the open interval (-1, 1): the prescribed bounds no
longer hold, so the law's guarantee is void and the baseline PID flies from
that step on. The command sent is never NaN.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as M

from ..config.registry import check_first_step, controller_class, is_plugin
from ..control.baseline import BaselineController, BaselineParams
from ..kernels.controller import ppc_controller
from ..kernels.layout import OUT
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


_ONE = 1.0


def _all_finite(a) -> bool:
    """``np.all(np.isfinite(a))``; a float vector (every step's command) without numpy's per-call cost."""
    if type(a) is np.ndarray and a.ndim == 1 and a.dtype.char == "d":
        return all(map(math.isfinite, a.tolist()))
    return bool(np.all(np.isfinite(a)))


def _inside_bounds(z1) -> bool:
    """``np.all(np.abs(z1) < 1.0)``: the normalised errors inside (-1, 1), False for NaN."""
    if type(z1) is np.ndarray and z1.ndim == 1 and z1.dtype.char == "d":
        return all(map(_ONE.__gt__, map(abs, z1.tolist())))  # 1 > |z|: abs(z) < 1.0, False for NaN
    return bool(np.all(np.abs(z1) < 1.0))


class AttitudeControl:
    """The laws a flight may use (the scenario's, by its ``kind``, and ``"baseline"`` always),
    the one engaged (:attr:`active`, None while disarmed) and its state.

    A user's controller (``kind`` ``"package.module:Class"``) is built from
    ``ctrl_params`` (its ``Params``) and tried for one step on a zero state
    before it is flown: a :class:`~ppc_mav.config.registry.PluginError`
    says what does not fit."""

    def __init__(self, kind: str, ctrl_params, baseline_params, model):
        self.kind = kind  #: the scenario's law: "ppc", "baseline" or "package.module:Class"
        self.ctrl_params = ctrl_params
        self.baseline_params = baseline_params
        self.model = model
        self.active: str | None = None
        self.ctrl = self.ctrl_state = None
        self._checked = None  #: the engaged compiled PPC's step_checked (the hot path), else None
        self.u = np.zeros(3)  #: the last torque command, N m
        self._diag = None
        self._pending = None  # (controller, output rows) of a hot step whose diagnostics are not built yet
        self.next_control_t = 0.0  #: simulation time the next step is due, s
        self.build()

    @property
    def diag(self):
        """The engaged law's diagnostics of the last step (a hot step's are built when first read)."""
        pending = self._pending
        if pending is not None:
            self._diag, self._pending = pending[0]._diagnostics(pending[1]), None
        return self._diag

    @diag.setter
    def diag(self, value) -> None:
        self._diag, self._pending = value, None

    def build(self) -> None:
        """(Re)build the laws from :attr:`ctrl_params` and :attr:`baseline_params`;
        an engaged law keeps its state (its parameters change, not its history)."""
        self.controllers = {"baseline": BaselineController(self.baseline_params, self.model)}
        if self.kind == "ppc":
            # compiled where it covers the case (compiled now, not in the middle of arming)
            self.controllers["ppc"] = ppc_controller(self.ctrl_params, self.model)
        elif is_plugin(self.kind):
            ctrl = controller_class(self.kind)(self.ctrl_params, self.model)
            check_first_step(ctrl, self.kind, np.zeros((2, 3)), np.zeros((3, 3)))
            self.controllers[self.kind] = ctrl
        if self.active is not None:
            self.ctrl = self.controllers[self.active]
            self._checked = self._hot(self.active)

    def set_params(self, ctrl_params, baseline_params) -> None:
        """New gains from the parameter table (``ctrl_params`` None: the scenario's law's unchanged)."""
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
        self._checked = self._hot(which)
        self.next_control_t = t

    def _hot(self, which: str):
        """The compiled step-and-check of law ``which`` (the PPC compiled), else None."""
        return getattr(self.ctrl, "step_checked", None) if which == "ppc" else None

    def disengage(self) -> None:
        self.active = None
        self._checked = None
        self.u = np.zeros(3)

    def due(self, t: float) -> bool:
        return t + 1e-9 >= self.next_control_t

    def restart_funnel(self, t: float, x: np.ndarray, ref: np.ndarray) -> MavlinkLog | None:
        """A new reference (a mode change): the funnel starts again from the error now."""
        restart = getattr(self.ctrl, "restart_funnel", None)  # a law without a funnel keeps its state
        if self.active is None or restart is None:
            return None
        try:
            self.ctrl_state = restart(self.ctrl_state, t, x, ref)
        except ValueError as exc:
            return self._fallback(f"funnel restart failed: {exc}", t, x, ref)
        return None

    def step(self, t: float, x: np.ndarray, ref: np.ndarray, rate_hz: float) -> MavlinkLog | None:
        """One step of the engaged law at ``t``; the next is due ``1 / rate_hz`` later."""
        fault = log = None
        ctrl = self.ctrl
        try:
            if getattr(ctrl, "numpy_free", False):  # no numpy warnings to silence
                u, state, diag = ctrl.step(self.ctrl_state, t, x, ref)
            else:
                with np.errstate(all="ignore"):
                    u, state, diag = ctrl.step(self.ctrl_state, t, x, ref)
        except Exception as exc:  # noqa: BLE001  (a user's law that raises in flight: the baseline takes over)
            fault = f"{type(exc).__name__} in step"
        else:
            if not _all_finite(u):
                fault = "non-finite command"
            elif self.active == "ppc" and not _inside_bounds(diag.z[0]):
                fault = "error left the prescribed bounds"
        if fault:
            log = self._fallback(fault, t, x, ref)
        else:
            self.u, self.ctrl_state, self.diag = u, state, diag
        self.next_control_t = t + 1.0 / rate_hz
        return log

    def step_hot(self, t: float, x6: np.ndarray, ref: np.ndarray, rate_hz: float) -> MavlinkLog | None:
        """:meth:`step` on the autopilot's hot path: ``x6`` (6,) [angles;
        rates] and ``ref`` (3, 3), both contiguous float64. With the compiled
        PPC engaged, the step and :meth:`step`'s checks are one compiled call
        that moves the law's state in place (the same numbers as :meth:`step`,
        bit for bit); a fault, or any other law, goes through :meth:`step`."""
        checked = self._checked
        if checked is not None and checked(self.ctrl_state, t, x6, ref) == 0:
            ctrl = self.ctrl
            rows = ctrl.out.copy()
            self.u, self._pending = rows[OUT.u], (ctrl, rows)  # the diagnostics when first read
            self.next_control_t = t + 1.0 / rate_hz
            return None
        return self.step(t, x6.reshape(2, 3), ref, rate_hz)

    def _fallback(self, why: str, t: float, x: np.ndarray, ref: np.ndarray) -> MavlinkLog:
        """Controller fault: the baseline flies from here; the command is never NaN."""
        self.engage("baseline", t, x, ref)
        u, self.ctrl_state, self.diag = self.ctrl.step(self.ctrl_state, t, x, ref)
        self.u = u if np.all(np.isfinite(u)) else np.zeros(3)
        law = "PPC" if self.kind == "ppc" else "Controller"
        return MavlinkLog(M.MAV_SEVERITY_CRITICAL, f"{law} fault: {why}; baseline engaged"[:50], "controller_fault")

    @property
    def degraded(self) -> bool:
        """The scenario's law (the PPC or a user's) was replaced by the fallback in flight."""
        return self.active == "baseline" and self.kind != "baseline"
