"""Tests of the Taylor-mode jets used for the exact d alpha/dt (NOTES point 11).

Every expected derivative is a closed form worked out by hand (listed next to
each case) or a finite difference; the jets are evaluated at a time
``t0`` with ``t = Jet.variable(t0, 1, ORDER)``, so ``f(t).derivatives()[k]`` must
be ``d^k f/dt^k (t0)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ppc_mav.control import funnel
from ppc_mav.control.jet import Jet, lift
from sitl.dynamics import chain3, paper_attitude

ORDER = 4
T0 = 0.37


def _fact(k):
    return float(math.factorial(k))


def _tanh_derivs(t):
    T = np.tanh(t)
    s = 1.0 - T * T
    return [T, s, -2.0 * T * s, s * (6.0 * T * T - 2.0), 8.0 * T * s * (2.0 - 3.0 * T * T)]


def _inv_one_minus_sq(x, a=1.0):
    """d^k/dt^k of 1/(1 - x^2), x = a t + c: (a^k k!/2)(1/(1-x)^{k+1} + (-1)^k/(1+x)^{k+1})."""
    return [a**k * _fact(k) / 2.0 * (1.0 / (1.0 - x) ** (k + 1) + (-1.0) ** k / (1.0 + x) ** (k + 1)) for k in range(5)]


# (name, f on a jet, closed-form derivatives 0..4 at T0)
CASES = [
    ("t^5 as (t t)(t t t)", lambda t: (t * t) * (t * t * t), [T0**5, 5 * T0**4, 20 * T0**3, 60 * T0**2, 120 * T0]),
    ("t^3 via __pow__", lambda t: t**3, [T0**3, 3 * T0**2, 6 * T0, 6.0, 0.0]),
    (
        "t exp(2t)",
        lambda t: t * np.exp(2.0 * t),
        [np.exp(2 * T0) * (2.0**k * T0 + k * 2.0 ** (k - 1)) for k in range(5)],
    ),
    ("1/(1+t)", lambda t: 1.0 / (1.0 + t), [(-1.0) ** k * _fact(k) / (1.0 + T0) ** (k + 1) for k in range(5)]),
    # (t^2 + 1)/(t + 2) = t - 2 + 5/(t + 2)
    (
        "(t^2+1)/(t+2)",
        lambda t: (t * t + 1.0) / (t + 2.0),
        [T0 - 2.0 + 5.0 / (T0 + 2.0), 1.0 - 5.0 / (T0 + 2.0) ** 2]
        + [5.0 * (-1.0) ** k * _fact(k) / (T0 + 2.0) ** (k + 1) for k in range(2, 5)],
    ),
    ("exp(-0.9 t)", lambda t: np.exp(-0.9 * t), [(-0.9) ** k * np.exp(-0.9 * T0) for k in range(5)]),
    ("tanh(t)", lambda t: np.tanh(t), _tanh_derivs(T0)),
    ("tanh(t) method", lambda t: t.tanh(), _tanh_derivs(T0)),
    ("1/(1 - t^2)", lambda t: 1.0 / (1.0 - t * t), _inv_one_minus_sq(T0)),
    (
        "1/(1 - x^2), x = 0.5 t + 0.1",
        lambda t: 1.0 / (1.0 - (0.5 * t + 0.1) * (0.5 * t + 0.1)),
        _inv_one_minus_sq(0.5 * T0 + 0.1, a=0.5),
    ),
    # exp(t^2): e^{t^2} [1, 2t, 4t^2 + 2, 8t^3 + 12t, 16t^4 + 48t^2 + 12]
    (
        "exp(t^2)",
        lambda t: np.exp(t * t),
        [np.exp(T0**2) * q for q in (1.0, 2 * T0, 4 * T0**2 + 2, 8 * T0**3 + 12 * T0, 16 * T0**4 + 48 * T0**2 + 12)],
    ),
    ("2 - t (rsub)", lambda t: 2.0 - t, [2.0 - T0, -1.0, 0.0, 0.0, 0.0]),
    ("-t + t (neg, add)", lambda t: -t + 3.0 * t, [2 * T0, 2.0, 0.0, 0.0, 0.0]),
    ("t/3 - 1 (truediv const)", lambda t: t / 3.0 - 1.0, [T0 / 3.0 - 1.0, 1.0 / 3.0, 0.0, 0.0, 0.0]),
]


@pytest.mark.parametrize("f, expected", [pytest.param(f, e, id=n) for n, f, e in CASES])
def test_scalar_jets_against_closed_forms(f, expected):
    t = Jet.variable(T0, 1.0, ORDER)
    out = f(t)
    assert isinstance(out, Jet)
    assert out.order == ORDER
    np.testing.assert_allclose(out.derivatives(), expected, rtol=1e-12, atol=1e-12)


def test_closed_forms_are_right():
    """The hand-derived tables above, checked against finite differences of the
    plain functions (first two derivatives), so a typo there cannot pass."""
    plain = {
        "t exp(2t)": lambda t: t * np.exp(2 * t),
        "(t^2+1)/(t+2)": lambda t: (t * t + 1) / (t + 2),
        "tanh(t)": np.tanh,
        "1/(1 - t^2)": lambda t: 1 / (1 - t * t),
        "1/(1 - x^2), x = 0.5 t + 0.1": lambda t: 1 / (1 - (0.5 * t + 0.1) ** 2),
        "exp(t^2)": lambda t: np.exp(t * t),
    }
    table = {n: e for n, _, e in CASES}
    h = 1e-4
    for name, g in plain.items():
        d = table[name]
        assert d[0] == pytest.approx(g(T0), rel=1e-14)
        assert d[1] == pytest.approx((g(T0 + h) - g(T0 - h)) / (2 * h), rel=1e-7)
        assert d[2] == pytest.approx((g(T0 + h) - 2 * g(T0) + g(T0 - h)) / h**2, rel=1e-5)
        # third and fourth from differences of the jet-free second derivative formula
        d2 = lambda s, g=g: (g(s + h) - 2 * g(s) + g(s - h)) / h**2
        assert d[3] == pytest.approx((d2(T0 + 1e-2) - d2(T0 - 1e-2)) / 2e-2, rel=2e-3, abs=1e-3)


def test_vector_jets_elementwise():
    x0 = np.array([0.1, -0.4, 0.7])
    rate = np.array([1.0, 2.0, -0.5])
    x = Jet.variable(x0, rate, ORDER)  # x(tau) = x0 + rate tau
    out = 1.0 / (1.0 - x * x)
    expected = np.array([_inv_one_minus_sq(x0[i], a=rate[i]) for i in range(3)]).T
    np.testing.assert_allclose(out.derivatives(), expected, rtol=1e-12)


# ------------------------------------------------------------- funnel on jets
@pytest.mark.parametrize("t0", [0.0, 1.2, 4.0])
def test_performance_on_a_time_jet(t0):
    rho0, rho_inf, l = 8.0, 0.5, 0.9
    tau = Jet.variable(t0, 1.0, ORDER)
    rho, rho_d, rho_dd = funnel.performance(tau, rho0, rho_inf, l)
    gap = (rho0 - rho_inf) * np.exp(-l * t0)
    # d^k rho = (-l)^k gap for k >= 1: the -l, l^2, -l^3, l^4 pattern
    expected = [gap + rho_inf] + [(-l) ** k * gap for k in range(1, ORDER + 1)]
    np.testing.assert_allclose(rho.derivatives(), expected, rtol=1e-13)
    np.testing.assert_allclose(rho_d.derivatives(), [(-l) ** (k + 1) * gap for k in range(ORDER + 1)], rtol=1e-13)
    np.testing.assert_allclose(rho_dd.derivatives(), [(-l) ** (k + 2) * gap for k in range(ORDER + 1)], rtol=1e-13)


def test_funnel_on_vector_jets_satisfies_eq_28():
    """z1 of (26) on jets: its first derivative is 2 e'/(chi2 - chi1) - iota (28)."""
    m, t0 = 3, 0.6
    rho0, rho_inf, l = np.array([8.0, 8.0, 10.0]), np.array([0.5, 0.5, 0.5]), np.array([0.9, 0.9, 0.9])
    c_lower, c_upper = np.array([-0.3, -1.0, -1.4]), np.array([1.2, 1.0, 0.4])
    tau = Jet.variable(np.full(m, t0), 1.0, 2)
    e0, e_rate = np.array([1.0, -0.5, 0.2]), np.array([0.3, 2.0, -1.0])
    e = Jet.variable(e0, e_rate, 2)
    b = funnel.bounds(tau, rho0, rho_inf, l, c_lower, c_upper)
    z1 = funnel.transform(e, b.lower, b.upper)
    bv = funnel.bounds(t0, rho0, rho_inf, l, c_lower, c_upper)
    np.testing.assert_allclose(z1.value, funnel.transform(e0, bv.lower, bv.upper), rtol=1e-14)
    np.testing.assert_allclose(
        z1.derivatives()[1], 2 * e_rate / (bv.upper - bv.lower) - funnel.iota(e0, bv), rtol=1e-12
    )
    # and against a finite difference of the plain functions
    h = 1e-5

    def z_plain(t):
        bb = funnel.bounds(t, rho0, rho_inf, l, c_lower, c_upper)
        return funnel.transform(e0 + e_rate * (t - t0), bb.lower, bb.upper)

    np.testing.assert_allclose(
        z1.derivatives()[2], (z_plain(t0 + h) - 2 * z_plain(t0) + z_plain(t0 - h)) / h**2, rtol=1e-4
    )


