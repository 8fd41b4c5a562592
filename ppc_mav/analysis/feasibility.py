"""What any bounded input can do against a shrinking funnel: a bound that no controller can beat.

Theorem 3 of the paper promises the prescribed bounds under input
saturation. For one channel that is a double integrator,

    e'' = b u + a(t),   |u| <= u_b,                                   (*)

with e = y - y_d and a(t) = disturbance - y_d'' known in advance, the
smallest value sign(e0) e(t) can take at each time t is reached by pushing
with full authority towards the centre over the whole of [0, t]:

    e_ext(t) = e0 + e0' t + int_0^t (t - s) (a(s) - sign(e0) b u_b) ds.

Every admissible input has sign(e0) e(t) >= sign(e0) e_ext(t), so the funnel
margin 1 - |z1(t)| (eq. 26) of any run is at most

    cap(t) = 1 - sign(e0) z1(e_ext(t), t),

and its minimum over the run at most min_t cap(t). Where cap(t) < 0 the
error has left the funnel whatever the controller did: the bounds are not
feasible from that initial state. None of this uses the controller.

The paper's yaw channel is of the form (*) exactly when Ix = Iy (the drift
(Ix - Iy)/Iz phi' theta' of (72) vanishes and yaw has no gyroscopic term):
b = 1/Iz and a(t) = d23(t) - y_d3''(t). :func:`yaw_cap` evaluates it for a
scenario from the plant, the reference and the funnel alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control import funnel


@dataclass(frozen=True)
class Cap:
    """The best any input within the bound can do on one channel.

    Attributes: ``t`` (s) and ``cap`` (dimensionless) the bound on 1 - |z1(t)|
    on the grid; ``e_ext`` (rad) the extreme error; ``min_cap`` and
    ``min_cap_t_s`` its minimum and where; ``infeasible_from_s`` the first
    time with cap < 0 (None: the bound allows the funnel on the horizon).
    """

    t: np.ndarray
    cap: np.ndarray
    e_ext: np.ndarray
    min_cap: float
    min_cap_t_s: float
    infeasible_from_s: float | None


def extreme_error(t: np.ndarray, e0: float, e0_rate: float, authority: float, a: np.ndarray) -> np.ndarray:
    """e_ext(t) of the module docstring on the grid ``t`` (from 0, s), with
    ``authority`` = b u_b (rad/s^2) and ``a`` = a(t) on the grid (rad/s^2).
    Exact double integral of the piecewise-linear a (trapezoids on the rate)."""
    acc = a - np.sign(e0) * authority
    dt = np.diff(t)
    rate = e0_rate + np.concatenate([[0.0], np.cumsum(0.5 * (acc[1:] + acc[:-1]) * dt)])
    # the position integral of a piecewise-linear acceleration, exactly
    steps = rate[:-1] * dt + dt * dt * (acc[:-1] / 3.0 + acc[1:] / 6.0)
    return e0 + np.concatenate([[0.0], np.cumsum(steps)])


def channel_cap(
    t: np.ndarray, e0: float, e0_rate: float, authority: float, a: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> Cap:
    """The :class:`Cap` of channel (*) against the bounds ``lower < e < upper`` on ``t``."""
    if e0 == 0.0:
        raise ValueError("e0 = 0: the extreme input has no direction; the cap is 1")
    e_ext = extreme_error(t, e0, e0_rate, authority, a)
    z1 = (2.0 * e_ext - (lower + upper)) / (upper - lower)
    cap = 1.0 - np.sign(e0) * z1
    k = int(np.argmin(cap))
    bad = np.flatnonzero(cap < 0.0)
    return Cap(
        t=t,
        cap=cap,
        e_ext=e_ext,
        min_cap=float(cap[k]),
        min_cap_t_s=float(t[k]),
        infeasible_from_s=float(t[bad[0]]) if bad.size else None,
    )


def yaw_cap(scenario, horizon_s: float = 2.0, step_s: float = 1e-4) -> Cap:
    """The cap on the yaw funnel margin of ``scenario`` (paper attitude model).

    Needs Ix = Iy and a disturbance of time alone (checked at two states), so
    that yaw is channel (*); the input bound is the saturation bound. Uses
    the plant (truth), the reference and the funnel; not the controller.
    """
    p = scenario.plant_params
    ix, iy, iz = p.inertia_kg_m2
    if ix != iy:
        raise ValueError(f"yaw is not a double integrator when Ix != Iy ({ix} vs {iy})")
    sat = scenario.controller_params.saturation
    if not sat.enabled:
        raise ValueError("the scenario has no input bound (saturation disabled)")
    plant = scenario.make_plant()
    t = np.arange(0.0, horizon_s + step_s / 2, step_s)
    x0 = np.array(scenario.initial_state, dtype=float)
    x_other = x0 + np.array([0.3, -0.2, 0.1, 1.0, -2.0, 0.5])
    zero = np.zeros(3)
    a = np.empty(t.size)
    ref = scenario.reference
    for i, ti in enumerate(t):
        acc = plant.derivative(ti, x0, zero)[5]
        if i % 1000 == 0 and plant.derivative(ti, x_other, zero)[5] != acc:
            raise ValueError("the yaw acceleration depends on the state: not a double integrator")
        a[i] = acc - ref.derivatives(ti, 2)[2][2]
    e0 = x0[2] - ref.derivatives(0.0, 0)[0][2]
    e0_rate = x0[5] - ref.derivatives(0.0, 1)[1][2]
    perf = scenario.performance
    e0_all = x0[:3] - ref.derivatives(0.0, 0)[0]
    c_lower, c_upper = funnel.bound_scales(e0_all, np.asarray(perf.sigma_lower), np.asarray(perf.sigma_upper))
    b = funnel.bounds(
        t[:, None], np.asarray(perf.rho0), np.asarray(perf.rho_inf), np.asarray(perf.decay_per_s), c_lower, c_upper
    )
    return channel_cap(t, e0, e0_rate, sat.bound / iz, a, b.lower[:, 2], b.upper[:, 2])


def constant_rate_condition(
    gap: float, closing_rate: float, authority: float, disturbance: float, bound_curvature: float
) -> tuple[float, float]:
    """The feasibility test of the funnel's start with the rates frozen at t = 0:
    the gap ``gap`` = rho0 - |e0| (rad) closes at ``closing_rate`` (rad/s),
    and the error can be turned at most at ``authority`` - |``disturbance``|
    plus the bound's own curvature ``bound_curvature`` = rho''(0) (rad/s^2).
    The gap stays open iff closing_rate^2 < 2 gap (authority - |disturbance| +
    bound_curvature). Returns (left, right) of that inequality."""
    return closing_rate**2, 2.0 * gap * (authority - abs(disturbance) + bound_curvature)
