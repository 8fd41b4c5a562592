"""Finite-time RBF neural-network disturbance observer, eqs. (10)-(16).

One observer runs for each observed subsystem ``i`` of the strict-feedback
system (1). Its state is the state estimate ``x_hat_i`` (shape ``(m,)``) and
the NN weights ``W_hat_i`` (shape ``(m, K)``); the estimate of the lumped
disturbance ``Delta_i = Delta f_i + d_i`` (eq. 12) is an algebraic function of
that state and the measured ``x_i``.

Decisions on the printed equations
----------------------------------
* NOTES point 2 -- (14) vs (15). (14) prints the update of the *derivative* of
  the estimate, but (15) and the proof (17)-(20) use ``Delta_hat`` itself::

      Delta_hat = W_hat^T S(varsigma) + nu tanh(s / theta) + k0 sig(s)^alpha

  with ``s = x - x_hat``. We implement that (:func:`estimate`). Read as a
  derivative, a constant disturbance with the NN term at zero gives
  ``s'' = -(nu tanh(s/theta) + k0 sig(s)^alpha)``, an undamped oscillator that
  never converges
  (``tests/test_observer.py`` shows both).
* NOTES point 3 -- ``s^alpha`` with ``alpha = a/b``, ``a < b`` odd: the real
  odd root, i.e. the signed power ``sign(s)|s|^alpha`` element-wise
  (:func:`signed_power`). ``np.power`` of a negative base gives NaN.
* NOTES point 4 -- the adaptive law (16) is printed for the unknown weight
  error ``W_tilde = W* - W_hat`` and with a sign that does not cancel the
  ``tr(W_tilde^T S s^T)`` term of (18). The proof needs
  ``Gamma^-1 dW_tilde/dt + S s^T = kappa W_hat``, so that what remains is
  ``kappa tr(W_tilde^T W_hat) = kappa tr(W_tilde^T W* - W_tilde^T W_tilde)``,
  the sigma-modification term the proof then bounds. With ``W*`` constant::

      dW_hat/dt = Gamma (S s^T - kappa W_hat)

  (:func:`weight_rate`).
* NOTES point 5 -- ``theta = 1/(1 + l^2)``: ``l`` is not defined in Sec. 3.1.
  ``theta`` (the tanh width, in the units of ``s``) is a parameter of its own;
  the paper configs set it to ``1/(1 + 0.9^2)`` reading ``l`` as the funnel
  decay rate ``l_i = 0.9``, the only ``l`` with that name nearby.
* The network structure (NOTES point 12): per axis ``j`` a network with input
  ``varsigma_ij = (x_ij, dx_hat_ij/dt)`` -- the state and the observer's own
  estimate of its derivative, since the derivative is not measured -- and
  ``K`` Gaussian neurons on a grid of centres (eq. 11). ``Gamma`` and
  ``kappa`` are per axis (the paper's ``Gamma_1..3``, ``kappa_1..3``).
"""

from __future__ import annotations

import numpy as np

from . import attitude_law as law


def signed_power(s, alpha: float):
    """sig(s)^alpha = sign(s) |s|^alpha, element-wise (NOTES point 3)."""
    return law.signed_power(s, alpha, np.power, np.sign)


def rbf_centres(values: np.ndarray, dim: int) -> np.ndarray:
    """Grid of RBF centres: every combination of ``values`` in ``dim`` inputs.

    Returns shape ``(len(values)**dim, dim)``.
    """
    grids = np.meshgrid(*([np.asarray(values, dtype=float)] * dim), indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=-1)


def rbf(varsigma, centres: np.ndarray, width: float):
    """Gaussian activations S of eq. (11).

    ``varsigma``: inputs, shape ``(..., m, d)``; ``centres``: ``(K, d)``;
    ``width``: b_j, the same for every neuron. Returns ``(..., m, K)`` with
    ``S_k = exp(-|varsigma - c_k|^2 / b^2)`` (:func:`.attitude_law.gaussian`).
    """
    diff = varsigma[..., None, :] - centres
    return law.gaussian(np.einsum("...kd,...kd->...k", diff, diff), -1.0 / (width * width), np.exp)


def estimate(s, weights, activations, nu, theta, k0, alpha):
    """Lumped-disturbance estimate, eq. (14) third line read as in (15).

    ``s``: ``(..., m)``; ``weights``, ``activations``: ``(..., m, K)``;
    ``nu``, ``k0``: per axis ``(m,)``; ``theta`` the tanh width; ``alpha``
    the fractional power a/b. Returns ``Delta_hat``, shape ``(..., m)``.
    """
    nn = np.einsum("...k,...k->...", weights, activations)
    return law.disturbance_estimate(nn, s, nu, theta, k0, alpha, np.tanh, signed_power)


def weight_rate(weights, activations, s, gain, sigma_mod):
    """dW_hat/dt = Gamma (S s^T - kappa W_hat), eq. (16) for W_hat (NOTES 4).

    Per axis: ``dW_j/dt = Gamma_j (S_j s_j - kappa_j W_j)``. ``gain`` (Gamma)
    and ``sigma_mod`` (kappa) have shape ``(m,)``.
    """
    return law.weight_rate(gain[:, None], activations, s[..., None], sigma_mod[:, None], weights)


def observer_error_rate(delta, delta_hat):
    """ds/dt = Delta - Delta_hat, eq. (15): what the observer error obeys."""
    return delta - delta_hat