# ------------------------------------------------------------------- indexing
def test_indexing_of_trailing_axes():
    rng = np.random.default_rng(4)
    d = rng.normal(size=(ORDER + 1, 4, 3))
    j = Jet.from_derivatives(d)
    np.testing.assert_allclose(j[..., [2, 0]].derivatives(), d[:, :, [2, 0]], rtol=1e-14)
    np.testing.assert_allclose(j[1].derivatives(), d[:, 1], rtol=1e-14)
    np.testing.assert_allclose(j[:, 1:].derivatives(), d[:, :, 1:], rtol=1e-14)
    np.testing.assert_allclose(j[2, 1].derivatives(), d[:, 2, 1], rtol=1e-14)
    np.testing.assert_allclose(j[-1, ...].derivatives(), d[:, -1], rtol=1e-14)
    assert j[1].order == ORDER and j[1].value.shape == (3,)


# ---------------------------------------------------------- mixing with numpy
X0 = np.array([0.5, 1.5, -2.0])
A = np.array([2.0, -1.0, 0.25])


def _x():
    return Jet.variable(X0, 1.0, ORDER)  # x(tau) = X0 + tau


# (name, f(x, A), closed-form derivatives as an (ORDER+1, 3) array)
def _zeros_after(first, second):
    out = np.zeros((ORDER + 1, 3))
    out[0], out[1] = first, second
    return out


