"""The simulated battery, run in the autopilot as PX4 SITL runs its
``battery_simulator``: from the motor commands the autopilot itself sends.

PX4's simulator drains a constant current (SIM_BAT_I_MC) while armed and
refills the pack at each disarm. This one uses the physical model written
once in :mod:`sitl.battery` -- current growing as thrust^(3/2), voltage
falling with the charge used and sagging under load -- and keeps the charge
across disarms (a pack does not refill on the ground). Why in the autopilot
and not in the SITL: the inputs (the motor commands, armed or not) are the
autopilot's own, PX4 does it there, and it costs the lockstep link nothing.

``update(t, motor_commands, armed)`` integrates from the previous call's time
(zero-order hold on the commands: call it at the battery rate, PX4's 100 Hz
or slower, not at every control step).
"""

from __future__ import annotations

import math

import sitl.battery as model

from .topics import BatteryStatus


class SimulatedBattery:
    def __init__(self, params: model.BatteryParams | None = None):
        self.p = params = params or model.BatteryParams()
        self.state = model.initial(params)
        self._t: float | None = None
        self.status = self._record(0.0)

    def update(self, t: float, motor_commands, armed: bool) -> BatteryStatus:
        if not math.isfinite(t):
            raise ValueError(f"battery time must be finite, got {t!r}")
        if self._t is not None and t > self._t:
            self.state = model.step(self.p, self.state, t - self._t, motor_commands, armed)
        self._t = t
        self.status = self._record(t)
        return self.status

    def _record(self, t: float) -> BatteryStatus:
        s = self.state
        return BatteryStatus(t, s.voltage_v, s.current_a, s.consumed_mah, s.remaining, self.p.cells)
