"""Fixed-step integrators for the SITL plant (the hot path: ~1000 steps per simulated second).

Both integrators advance x' = f(t, x, u) with the input u held constant over the
step (zero-order hold, as a flight controller's actuator command is between two
control ticks).

The right-hand side ``f(t, x, u) -> ndarray`` must return a new array of the
same shape as ``x`` (seconds, state units per second); its result is only read.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .checks import integer

RightHandSide = Callable[[float, np.ndarray, np.ndarray], np.ndarray]

__all__ = ["RightHandSide", "rk4_combine", "rk4_stage", "rk4_step", "rk4_substeps", "zoh_step"]


def rk4_combine(x, h, k1, k2, k3, k4):
    """The RK4 update x + h/6 (k1 + 2 k2 + 2 k3 + k4), summed in one order,
    ``((k2 + k3) 2 + k1 + k4) h/6 + x``, that every integrator of the plant
    uses (:func:`rk4_step` on arrays, and through it the rig's compiled
    kernel; the compiled lanes on floats). Plain arithmetic."""
    return ((k2 + k3) * 2.0 + k1 + k4) * (h / 6.0) + x


def rk4_stage(x, h, k, c):
    """The state RK4 takes its next slope at, ``x + (c h) k``: c = 1/2 for
    k2 and k3, 1 for k4 (:func:`rk4_step` on arrays; the compiled lanes on
    floats). Plain arithmetic."""
    return x + (c * h) * k


def rk4_step(f: RightHandSide, t: float, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One classical 4th-order Runge-Kutta step of x' = f(t, x, u), u constant.

        k1 = f(t, x),            k2 = f(t + h/2, x + h/2 k1),
        k3 = f(t + h/2, x + h/2 k2),  k4 = f(t + h, x + h k3),
        x(t + h) ~= x + h/6 (k1 + 2 k2 + 2 k3 + k4)

    Local error O(h^5), global error O(h^4).

    Args:
        f: right-hand side, ``f(t, x, u) -> ndarray`` shaped like ``x``.
        t: time at the start of the step, s.
        x: state at ``t``, ndarray of any shape (not modified).
        u: input held over the step.
        dt: step h, s (not validated here: see :func:`zoh_step`).

    Returns:
        A new ndarray, the state at ``t + dt``.
    """
    half = 0.5 * dt
    k1 = f(t, x, u)
    k2 = f(t + half, rk4_stage(x, dt, k1, 0.5), u)
    k3 = f(t + half, rk4_stage(x, dt, k2, 0.5), u)
    k4 = f(t + dt, rk4_stage(x, dt, k3, 1.0), u)
    return rk4_combine(x, dt, k1, k2, k3, k4)  # a fresh array: f may hand back arrays it still owns


def zoh_step(
    f: RightHandSide,
    t: float,
    x: np.ndarray,
    u: np.ndarray,
    dt: float,
    substeps: int = 1,
) -> np.ndarray:
    """Advance x' = f(t, x, u) by ``dt`` under a zero-order hold on ``u``.

    Runs ``substeps`` RK4 steps of h = dt / substeps; sub-step i starts at
    t + i h (computed from ``t``, not accumulated, so no drift in time).

    Args:
        f: right-hand side, ``f(t, x, u) -> ndarray`` shaped like ``x``.
        t: start time, s.
        x: state at ``t`` (not modified).
        u: input held over the whole interval.
        dt: interval, s; finite and > 0.
        substeps: number of RK4 sub-steps, integer >= 1.

    Returns:
        A new ndarray, the state at ``t + dt``.

    Raises:
        ValueError: if ``dt`` is not finite and positive or ``substeps`` is not
            an integer >= 1.
    """
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")
    return rk4_substeps(f, t, x, u, dt, integer("substeps", substeps, 1))


def rk4_substeps(f, t, x, u, dt, n):
    """:func:`zoh_step` without its checks: ``n`` RK4 steps of h = dt / n,
    sub-step i from t + i h. Plain arithmetic on arrays, so the rig's compiled
    kernel (``paper_attitude.rk4_zoh_kernel``) evaluates this very loop, with
    a compiled ``f``; callers check ``dt`` and ``n`` (``zoh_step`` does)."""
    h = dt / n
    for i in range(n):
        x = rk4_step(f, t + i * h, x, u, h)
    return x
