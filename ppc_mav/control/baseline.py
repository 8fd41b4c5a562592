"""A conventional cascaded attitude controller, for side-by-side comparison.

In the style of PX4's ``mc_att_control`` / ``mc_rate_control``: an angle
P loop produces a rate setpoint (plus the reference rate as feed-forward,
limited to ``rate_limit_rad_s``), and a rate PID with a clamped integrator and
a derivative on the measured rate produces the angular acceleration demand.
The output is that demand through the same known input matrix the PPC law
uses, ``u = b^-1 a_sp``, so gains are in angular-acceleration units and do
not depend on the airframe; it has no model of ``f_2`` and no observer.

Same interface as :class:`~ppc_mav.control.ppc.PPCController`: ``init`` and
a pure ``step(state, t, x, ref) -> (u, state, diagnostics)``. Order n = 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from . import attitude_law as law
from . import saturation
from .params import _vector, check_width
from .ppc import Diagnostics


@dataclass(frozen=True)
class BaselineParams:
    """Gains per channel (roll, pitch, yaw)."""

    angle_p: tuple[float, ...] = field(
        metadata={"doc": "angle loop P (1/s). PX4 MC_ROLL_P/MC_PITCH_P 6.5, MC_YAW_P 2.8."}
    )
    rate_p: tuple[float, ...] = field(metadata={"doc": "rate loop P (1/s): angular acceleration per rate error."})
    rate_i: tuple[float, ...] = field(metadata={"doc": "rate loop I (1/s^2)."})
    rate_d: tuple[float, ...] = field(metadata={"doc": "rate loop D on the measured rate (-)."})
    integrator_limit: tuple[float, ...] = field(
        metadata={"doc": "clamp of the I contribution (rad/s^2), as PX4 MC_RR_INT_LIM."}
    )
    rate_limit_rad_s: tuple[float, ...] = field(
        metadata={"doc": "rate setpoint limit (rad/s), as PX4 MC_ROLLRATE_MAX."}
    )
    output_limit: float = field(default=math.inf, metadata={"doc": "per-channel bound on u (unit of u); inf for none."})
    max_dt_s: float = field(default=0.02, metadata={"doc": "clamp of the step between updates (s)."})

    def __post_init__(self):
        m = len(self.angle_p)
        for name in ("angle_p", "rate_p", "rate_limit_rad_s"):
            check_width(name, getattr(self, name), m)
            _vector(name, getattr(self, name), positive=True)
        for name in ("rate_i", "rate_d", "integrator_limit"):
            check_width(name, getattr(self, name), m)
            _vector(name, getattr(self, name), nonnegative=True)
        if not self.output_limit > 0.0:
            raise ValueError(f"output_limit: must be > 0, got {self.output_limit!r}")
        if not (math.isfinite(self.max_dt_s) and self.max_dt_s > 0.0):
            raise ValueError(f"max_dt_s: must be > 0, got {self.max_dt_s!r}")

    @property
    def width(self) -> int:
        return len(self.angle_p)


class BaselineState(NamedTuple):
    t: float
    integral: np.ndarray  #: (m,) I contribution, rad/s^2
    rate: np.ndarray  #: (m,) last measured rate, for the D term


class BaselineController:
    """Cascaded angle-P / rate-PID; see the module docstring."""

    def __init__(self, params: BaselineParams, model):
        if model.order != 2 or model.width != params.width:
            raise ValueError(
                f"the baseline flies order-2 models of width {params.width}; got order {model.order}, width {model.width}"
            )
        self.params = params
        self.model = model
        self.b_inv = np.linalg.inv(np.asarray(model.input_matrix(), dtype=float))
        self.angle_p = np.asarray(params.angle_p)
        self.rate_p, self.rate_i = np.asarray(params.rate_p), np.asarray(params.rate_i)
        self.rate_d, self.i_lim = np.asarray(params.rate_d), np.asarray(params.integrator_limit)
        self.rate_lim = np.asarray(params.rate_limit_rad_s)

    def init(self, t: float, x, ref) -> BaselineState:
        x = np.asarray(x, dtype=float)
        return BaselineState(t=float(t), integral=np.zeros(self.params.width), rate=x[1].copy())

    def restart_funnel(self, state: BaselineState, t: float, x, ref) -> BaselineState:
        """The baseline has no funnel; its integrator carries on."""
        return state

    def step(self, state: BaselineState, t: float, x, ref):
        x = np.asarray(x, dtype=float)
        ref = np.asarray(ref, dtype=float)
        dt = law.elapsed(t, state.t, self.params.max_dt_s, min, max)  # the PPC law's clamped step
        angle, rate = x[0], x[1]
        e = angle - ref[0]
        rate_sp = np.clip(-self.angle_p * e + ref[1], -self.rate_lim, self.rate_lim)
        rate_err = rate_sp - rate
        integral = np.clip(state.integral + dt * self.rate_i * rate_err, -self.i_lim, self.i_lim)
        rate_dot = (rate - state.rate) / dt if dt > 0.0 else np.zeros_like(rate)
        accel_sp = self.rate_p * rate_err + integral - self.rate_d * rate_dot
        v = self.b_inv @ accel_sp
        u = saturation.saturate(v, self.params.output_limit)  # the actuators' per-channel clip (56)
        nan = np.full((2, self.params.width), np.nan)
        diag = Diagnostics(
            e=e,
            lower=np.full_like(e, np.nan),
            upper=np.full_like(e, np.nan),
            z=nan,
            delta_hat=nan,
            w_norm=nan,
            v=v,
            u=u,
            gamma=np.zeros_like(e),
        )
        return u, BaselineState(t=float(t), integral=integral, rate=rate.copy()), diag
