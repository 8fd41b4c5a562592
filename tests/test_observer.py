"""Tests of the finite-time RBF NN disturbance observer, eqs. (10)-(20).

NOTES points 2-4 are checked against the printed forms, written out below:
``s^alpha`` read as ``np.power`` (point 3), the printed adaptive law (16)
(point 4) and (14) read literally, with ``Delta_hat`` integrated (point 2).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ppc_mav.control import observer

ALPHA = 9.0 / 11.0  # the paper's a/b
THETA = 1.0 / (1.0 + 0.9**2)  # the configs' tanh width (NOTES 5)


# --------------------------------------------------------------- printed forms
def printed_power(s, alpha):
    """``s^alpha`` of (14) read as an ordinary real power."""
    with np.errstate(invalid="ignore"):
        return np.power(s, alpha)


def printed_weight_rate(weights, activations, s, gain, sigma_mod, w_star):
    """(16) as printed, dW_tilde/dt = Gamma (S s^T + kappa W_tilde), turned into
    the rate of W_hat = W* - W_tilde (W* constant)."""
    w_tilde = w_star - weights
    return -gain[:, None] * (activations * s[:, None] + sigma_mod[:, None] * w_tilde)


# ----------------------------------------------------------- signed power (3)
@pytest.mark.parametrize(
    "s, alpha, expected",
    [
        (-8.0, 1.0 / 3.0, -2.0),
        (8.0, 1.0 / 3.0, 2.0),
        (-27.0, 1.0 / 3.0, -3.0),
        (-32.0, 3.0 / 5.0, -8.0),  # fifth root -2, cubed
        (-1.0, ALPHA, -1.0),
        (0.0, ALPHA, 0.0),
        (2.0**11, ALPHA, 2.0**9),
        (-(2.0**11), ALPHA, -(2.0**9)),
    ],
)
def test_signed_power_is_the_real_odd_root(s, alpha, expected):
    assert float(observer.signed_power(s, alpha)) == pytest.approx(expected, rel=1e-14, abs=0.0)
    printed = float(printed_power(s, alpha))
    if s < 0:
        assert np.isnan(printed)  # the printed s^alpha has no real value
    else:
        assert printed == pytest.approx(expected, rel=1e-14, abs=0.0)


def test_signed_power_9_11_on_negative_inputs():
    s = np.linspace(-5.0, 5.0, 2001)
    y = observer.signed_power(s, ALPHA)
    assert np.all(np.isfinite(y))
    np.testing.assert_allclose(observer.signed_power(-s, ALPHA), -y, rtol=0, atol=0)  # odd
    # y is the real root of y^11 = s^9 (both sides odd powers, so signs agree).
    np.testing.assert_allclose(y**11, s**9, rtol=1e-12, atol=1e-300)
    assert np.all(np.diff(y) > 0.0)  # monotone, as a sig function must be
    # np.power gives NaN on every negative input.
    p = printed_power(s, ALPHA)
    assert np.all(np.isnan(p[s < 0])) and np.all(np.isfinite(p[s >= 0]))


def test_signed_power_keeps_shape():
    s = np.random.default_rng(3).normal(size=(4, 2, 3))
    y = observer.signed_power(s, ALPHA)
    assert y.shape == s.shape
    np.testing.assert_allclose(np.abs(y), np.abs(s) ** ALPHA, rtol=1e-15)
    np.testing.assert_array_equal(np.sign(y), np.sign(s))


# ----------------------------------------------------------------- RBF (11)
@pytest.mark.parametrize(
    "values, dim",
    [([-2.0, -1.0, 0.0, 1.0, 2.0], 2), ([0.0, 1.5], 3), ([0.25, -0.5, 4.0], 1), ([1.0], 2)],
)
def test_rbf_centres_grid(values, dim):
    c = observer.rbf_centres(np.array(values), dim)
    assert c.shape == (len(values) ** dim, dim)
    expected = np.array(list(itertools.product(values, repeat=dim)), dtype=float).reshape(-1, dim)
    np.testing.assert_array_equal(c, expected)
    assert len({tuple(r) for r in c}) == c.shape[0]  # no duplicates


@pytest.mark.parametrize("lead", [(), (5,), (2, 3)])
def test_rbf_matches_explicit_loop(lead):
    rng = np.random.default_rng(11)
    m, d, width = 3, 2, 1.7
    centres = observer.rbf_centres([-2.0, -1.0, 0.0, 1.0, 2.0], d)
    varsigma = rng.normal(scale=1.5, size=lead + (m, d))
    got = observer.rbf(varsigma, centres, width)
    assert got.shape == lead + (m, centres.shape[0])
    flat_in = varsigma.reshape(-1, m, d)
    flat_out = got.reshape(-1, m, centres.shape[0])
    for n in range(flat_in.shape[0]):
        for j in range(m):
            for k in range(centres.shape[0]):
                sq = sum((flat_in[n, j, q] - centres[k, q]) ** 2 for q in range(d))
                assert flat_out[n, j, k] == pytest.approx(np.exp(-sq / width**2), rel=1e-13, abs=1e-300)


def test_rbf_peak_is_one_at_its_centre():
    centres = observer.rbf_centres([-1.0, 0.0, 1.0], 2)
    acts = observer.rbf(centres[None, 4:5, :], centres, 0.8)  # the input is centre 4
    assert acts[0, 0, 4] == 1.0
    assert np.all(acts[0, 0, np.arange(9) != 4] < 1.0)


# ------------------------------------------------------- estimate (14)/(15)
def test_estimate_by_hand():
    s = np.array([0.3, -0.2, 0.0])
    w = np.array([[1.0, 2.0], [0.5, -1.0], [3.0, 0.0]])
    act = np.array([[0.1, 0.2], [0.4, 0.3], [0.9, 0.5]])
    nu, k0, theta, alpha = np.array([1.0, 2.0, 3.0]), np.array([0.01, 0.02, 0.1]), 0.5, 1.0 / 3.0
    expected = np.array(
        [
            1.0 * 0.1 + 2.0 * 0.2 + 1.0 * np.tanh(0.6) + 0.01 * 0.3 ** (1.0 / 3.0),
            0.5 * 0.4 - 1.0 * 0.3 + 2.0 * np.tanh(-0.4) - 0.02 * 0.2 ** (1.0 / 3.0),
            3.0 * 0.9 + 0.0,
        ]
    )
    np.testing.assert_allclose(observer.estimate(s, w, act, nu, theta, k0, alpha), expected, rtol=1e-14)


# --------------------------------------------------------- tanh bound of (19)
@pytest.mark.parametrize("theta", [0.01, 0.1, THETA, 1.0, 3.0])
def test_tanh_bound_of_eq_19(theta):
    s = np.linspace(-40.0 * theta, 40.0 * theta, 400001)
    gap = np.abs(s) - s * np.tanh(s / theta)
    assert np.all(gap >= -1e-15 * theta)
    assert gap.max() <= 0.2785 * theta
    assert gap.max() >= 0.2784 * theta  # and the constant is tight


# ------------------------------------------------ adaptive law (16) (NOTES 4)
def _lyapunov_setup(seed):
    rng = np.random.default_rng(seed)
    m, k = 3, 6
    p = dict(
        nu=rng.uniform(0.5, 2.0, m),
        k0=rng.uniform(0.01, 0.5, m),
        gain=rng.uniform(1.0, 200.0, m),  # Gamma_j
        kappa=rng.uniform(0.01, 0.5, m),
        theta=THETA,
    )
    acts = rng.uniform(0.0, 1.0, (m, k))  # a fixed activation vector S
    w_star = rng.normal(size=(m, k))
    s = rng.normal(scale=0.7, size=m)
    w_hat = rng.normal(size=(m, k))
    return p, acts, w_star, s, w_hat


def _flow(p, acts, w_star, rate_fn):
    """Right side of (s, W_hat): eq. (15) with Delta = W*^T S, and rate_fn."""

    def f(s, w_hat):
        delta = np.sum(w_star * acts, axis=-1)  # no approximation error
        delta_hat = observer.estimate(s, w_hat, acts, p["nu"], p["theta"], p["k0"], ALPHA)
        return observer.observer_error_rate(delta, delta_hat), rate_fn(w_hat, s)

    return f


def _v0(p, w_star, s, w_hat):
    """V0 of (17): 1/2 s^T s + 1/2 tr(W_tilde^T Gamma^-1 W_tilde), Gamma per axis."""
    w_tilde = w_star - w_hat
    return 0.5 * s @ s + 0.5 * np.sum(w_tilde**2 / p["gain"][:, None])


def _dv0_along_flow(p, w_star, s, w_hat, f, h=1e-4):
    ds, dw = f(s, w_hat)
    # V0 is quadratic, so the central difference along the flow is exact up to rounding.
    return (_v0(p, w_star, s + h * ds, w_hat + h * dw) - _v0(p, w_star, s - h * ds, w_hat - h * dw)) / (2 * h)


def _dv0_claimed(p, w_star, s, w_hat):
    """What (18) leaves once the S s^T cross term cancels (no epsilon)."""
    w_tilde = w_star - w_hat
    return (
        -s @ (p["nu"] * np.tanh(s / p["theta"]))
        - s @ (p["k0"] * observer.signed_power(s, ALPHA))
        + np.sum(p["kappa"] * np.sum(w_tilde * w_hat, axis=-1))
    )


@pytest.mark.parametrize("seed", range(8))
def test_weight_rate_cancels_the_cross_term_in_V0(seed):
    p, acts, w_star, s, w_hat = _lyapunov_setup(seed)
    ours = _flow(p, acts, w_star, lambda w, s_: observer.weight_rate(w, acts, s_, p["gain"], p["kappa"]))
    printed = _flow(p, acts, w_star, lambda w, s_: printed_weight_rate(w, acts, s_, p["gain"], p["kappa"], w_star))
    claimed = _dv0_claimed(p, w_star, s, w_hat)
    scale = 1.0 + abs(claimed)
    assert _dv0_along_flow(p, w_star, s, w_hat, ours) == pytest.approx(claimed, rel=1e-7, abs=1e-7 * scale)
    assert abs(_dv0_along_flow(p, w_star, s, w_hat, printed) - claimed) > 1e-2 * scale


def test_weight_rate_by_hand():
    w = np.array([[1.0, -2.0], [0.5, 0.0]])
    act = np.array([[0.2, 0.4], [1.0, 0.5]])
    s = np.array([0.5, -1.0])
    gain, kappa = np.array([10.0, 2.0]), np.array([0.1, 0.5])
    expected = np.array(
        [
            [10.0 * (0.2 * 0.5 - 0.1 * 1.0), 10.0 * (0.4 * 0.5 + 0.1 * 2.0)],
            [2.0 * (1.0 * -1.0 - 0.5 * 0.5), 2.0 * (0.5 * -1.0 - 0.0)],
        ]
    )
    np.testing.assert_allclose(observer.weight_rate(w, act, s, gain, kappa), expected, rtol=1e-14)


# ----------------------------------------------- convergence (NOTES point 2)
NU = np.array([1.0, 1.0, 1.0])
K0 = np.array([0.01, 0.01, 0.1])  # the paper's k0
DELTA = np.array([0.5, -0.3, 0.5])


def _run_constant_disturbance(printed_reading: bool, dt=1e-3, t_end=10.0):
    """x' = Delta (constant), x_hat' = Delta_hat, weights held at zero.

    Returns Delta_hat - Delta at every step.
    """
    k = 25
    weights, acts = np.zeros((3, k)), np.zeros((3, k))
    x, x_hat, delta_hat_state = np.zeros(3), np.zeros(3), np.zeros(3)
    steps = int(round(t_end / dt))
    err = np.empty((steps, 3))
    for i in range(steps):
        s = x - x_hat
        if printed_reading:
            # (14) literally: the third line is the rate of Delta_hat.
            delta_hat = delta_hat_state
            delta_hat_state = delta_hat_state + dt * (NU * np.tanh(s / THETA) + K0 * observer.signed_power(s, ALPHA))
        else:
            delta_hat = observer.estimate(s, weights, acts, NU, THETA, K0, ALPHA)
        err[i] = delta_hat - DELTA
        x = x + dt * DELTA
        x_hat = x_hat + dt * delta_hat
    return err


def test_observer_converges_on_a_constant_disturbance():
    err = _run_constant_disturbance(printed_reading=False)
    last = err[-2000:]  # the last 2 s
    assert np.max(np.abs(last)) < 1e-3
    assert np.max(np.abs(err[0])) > 0.2  # it did start far off


def test_printed_reading_of_14_oscillates():
    err = _run_constant_disturbance(printed_reading=True)
    last = err[-2000:]
    # An undamped oscillator s'' = -(nu tanh(s/theta) + k0 sig(s)^alpha): the
    # error keeps an amplitude of the order of Delta itself.
    assert np.all(np.max(np.abs(last), axis=0) > 0.1)
    assert np.all(np.ptp(last, axis=0) > 0.1)