MIXED = [
    ("ndarray * Jet", lambda x: A * x, _zeros_after(A * X0, A)),
    ("Jet * ndarray", lambda x: x * A, _zeros_after(A * X0, A)),
    ("Jet + ndarray", lambda x: x + A, _zeros_after(X0 + A, 1.0)),
    ("ndarray + Jet", lambda x: A + x, _zeros_after(X0 + A, 1.0)),
    ("ndarray - Jet", lambda x: A - x, _zeros_after(A - X0, -1.0)),
    ("Jet - ndarray", lambda x: x - A, _zeros_after(X0 - A, 1.0)),
    ("Jet / ndarray", lambda x: x / A, _zeros_after(X0 / A, 1.0 / A)),
    ("ndarray / Jet", lambda x: A / x, np.array([A * (-1.0) ** k * _fact(k) / X0 ** (k + 1) for k in range(5)])),
    ("np.exp(Jet)", lambda x: np.exp(x), np.array([np.exp(X0)] * 5)),
    ("np.exp(ndarray * Jet)", lambda x: np.exp(A * x), np.array([A**k * np.exp(A * X0) for k in range(5)])),
    ("np.tanh(Jet)", lambda x: np.tanh(x), np.array(_tanh_derivs(X0))),
    ("np.multiply(ndarray, Jet)", lambda x: np.multiply(A, x), _zeros_after(A * X0, A)),
    ("np.negative(Jet)", lambda x: np.negative(x), _zeros_after(-X0, -1.0)),
]


@pytest.mark.parametrize("f, expected", [pytest.param(f, e, id=n) for n, f, e in MIXED])
def test_mixing_with_numpy_arrays(f, expected):
    out = f(_x())
    assert isinstance(out, Jet), type(out)
    assert out.c.shape == (ORDER + 1, 3)
    np.testing.assert_allclose(out.derivatives(), expected, rtol=1e-12, atol=1e-14)


