"""Prescribed performance: the funnel, its bounds and the error transformation.

Sec. 2.3 and Sec. 3.2 of Wang, Wang and Sun (FITEE 2021). The formulas are
written once, per channel, in :mod:`ppc_mav.control.attitude_law`; the
functions here apply them to arrays and jets. Every function is
element-wise over the ``m`` output channels and works on numpy arrays of any
leading shape (a batch of vehicles) as well as on the Taylor jets of
:mod:`ppc_mav.control.jet`, so the backstepping laws can be differentiated
exactly.

Decision on the printed performance function (NOTES point 1)
-----------------------------------------------------------
The paper prints ``rho(t) = (rho0 - rho_inf) e^{l t} + rho_inf`` with
``l = 0.9``. That grows without bound, while Definition 2 requires a positive,
*decreasing* function tending to ``rho_inf``. We implement
``rho(t) = (rho0 - rho_inf) exp(-l t) + rho_inf``; ``l`` is the decay rate in
1/s. ``tests/test_funnel.py`` checks the decrease and the limit.

Decision on the inverse transformation (NOTES point 6)
-----------------------------------------------------
The last lines of (30) and (60) print ``e = z1 (chi2 - chi1)/2 + (chi1 + chi2)``;
inverting (26) gives ``e = z1 (chi2 - chi1)/2 + (chi1 + chi2)/2``. The printed
form is wrong whenever the bounds are asymmetric; :func:`inverse_transform`
implements the derived one and the round trip is tested.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import attitude_law as law


@dataclass(frozen=True)
class FunnelBounds:
    """The prescribed bounds of eq. (25) and their first two time derivatives.

    All fields have shape ``(..., m)``: ``lower`` is chi_i1 < 0, ``upper`` is
    chi_i2 > 0, in the units of the output (rad for the quadrotor).
    """

    lower: object
    upper: object
    lower_dot: object
    upper_dot: object
    lower_ddot: object
    upper_ddot: object


def performance(t, rho0, rho_inf, decay_per_s):
    """Performance function rho(t) and its first two derivatives.

    ``rho(t) = (rho0 - rho_inf) exp(-l t) + rho_inf`` (Sec. 2.3 with the sign
    of the exponent corrected, see the module docstring). ``t`` is the time
    since the funnel started, s. Returns ``(rho, rho_dot, rho_ddot)``.
    """
    return law.performance(t, rho0, rho_inf, decay_per_s, np.exp)


def bound_scales(e0, sigma_lower, sigma_upper):
    """Signed multipliers of rho for the lower and upper bound, eq. (25).

    With ``e0 >= 0`` the error comes down from above, so the lower bound
    (``-sigma_1 rho``, sigma_1 small) limits the overshoot below zero; with
    ``e0 < 0`` the roles swap. Returns ``(c_lower, c_upper)`` with
    ``chi_1 = c_lower * rho`` and ``chi_2 = c_upper * rho``.
    """
    e0 = np.asarray(e0, dtype=float)
    positive = e0 >= 0.0
    c_lower = np.where(positive, -sigma_lower, -sigma_upper)
    c_upper = np.where(positive, sigma_upper, sigma_lower)
    return c_lower, c_upper


def bounds(t, rho0, rho_inf, decay_per_s, c_lower, c_upper) -> FunnelBounds:
    """The bounds chi_1(t) < e < chi_2(t) of eqs. (24)-(25) with derivatives."""
    return FunnelBounds(*law.bounds(t, rho0, rho_inf, decay_per_s, c_lower, c_upper, np.exp))


def transform(e, lower, upper):
    """Transformed error z1 = (2e - (chi1 + chi2)) / (chi2 - chi1), eq. (26).

    ``|z1| < 1`` is exactly ``chi1 < e < chi2`` (eq. 27).
    """
    return law.transform(e, lower, upper)


def inverse_transform(z1, lower, upper):
    """Tracking error from z1: e = z1 (chi2 - chi1)/2 + (chi1 + chi2)/2.

    The inverse of (26); the last line of (30)/(60) misses the second ``/2``
    (NOTES point 6).
    """
    return law.inverse_transform(z1, lower, upper)


def iota(e, b: FunnelBounds):
    """iota of eq. (29), so that dz1/dt = 2 de/dt / (chi2 - chi1) - iota (28)."""
    return law.iota(e, b.lower, b.upper, b.lower_dot, b.upper_dot)
