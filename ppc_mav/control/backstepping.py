"""Barrier-Lyapunov backstepping laws for n-th order MIMO systems, Sec. 3.3.

The functions here are the laws alone, written with plain arithmetic so that
they evaluate on numpy arrays and on :class:`~ppc_mav.control.jet.Jet` values
alike (the jets give the exact ``d alpha/dt`` that the next step needs).

Notation: ``D = chi2 - chi1`` is the width of the funnel and ``k_i`` the gain
of step ``i`` (a vector over the ``m`` channels, the diagonal of ``k_i``).

Decisions on the printed equations
----------------------------------
* NOTES point 7 -- virtual control (33)/(34). With ``z2 = x2 - alpha1``, (32)
  reads ``V1' = sum z1/(1 - z1^2) [2/D (z2 + alpha1 + f1 + Delta1 - yd') - iota]``.
  To obtain the ``-k1 z1^2/(1 - z1^2)`` term of (35) the bracket must equal
  ``-k1 z1 + 2 z2/D``, so::

      alpha1 = -f1 - Delta1_hat + yd' + (D/2)(iota - k1 z1)

  The printed ``+ k1 z1 (chi1 + chi2)/2`` stands where the derivation needs
  ``-k1 z1 (chi2 - chi1)/2``: it is that term times
  ``r = -(chi1 + chi2)/(chi2 - chi1)``, which by (25) is
  ``(sigma_1 - sigma_2)/(sigma_1 + sigma_2)`` for e0 >= 0 and its negative for
  e0 < 0. So its magnitude is wrong in every case (``|r| < 1``: zero for the
  symmetric bounds of Sec. 5, sigma_i1 = sigma_i2), and its sign is right or
  wrong depending on sigma_1 vs sigma_2 and on sign(e0); it never gives the
  ``-k1 z1^2/(1 - z1^2)`` of (35), only ``-r k1 z1^2/(1 - z1^2)``.
* NOTES point 8 -- coupling term Q (39). The cross term of (35) is
  ``sum 2 z1 z2 / (D (1 - z1^2))``, so ``Q_i = 2 z1_i / (D_i (1 - z1_i^2))``:
  (39) misses the factor 2. Q enters the step that follows step 1: alpha2 of
  (38) when n >= 3, and the final control law itself when n = 2, where (48)
  prints ``-z_{n-1}``. :func:`coupling` returns the term for any step.
* NOTES point 11 -- ``d alpha_{i-1}/dt`` is exact: the laws are evaluated on
  jets propagated along the model ``x_i' = x_{i+1} + f_i(x_i) + Delta_i_hat``.
  The estimates ``Delta_i_hat`` are held constant over that expansion: their
  rate depends on the true, unknown Delta (eq. 15), so it cannot be computed;
  it is the only approximation, and it vanishes for unobserved subsystems
  (the quadrotor's Delta1 = 0) and as the observer converges.
"""

from __future__ import annotations

import numpy as np

from . import attitude_law as law


def virtual_control_first(f1, delta1_hat, yd_dot, z1, iota, width, k1):
    """alpha1 = -f1 - Delta1_hat + yd' + (D/2)(iota - k1 z1), eq. (33) derived.

    With this alpha1 and ``x2 = z2 + alpha1``, ``dz1/dt = -k1 z1 + 2 z2/D``
    exactly (given Delta1_hat = Delta1).
    """
    return law.virtual_control_first(f1, delta1_hat, yd_dot, z1, iota, width, k1)


def first_step_coupling(z1, width):
    """Q = 2 z1 / (D (1 - z1^2)), eq. (39) with the factor 2 of (35)."""
    return law.first_step_coupling(z1, width)


def coupling(step: int, z1, width, z_prev):
    """The term ``c_i`` that step ``i`` (i >= 2) subtracts to cancel the cross
    term left by step ``i - 1``: Q for step 2 (eq. 38), ``z_{i-1}`` after (43).
    """
    if step == 2:
        return first_step_coupling(z1, width)
    return z_prev


def virtual_control(c_i, k_i, z_i, f_i, delta_hat_i, alpha_prev_dot):
    """alpha_i = -c_i - k_i z_i - f_i - Delta_i_hat + alpha_{i-1}', eqs. (38), (43)."""
    return -c_i - k_i * z_i - f_i - delta_hat_i + alpha_prev_dot


def barrier_lyapunov(z):
    """V_n of eq. (45) for the error variables ``z`` = [z1, z2, ..., zn].

    ``V = 1/2 sum ln(1/(1 - z1^2)) + 1/2 sum_{j>=2} |z_j|^2``; ``z``: ``(n, m)``.
    """
    z = np.asarray(z, dtype=float)
    return 0.5 * np.sum(np.log(1.0 / (1.0 - z[0] ** 2))) + 0.5 * np.sum(z[1:] ** 2)


def lyapunov_rate_bound(z, gains):
    """Right side of (49): -sum k1 z1^2/(1 - z1^2) - sum_{j>=2} z_j^T k_j z_j."""
    z = np.asarray(z, dtype=float)
    k = np.asarray(gains, dtype=float)
    return -np.sum(k[0] * z[0] ** 2 / (1.0 - z[0] ** 2)) - np.sum(k[1:] * z[1:] ** 2)


def final_law(w, z_n, b_inv, b_sym, law_name: str, threshold: float):
    """The control that makes ``z_n^T b u = z_n^T w``, eqs. (47)-(49).

    ``law_name = "inverse"``: ``u = b^-1 w``; it satisfies (49) for every z_n.

    ``law_name = "projection"``: the paper's (48),
    ``u = z z^T w / (phi ||z||^2)`` with ``phi = z^T b1 z / ||z||^2``, i.e.
    ``u = z (z . w) / (z^T b1 z)`` (b1 the symmetric part of b; b2 drops out
    of ``z^T b z``). It is undefined at z_n = 0 and, being homogeneous of
    degree 0 in z_n, jumps with the direction of z_n near it (NOTES point 9).
    Within ``||z_n|| <= threshold`` we use ``b^-1 w``, which satisfies the
    same identity, so (49) holds on both sides of the switch; only the
    command jumps there. Shapes: ``w``, ``z_n`` ``(m,)``.
    """
    if law.projects(float(z_n @ z_n), threshold, law_name == "projection"):
        return law.final_command(z_n, w, None, float(z_n @ w) / float(z_n @ b_sym @ z_n), True)
    return b_inv @ w


def z1_ultimate_bound(v0, c, rho):
    """The set (55)/(71) that z1 stays in when dV/dt <= -rho V + C, corrected.

    Lemma 4 gives V(t) <= V(0) e^{-rho t} + (C/rho)(1 - e^{-rho t}) <=
    V(0) + C/rho, and V >= (1/2) ln(1/(1 - z1^2)) then gives
    |z1| <= sqrt(1 - exp(-2 (V(0) + C/rho))). The paper prints
    ``V(0) - C/rho``, which is not a bound (it is imaginary once C/rho >
    V(0)). In (68)-(69) the same step is taken with C_s containing
    g_bar ||z_n^T b||, a state, so there it holds only once z_n is bounded.
    """
    return np.sqrt(1.0 - np.exp(-2.0 * (np.asarray(v0) + np.asarray(c) / np.asarray(rho))))