def test_jet_plus_broadcasting_ndarray():
    """Jet + ndarray broadcasts like numpy: a (3,) jet plus a (2, 3) array is a (2, 3) jet."""
    arr = np.array([[1.0, 2.0, 3.0], [10.0, 20.0, 30.0]])
    out = _x() + arr
    assert out.c.shape == (ORDER + 1, 2, 3)
    np.testing.assert_allclose(out.value, X0 + arr)
    np.testing.assert_allclose(out.derivatives()[1], np.ones((2, 3)))


def test_mixing_jets_of_different_orders_truncates():
    a = Jet.variable(T0, 1.0, 4)
    b = Jet.variable(2.0, 3.0, 2)
    out = a * b
    assert out.order == 2
    # (T0 + tau)(2 + 3 tau) = 2 T0 + (2 + 3 T0) tau + 3 tau^2
    np.testing.assert_allclose(out.derivatives(), [2 * T0, 2 + 3 * T0, 6.0], rtol=1e-14)
    assert lift(a, 2).order == 2 and lift(b, 4).order == 2
    np.testing.assert_allclose(lift(np.array([1.0, 2.0]), 3).c, [[1.0, 2.0], [0, 0], [0, 0], [0, 0]])


# ------------------------------------------------- broadcasting across ranks
# Jets of different rank, and a jet against an ndarray of higher rank, must
# broadcast like numpy over the element axes, never mixing an element axis
# with the coefficient axis. (An earlier jet.py failed all three below: a
# ValueError for the first, silently wrong coefficients for the other two.)
def test_scalar_time_jet_times_vector_array():
    tau = Jet.variable(T0, 1.0, ORDER)
    for out in (A * tau, tau * A, np.multiply(A, tau)):  # as funnel.performance does with vector l
        assert out.c.shape == (ORDER + 1, 3)
        np.testing.assert_allclose(out.derivatives(), _zeros_after(A * T0, A), rtol=1e-14)


def test_scalar_time_jet_in_vector_performance():
    """order + 1 == m is the case where a misaligned product does not raise."""
    rho0, rho_inf, l = np.array([8.0, 10.0]), np.array([0.5, 0.5]), np.array([0.9, 1.7])
    for order in (1, 2, 4):
        tau = Jet.variable(0.3, 1.0, order)
        rho = funnel.performance(tau, rho0, rho_inf, l)[0]
        gap = (rho0 - rho_inf) * np.exp(-l * 0.3)
        expected = [gap + rho_inf] + [(-l) ** k * gap for k in range(1, order + 1)]
        np.testing.assert_allclose(rho.derivatives(), expected, rtol=1e-13)


def test_vector_jet_times_matrix_array():
    arr = np.arange(1.0, 16.0).reshape(5, 3)  # 5 rows == ORDER + 1 on purpose
    for out in (_x() * arr, arr * _x()):
        assert out.c.shape == (ORDER + 1, 5, 3)
        np.testing.assert_allclose(out.value, X0 * arr)
        np.testing.assert_allclose(out.derivatives()[1], arr)
        np.testing.assert_allclose(out.derivatives()[2:], 0.0)
    out = _x() / arr
    np.testing.assert_allclose(out.derivatives()[1], 1.0 / arr)


def test_jets_of_different_rank():
    t = Jet.variable(T0, 1.0, 2)  # scalar jet
    v = Jet.variable(X0, A, 2)  # (3,) jet, X0 + A tau
    s = t + v
    assert s.c.shape == (3, 3)
    np.testing.assert_allclose(s.derivatives(), [T0 + X0, 1.0 + A, np.zeros(3)], rtol=1e-14)
    p = t * v  # (T0 + tau)(X0 + A tau) = T0 X0 + (X0 + T0 A) tau + A tau^2
    np.testing.assert_allclose(p.derivatives(), [T0 * X0, X0 + T0 * A, 2 * A], rtol=1e-14)
    np.testing.assert_allclose((v * t).derivatives(), p.derivatives(), rtol=1e-14)
    q = v / t  # d/dt (x/t) at tau = 0: (A T0 - X0)/T0^2
    np.testing.assert_allclose(q.derivatives()[1], (A * T0 - X0) / T0**2, rtol=1e-13)


