"""Layouts of the arrays the compiled kernels read, each declared once.

A kernel takes a few arrays and reads them by name: ``P[AXIS.k1, a]`` is
axis ``a``'s first backstepping gain, ``sc[SCALAR.bound]`` the saturation
bound. Each table below is the one place a layout is written; the index
constants are generated from it, and :func:`axis_rows` / :func:`scalar_row`
are the one place a controller's parameters are put into it (the batch
packer and the single-vehicle controller both call them).

numba reads the index namedtuples as compile-time constants, so a named
index costs what a literal one did.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np


def _index(name: str, names: tuple[str, ...]):
    """A namedtuple instance whose field ``n`` holds the position of ``n`` in ``names``."""
    return namedtuple(name, names)(*range(len(names)))


#: Per-axis parameters of one vehicle, ``P[row, axis]`` (a batch: ``P[vehicle, row, axis]``).
#: ``m_*`` the controller's model (b's diagonal, f2's coefficients), ``p_*`` the plant's,
#: ``k1, k2`` the backstepping gains, ``rho0 .. c_upper`` the funnel, ``nu .. kappa`` the
#: observer, ``d_off``/``r_off`` the constant parts of the disturbance and the reference.
AXIS_ROWS = (
    "m_gain",
    "m_drift",
    "p_gain",
    "k1",
    "k2",
    "rho0",
    "rho_inf",
    "decay",
    "c_lower",
    "c_upper",
    "nu",
    "k0",
    "learn",
    "kappa",
    "p_drift",
    "p_gyro",
    "d_off",
    "r_off",
)
AXIS = _index("AxisRow", AXIS_ROWS)

#: Per-vehicle scalars, ``sc[column]``; flags are 1.0 (on) or 0.0 (off).
SCALARS = (
    "alpha",
    "tanh_width",
    "centre_width",
    "projection",
    "projection_threshold",
    "saturated",
    "bound",
    "gamma_in_error",
    "max_dt",
)
SCALAR = _index("Scalar", SCALARS)

#: Outputs of one single-vehicle step, ``out[row, axis]``, laid out so that every
#: field of :class:`~ppc_mav.control.ppc.Diagnostics` is a view of one block:
#: ``z`` is rows z1..z2, ``delta_hat`` and ``w_norm`` are (2, 3) with a NaN row for
#: the unobserved subsystem 1.
OUT_ROWS = ("e", "lower", "upper", "z1", "z2", "nan_1", "delta_hat", "nan_2", "w_norm", "v", "u", "gamma")
OUT = _index("OutRow", OUT_ROWS)


#: The metrics the batch kernel folds as it flies, per vehicle (``mf[vehicle, column]``),
#: each with the value it starts from: samples folded, violations of |z1| < 1 and the
#: time of the first, samples in the metrics window and its first and last time, the
#: time the vehicle diverged (NaN: never). ``analysis.metrics.compute_metrics`` takes
#: the same quantities from a recorded time series.
METRIC_SCALARS = {
    "samples": 0.0,
    "violations": 0.0,
    "first_violation": float("nan"),
    "window": 0.0,
    "window_t0": float("nan"),
    "window_t1": float("nan"),
    "diverged": float("nan"),
}
MS = _index("MetricScalar", tuple(METRIC_SCALARS))

#: Per axis (``ma[vehicle, axis, column]``): the least funnel margin, the windowed sum of
#: squared errors and largest error, the largest |u| and |v|, samples at the saturation
#: bound, the windowed total variation of u and the last u it was taken from.
METRIC_AXIS = {
    "margin": float("inf"),
    "sum_e2": 0.0,
    "max_e": 0.0,
    "max_u": 0.0,
    "max_v": 0.0,
    "saturated": 0.0,
    "tv": 0.0,
    "last_u": float("nan"),
}
MA = _index("MetricAxis", tuple(METRIC_AXIS))


def metric_accumulators(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The accumulators of :data:`METRIC_SCALARS` ``(n, columns)`` and
    :data:`METRIC_AXIS` ``(n, 3, columns)`` at their starting values."""
    mf = np.tile(np.array(list(METRIC_SCALARS.values())), (n, 1))
    ma = np.tile(np.array(list(METRIC_AXIS.values())), (n, 3, 1))
    return mf, ma


def state_offsets(k):
    """Where each slot of the single-vehicle controller's state buffer starts,
    for ``k`` neurons per axis, and its length: the funnel's start ``t0``, the
    time of the last step, the funnel's scales (eq. 25), then what is
    propagated between steps -- observer state, compensator, weights -- and,
    in the same order, the rates it is propagated with. Plain arithmetic: the
    kernels inline it, :func:`state_slots` names it.

    Returns ``(t0, t_prev, c_lower, c_upper, xhat, gam, W, xhat_rate, gam_rate, W_rate, end)``.
    """
    xhat = 8
    xhat_rate = xhat + 6 + 3 * k
    return 0, 1, 2, 5, xhat, xhat + 3, xhat + 6, xhat_rate, xhat_rate + 3, xhat_rate + 6, xhat_rate + 6 + 3 * k


STATE_SLOTS = ("t0", "t_prev", "c_lower", "c_upper", "xhat", "gam", "W", "xhat_rate", "gam_rate", "W_rate")


def state_slots(k: int) -> dict[str, slice]:
    """:func:`state_offsets` as a slice per name of :data:`STATE_SLOTS`, plus
    ``propagated`` (xhat .. W) and ``rates`` (xhat_rate .. W_rate)."""
    at = state_offsets(k)
    slots = {name: slice(at[i], at[i + 1]) for i, name in enumerate(STATE_SLOTS)}
    slots["propagated"] = slice(slots["xhat"].start, slots["W"].stop)
    slots["rates"] = slice(slots["xhat_rate"].start, slots["W_rate"].stop)
    return slots


def axis_rows(params, nominal, performance=None) -> dict[str, np.ndarray]:
    """The controller's rows of :data:`AXIS_ROWS` (``m_*``, gains, funnel
    rates, observer) from its :class:`~ppc_mav.control.params.PPCParams` and
    the nominal :class:`~sitl.dynamics.paper_attitude.AttitudeParams` of its
    model; ``performance`` instead of ``params.performance`` when given (a
    scenario's own [performance])."""
    o, f = params.observer, performance or params.performance
    rows = {
        "m_gain": nominal.input_gains,
        "m_drift": nominal.drift_coefficients,
        "k1": params.gains[0],
        "k2": params.gains[1],
        "rho0": f.rho0,
        "rho_inf": f.rho_inf,
        "decay": f.decay_per_s,
        "nu": o.nu,
        "k0": o.k0,
        "learn": o.learning_rate,
        "kappa": o.sigma_mod,
    }
    return {name: np.asarray(value, dtype=float) for name, value in rows.items()}


def scalar_row(params) -> np.ndarray:
    """The :data:`SCALARS` of a controller, in that order."""
    o, sat = params.observer, params.saturation
    values = {
        "alpha": o.alpha,
        "tanh_width": o.tanh_width,
        "centre_width": o.centre_width,
        "projection": 1.0 if params.law == "projection" else 0.0,
        "projection_threshold": params.projection_threshold,
        "saturated": 1.0 if sat.enabled else 0.0,
        "bound": sat.bound if sat.enabled else 1.0,
        "gamma_in_error": 1.0 if (sat.enabled and sat.gamma_in_error) else 0.0,
        "max_dt": params.max_dt_s,
    }
    return np.array([values[name] for name in SCALARS], dtype=float)
