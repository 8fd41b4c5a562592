"""The attitude reference of the attitude-only modes: what the paper's law tracks.

The law needs ``[yd, yd', yd'']`` (Assumption 3): (3, 3), rad, rad/s,
rad/s^2, rows the derivatives, columns roll, pitch, yaw. Per mode:

* AUTO.MISSION -- the scenario's own reference, the paper's reference flight,
  from the moment the mode was entered (:class:`~.setpoint.MissionReference`);
* OFFBOARD -- the last SET_ATTITUDE_TARGET (its attitude, or its body rates
  integrated into the command) through the REF_FILT_W filter
  (:class:`~.setpoint.ReferenceFilter`);
* every other mode -- level, holding the yaw the mode was entered with,
  through the same filter;
* :data:`POSITION` (any mode the position loop flies, :mod:`.position_loop`)
  -- the position controller's attitude setpoint, through the same filter.

A mode change starts the filter from wherever the reference was, so the
reference is continuous; the funnel restarts from the error then (the
attitude controller's :meth:`~.attitude.AttitudeControl.restart_funnel`).
"""

from __future__ import annotations

import numpy as np

from . import modes
from .setpoint import MissionReference, ReferenceFilter, Setpoint, euler_rate_setpoint

MISSION = modes.MODES["AUTO.MISSION"]
OFFBOARD = modes.MODES["OFFBOARD"]
POSITION = -1  #: not a custom mode: "the position loop gives the command"


class AttitudeReference:
    def __init__(self, reference, bandwidth_rad_s: float):
        self.mission = MissionReference(reference)
        self.filter = ReferenceFilter(3, bandwidth_rad_s)
        self.mission_t0 = 0.0  #: simulation time AUTO.MISSION was entered, s
        self.yaw_hold = 0.0  #: the yaw held level, rad (unwrapped)

    def hold_command(self) -> np.ndarray:
        """Level, at the held yaw (rad)."""
        return np.array([0.0, 0.0, self.yaw_hold])

    def start(self, yaw_rad: float) -> None:
        """From rest, level at ``yaw_rad`` (the first state, an arming)."""
        self.yaw_hold = float(yaw_rad)
        self.filter.reset(self.hold_command())

    def mode_changed(self, previous: int, current: int, t: float, yaw_rad: float) -> None:
        """The new mode's reference starts where the old one was at ``t``."""
        self.yaw_hold = float(yaw_rad)
        if current == MISSION:
            self.mission_t0 = t
            return
        start = self.mission.derivatives2(t - self.mission_t0)[0] if previous == MISSION else self.filter.state[0]
        self.filter.reset(start.copy())

    def update(self, mode: int, setpoint: Setpoint | None, euler, dt: float, command=None) -> None:
        """Move the filter on by ``dt`` (s) toward the mode's command; in
        OFFBOARD ``setpoint`` is the live setpoint (the commander has checked it);
        under :data:`POSITION`, ``command`` the position loop's Euler setpoint (rad;
        None before its first update: level)."""
        if mode == MISSION:
            return
        if mode == POSITION:
            self.filter.set_command(command if command is not None else self.hold_command())
        elif mode == OFFBOARD and setpoint is not None:
            if setpoint.euler is not None:
                self.filter.set_command(setpoint.euler)
            else:
                self.filter.integrate_rates(euler_rate_setpoint(setpoint, euler), dt)
        else:
            self.filter.set_command(self.hold_command())
        self.filter.advance(dt)

    def derivatives(self, mode: int, t: float) -> np.ndarray:
        """``[yd, yd', yd'']`` of ``mode`` at ``t``, computed now (a new array)."""
        if mode == MISSION:
            return self.mission.derivatives2(t - self.mission_t0)
        return self.filter.derivatives(2)