# --------------------------------------------- from_derivatives / derivative
def test_from_derivatives_round_trip():
    rng = np.random.default_rng(5)
    d = rng.normal(size=(ORDER + 1, 2, 3))
    j = Jet.from_derivatives(d)
    np.testing.assert_allclose(j.derivatives(), d, rtol=1e-14)
    # normalised coefficients: c_k = d_k / k!
    for k in range(ORDER + 1):
        np.testing.assert_allclose(j.c[k], d[k] / _fact(k), rtol=1e-14)
    np.testing.assert_allclose(Jet.from_derivatives([1.0, 2.0, 6.0, 24.0]).c, [1.0, 2.0, 3.0, 4.0])


def test_derivative_shifts():
    rng = np.random.default_rng(6)
    d = rng.normal(size=(ORDER + 1, 3))
    j = Jet.from_derivatives(d)
    dj = j.derivative()
    assert dj.order == ORDER - 1
    np.testing.assert_allclose(dj.derivatives(), d[1:], rtol=1e-14)
    np.testing.assert_allclose(dj.derivative().derivatives(), d[2:], rtol=1e-14)
    # derivative of a computed jet: d/dt exp(-0.9 t) = -0.9 exp(-0.9 t)
    e = np.exp(-0.9 * Jet.variable(T0, 1.0, ORDER))
    np.testing.assert_allclose(e.derivative().derivatives(), (-0.9 * e).derivatives()[:-1], rtol=1e-13)


# ------------------------------------------------------ plant drifts on jets
def _fd_directional(f, x, v, h=1e-6):
    return (f(x + h * v) - f(x - h * v)) / (2 * h)


@pytest.mark.parametrize("seed", range(4))
def test_paper_attitude_drift_directional_derivative(seed):
    rng = np.random.default_rng(seed)
    p = paper_attitude.AttitudeParams(rotor_speed_sum_rad_s=1.0)
    x, v = rng.normal(size=3), rng.normal(size=3)
    f = lambda z: paper_attitude.known_drift(z, p)  # noqa: E731
    jet = paper_attitude.known_drift(Jet.variable(x, v, 1), p)
    np.testing.assert_allclose(jet.value, f(x), rtol=1e-14)
    np.testing.assert_allclose(jet.c[1], _fd_directional(f, x, v), rtol=1e-7, atol=1e-10)
    # J(x) v by hand: f = c * [x1 x2, x2 x0, x0 x1]
    c = p.drift_coefficients
    jv = c * np.array([v[1] * x[2] + x[1] * v[2], v[2] * x[0] + x[2] * v[0], v[0] * x[1] + x[0] * v[1]])
    np.testing.assert_allclose(jet.c[1], jv, rtol=1e-13)
    # second order: c_2 = 1/2 D^2 f[v, v]
    jet2 = paper_attitude.known_drift(Jet.variable(x, v, 2), p)
    h = 1e-4
    np.testing.assert_allclose(2 * jet2.c[2], (f(x + h * v) - 2 * f(x) + f(x - h * v)) / h**2, rtol=1e-5, atol=1e-8)


def test_paper_attitude_drift_on_batched_jets():
    rng = np.random.default_rng(7)
    p = paper_attitude.AttitudeParams()
    x, v = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    jet = paper_attitude.known_drift(Jet.variable(x, v, 1), p)
    f = lambda z: paper_attitude.known_drift(z, p)  # noqa: E731
    np.testing.assert_allclose(jet.c[1], _fd_directional(f, x, v), rtol=1e-7, atol=1e-10)


@pytest.mark.parametrize("i", [1, 2, 3])
@pytest.mark.parametrize("seed", range(3))
def test_chain3_drift_directional_derivative(i, seed):
    rng = np.random.default_rng(100 + seed)
    x, v = rng.normal(size=2), rng.normal(size=2)
    f = lambda z: chain3.known_drift(i, z)  # noqa: E731
    jet = chain3.known_drift(i, Jet.variable(x, v, 1))
    np.testing.assert_allclose(jet.value, f(x), rtol=1e-14)
    np.testing.assert_allclose(jet.c[1], _fd_directional(f, x, v), rtol=1e-7, atol=1e-10)
    jet2 = chain3.known_drift(i, Jet.variable(x, v, 2))
    h = 1e-4
    np.testing.assert_allclose(2 * jet2.c[2], (f(x + h * v) - 2 * f(x) + f(x - h * v)) / h**2, rtol=1e-5, atol=1e-7)
