"""Simulated battery: voltage and remaining charge, draining with thrust.

State: the charge drawn so far, ``q`` (A h). Each step the current is

    I = I_idle + I_hover (T / T_hover)^(3/2)

with ``T`` the normalised collective thrust (the mean motor command squared,
the airframe's thrust curve ``T = T_max c^2``): a rotor's induced power grows
as thrust^(3/2) (momentum theory), and the current with it at a fixed
voltage. ``I_hover`` is the current at the hover thrust ``T_hover``. Disarmed,
only ``I_idle`` flows (the avionics).

Voltage: the open-circuit cell voltage falls linearly from ``v_full`` to
``v_empty`` with the charge used (a LiPo's flat middle; the knee at the end is
not modelled), minus the internal resistance's drop: ``V = n (V_oc(q) - I R)``.
Remaining = ``1 - q / capacity``, clamped to [0, 1].

The defaults (ours, a 4S 5 Ah pack hovering a 1.5 kg quadrotor at ~18 A for
about 15 minutes) are stated per field. PX4 SITL's own battery simulator
drains linearly in time (SIM_BAT_DRAIN) instead; this one drains with what
the motors do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .checks import integer, non_negative, positive


@dataclass(frozen=True)
class BatteryParams:
    cells: int = 4  #: in series
    capacity_ah: float = 5.0
    v_full_cell: float = 4.2  #: open-circuit, full, V
    v_empty_cell: float = 3.5  #: open-circuit, empty, V
    internal_resistance_ohm: float = 0.005  #: per cell
    idle_current_a: float = 0.5
    hover_current_a: float = 18.0
    hover_thrust: float = 0.52  #: normalised; the quadrotor's default airframe hovers here

    def __post_init__(self):
        integer("cells", self.cells, 1, 32)
        for name in ("capacity_ah", "v_full_cell", "v_empty_cell", "hover_current_a", "hover_thrust"):
            positive(name, getattr(self, name))
        for name in ("internal_resistance_ohm", "idle_current_a"):
            non_negative(name, getattr(self, name))
        if self.v_empty_cell >= self.v_full_cell:
            raise ValueError(f"v_empty_cell ({self.v_empty_cell}) must be below v_full_cell ({self.v_full_cell})")
        if self.hover_thrust > 1.0:
            raise ValueError(f"hover_thrust: normalised, must be <= 1, got {self.hover_thrust}")


@dataclass(frozen=True, slots=True)
class BatteryState:
    used_ah: float = 0.0
    current_a: float = 0.0
    voltage_v: float = math.nan
    remaining: float = 1.0  #: 0..1

    @property
    def consumed_mah(self) -> float:
        return self.used_ah * 1000.0


def current_a(p: BatteryParams, thrust: float, armed: bool) -> float:
    """Current drawn at a normalised collective thrust (0..1), A."""
    if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
        raise ValueError(f"thrust must be within [0, 1], got {thrust!r}")
    if not armed:
        return p.idle_current_a
    return p.idle_current_a + p.hover_current_a * (thrust / p.hover_thrust) ** 1.5


def initial(p: BatteryParams) -> BatteryState:
    return BatteryState(0.0, p.idle_current_a, terminal_voltage(p, 0.0, p.idle_current_a), 1.0)


def terminal_voltage(p: BatteryParams, used_ah: float, current: float) -> float:
    frac = min(max(used_ah / p.capacity_ah, 0.0), 1.0)
    v_oc = p.v_full_cell - frac * (p.v_full_cell - p.v_empty_cell)
    return p.cells * (v_oc - current * p.internal_resistance_ohm)


def step(p: BatteryParams, s: BatteryState, dt: float, motor_commands, armed: bool) -> BatteryState:
    """Advance ``dt`` seconds with the motors at ``motor_commands`` (each 0..1)."""
    positive("dt", dt)
    cmds = [min(max(float(c), 0.0), 1.0) for c in motor_commands]
    if not cmds:
        raise ValueError("motor_commands: at least one motor")
    thrust = sum(c * c for c in cmds) / len(cmds)  # T = T_max c^2 per motor
    i = current_a(p, thrust, armed)
    used = s.used_ah + i * dt / 3600.0
    remaining = min(max(1.0 - used / p.capacity_ah, 0.0), 1.0)
    return BatteryState(used, i, terminal_voltage(p, used, i), remaining)
