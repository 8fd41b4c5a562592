"""Tests of the prescribed-performance funnel (Sec. 2.3, eqs. 24-30).

Expected values come from closed forms worked out by hand, finite differences
or properties (Definition 2, eq. 9, eq. 27), never from the implementation. For
the two places where the code departs from the printed paper (NOTES points 1
and 6) the printed form is written out below and shown to fail the same check.
"""

from __future__ import annotations

import numpy as np
import pytest

from ppc_mav.control import funnel

# (rho0, rho_inf, l): the paper's values and a few others.
PERF_CASES = [
    pytest.param(8.0, 0.5, 0.9, id="paper-roll"),
    pytest.param(10.0, 0.5, 0.9, id="paper-yaw"),
    pytest.param(1.0, 0.05, 3.0, id="fast"),
    pytest.param(2.0, 1.5, 0.2, id="slow-narrow"),
]


# --------------------------------------------------------------- printed forms
def printed_rho(t, rho0, rho_inf, l):
    """The performance function as printed in Sec. 2.3 / Sec. 5: e^{+l t}."""
    return (rho0 - rho_inf) * np.exp(l * t) + rho_inf


def printed_inverse(z1, lower, upper):
    """The last line of (30)/(60) as printed: no /2 on the second term."""
    return z1 * (upper - lower) / 2.0 + (lower + upper)


# ------------------------------------------------------------ property checks
def satisfies_definition_2(rho_fn, rho_inf, l):
    """Definition 2: rho positive, strictly decreasing, rho(t) -> rho_inf.

    Decrease is checked over 20 time constants (where the gap is still far
    above rounding), the limit at 40 time constants.
    """
    t = np.linspace(0.0, 20.0 / l, 4001)
    with np.errstate(over="ignore"):
        r = np.asarray(rho_fn(t), dtype=float)
        r_end = float(rho_fn(40.0 / l))
    return bool(
        np.all(np.isfinite(r))
        and np.all(r > 0.0)
        and np.all(np.diff(r) < 0.0)
        and abs(r_end - rho_inf) < 1e-12 * max(1.0, rho_inf)
    )


# ------------------------------------------------------------ performance (1)
@pytest.mark.parametrize("rho0, rho_inf, l", PERF_CASES)
def test_performance_satisfies_definition_2_and_printed_does_not(rho0, rho_inf, l):
    project = lambda t: funnel.performance(t, rho0, rho_inf, l)[0]  # noqa: E731
    printed = lambda t: printed_rho(t, rho0, rho_inf, l)  # noqa: E731
    assert satisfies_definition_2(project, rho_inf, l)
    assert not satisfies_definition_2(printed, rho_inf, l)
    # The printed form grows without bound: already past rho0 after 1 s.
    assert printed_rho(1.0, rho0, rho_inf, l) > rho0


@pytest.mark.parametrize("rho0, rho_inf, l", PERF_CASES)
def test_performance_endpoints(rho0, rho_inf, l):
    rho, rho_d, rho_dd = funnel.performance(0.0, rho0, rho_inf, l)
    assert rho == pytest.approx(rho0, rel=1e-15)
    # d/dt at 0 of (rho0 - rho_inf) e^{-lt}: -l (rho0 - rho_inf); second: l^2 (...)
    assert rho_d == pytest.approx(-l * (rho0 - rho_inf), rel=1e-14)
    assert rho_dd == pytest.approx(l * l * (rho0 - rho_inf), rel=1e-14)
    # One time constant later the gap has shrunk by exactly e.
    r1 = funnel.performance(1.0 / l, rho0, rho_inf, l)[0]
    assert (r1 - rho_inf) == pytest.approx((rho0 - rho_inf) / np.e, rel=1e-14)


@pytest.mark.parametrize("rho0, rho_inf, l", PERF_CASES)
@pytest.mark.parametrize("t", [0.0, 0.3, 1.7, 5.0])
def test_performance_derivatives_match_finite_differences(rho0, rho_inf, l, t):
    h = 1e-4
    f = lambda s: funnel.performance(s, rho0, rho_inf, l)[0]  # noqa: E731
    _, rho_d, rho_dd = funnel.performance(t, rho0, rho_inf, l)
    fd1 = (f(t + h) - f(t - h)) / (2 * h)
    fd2 = (f(t + h) - 2 * f(t) + f(t - h)) / h**2
    scale = (rho0 - rho_inf) * max(l, l * l)
    assert rho_d == pytest.approx(fd1, rel=1e-6, abs=1e-9 * scale)
    assert rho_dd == pytest.approx(fd2, rel=1e-4, abs=1e-6 * scale)
    # The returned rho_dot is itself differentiated correctly.
    g = lambda s: funnel.performance(s, rho0, rho_inf, l)[1]  # noqa: E731
    assert rho_dd == pytest.approx((g(t + h) - g(t - h)) / (2 * h), rel=1e-6, abs=1e-9 * scale)


# ----------------------------------------------------------- bound_scales (25)
# Eq. (25) by hand, sigma_lower = sigma_i1 = 0.3, sigma_upper = sigma_i2 = 1.2:
#   e0 >= 0: chi1 = -sigma_i1 rho, chi2 = +sigma_i2 rho
#   e0 <  0: chi1 = -sigma_i2 rho, chi2 = +sigma_i1 rho
@pytest.mark.parametrize(
    "e0, expected_lower, expected_upper",
    [
        (2.5, -0.3, 1.2),
        (1e-12, -0.3, 1.2),
        (0.0, -0.3, 1.2),
        (-0.0, -0.3, 1.2),  # -0.0 >= 0 is true
        (-1e-12, -1.2, 0.3),
        (-4.0, -1.2, 0.3),
    ],
)
def test_bound_scales_sign_rule_scalar(e0, expected_lower, expected_upper):
    c_lower, c_upper = funnel.bound_scales(e0, 0.3, 1.2)
    assert float(c_lower) == expected_lower
    assert float(c_upper) == expected_upper


def test_bound_scales_per_channel_asymmetric():
    e0 = np.array([0.7, -0.2, 0.0, -3.0])
    s1 = np.array([0.1, 0.2, 0.3, 0.4])  # sigma_i1
    s2 = np.array([1.0, 2.0, 3.0, 4.0])  # sigma_i2
    c_lower, c_upper = funnel.bound_scales(e0, s1, s2)
    np.testing.assert_array_equal(c_lower, [-0.1, -2.0, -0.3, -4.0])
    np.testing.assert_array_equal(c_upper, [1.0, 0.2, 3.0, 0.4])


def test_bound_scales_agree_with_eq_9():
    """(25) restates (9): -sigma1 rho < sign(e0) e < sigma2 rho, sign(0) := +1."""
    rng = np.random.default_rng(9)
    e0 = rng.normal(size=(200, 3))
    s1 = np.array([0.2, 0.5, 1.0])
    s2 = np.array([1.5, 0.7, 1.0])
    rho = 2.0
    e = rng.uniform(-3.5, 3.5, size=e0.shape)
    c_lower, c_upper = funnel.bound_scales(e0, s1, s2)
    inside_25 = (c_lower * rho < e) & (e < c_upper * rho)
    sgn = np.where(e0 >= 0.0, 1.0, -1.0)
    inside_9 = (-s1 * rho < sgn * e) & (sgn * e < s2 * rho)
    np.testing.assert_array_equal(inside_25, inside_9)
    assert 0 < inside_9.sum() < inside_9.size  # both outcomes occur


def test_bounds_are_scaled_performance_with_derivatives():
    t, rho0, rho_inf, l = 0.8, np.array([8.0, 8.0, 10.0]), 0.5, 0.9
    c_lower, c_upper = np.array([-0.5, -1.0, -2.0]), np.array([1.5, 1.0, 0.25])
    b = funnel.bounds(t, rho0, rho_inf, l, c_lower, c_upper)
    gap = (rho0 - rho_inf) * np.exp(-l * t)
    rho, rho_d, rho_dd = gap + rho_inf, -l * gap, l * l * gap
    np.testing.assert_allclose(b.lower, c_lower * rho, rtol=1e-15)
    np.testing.assert_allclose(b.upper, c_upper * rho, rtol=1e-15)
    np.testing.assert_allclose(b.lower_dot, c_lower * rho_d, rtol=1e-15)
    np.testing.assert_allclose(b.upper_dot, c_upper * rho_d, rtol=1e-15)
    np.testing.assert_allclose(b.lower_ddot, c_lower * rho_dd, rtol=1e-15)
    np.testing.assert_allclose(b.upper_ddot, c_upper * rho_dd, rtol=1e-15)


# ------------------------------------------------------ transform (26) and (30)
def _asymmetric_bounds(rng, shape):
    lower = -rng.uniform(0.1, 3.0, size=shape)
    upper = rng.uniform(0.1, 3.0, size=shape)
    return lower, upper


@pytest.mark.parametrize("shape", [(3,), (50, 3), (4, 7, 2)])
def test_transform_round_trip_asymmetric(shape):
    rng = np.random.default_rng(26)
    lower, upper = _asymmetric_bounds(rng, shape)
    e = rng.uniform(lower, upper)
    z1 = funnel.transform(e, lower, upper)
    np.testing.assert_allclose(funnel.inverse_transform(z1, lower, upper), e, rtol=1e-12, atol=1e-12)
    z = rng.uniform(-1.5, 1.5, size=shape)  # also outside the funnel
    np.testing.assert_allclose(
        funnel.transform(funnel.inverse_transform(z, lower, upper), lower, upper), z, rtol=1e-12, atol=1e-12
    )


def test_printed_inverse_fails_round_trip_on_asymmetric_bounds():
    rng = np.random.default_rng(30)
    lower, upper = _asymmetric_bounds(rng, (200, 3))
    e = rng.uniform(lower, upper)
    z1 = funnel.transform(e, lower, upper)
    ours = funnel.inverse_transform(z1, lower, upper)
    printed = printed_inverse(z1, lower, upper)
    assert np.max(np.abs(ours - e)) < 1e-12
    # The printed form is off by (chi1 + chi2)/2, large for these bounds.
    np.testing.assert_allclose(printed - e, 0.5 * (lower + upper), atol=1e-12)
    assert np.max(np.abs(printed - e)) > 0.5
    # ... and only symmetric bounds hide the mistake.
    sym = funnel.transform(e, -upper, upper)
    assert np.max(np.abs(printed_inverse(sym, -upper, upper) - funnel.inverse_transform(sym, -upper, upper))) < 1e-12


@pytest.mark.parametrize(
    "e, lower, upper, z_expected",
    [
        (0.0, -1.0, 1.0, 0.0),
        (0.5, -1.0, 1.0, 0.5),
        (1.0, -1.0, 3.0, 0.0),  # the midpoint of (-1, 3)
        (3.0, -1.0, 3.0, 1.0),
        (-1.0, -1.0, 3.0, -1.0),
        (-2.0, -0.5, 2.5, -2.0),  # (2(-2) - 2)/3
    ],
)
def test_transform_by_hand(e, lower, upper, z_expected):
    assert funnel.transform(e, lower, upper) == pytest.approx(z_expected, abs=1e-15)


@pytest.mark.parametrize("shape", [(1000,), (100, 3)])
def test_z1_inside_unit_interval_iff_error_inside_bounds(shape):
    rng = np.random.default_rng(27)
    lower, upper = _asymmetric_bounds(rng, shape)
    width = upper - lower
    e = rng.uniform(lower - 0.5 * width, upper + 0.5 * width)
    # Add points just inside and just outside both bounds.
    eps = 1e-9 * width
    e = np.concatenate([e, lower + eps, lower - eps, upper - eps, upper + eps])
    lo = np.concatenate([lower] * 5)
    up = np.concatenate([upper] * 5)
    z1 = funnel.transform(e, lo, up)
    np.testing.assert_array_equal(np.abs(z1) < 1.0, (lo < e) & (e < up))


# ------------------------------------------------------------------- iota (29)
RHO0, RHO_INF, L = np.array([8.0, 8.0, 10.0]), np.array([0.5, 0.5, 0.5]), np.array([0.9, 0.9, 0.9])
C_LOWER, C_UPPER = np.array([-0.3, -1.0, -1.4]), np.array([1.2, 1.0, 0.4])  # asymmetric


def e_of_t(t):
    """A known smooth error trajectory, one column per channel."""
    return np.array([3.0 * np.cos(1.3 * t), 0.5 * np.sin(2.0 * t) + 0.2 * t * np.exp(-t), -1.0 + 0.4 * np.sin(t)])


def e_dot_of_t(t):
    return np.array([-3.9 * np.sin(1.3 * t), np.cos(2.0 * t) + 0.2 * (1.0 - t) * np.exp(-t), 0.4 * np.cos(t)])


def z1_of_t(t):
    b = funnel.bounds(t, RHO0, RHO_INF, L, C_LOWER, C_UPPER)
    return funnel.transform(e_of_t(t), b.lower, b.upper)


def iota_without_second_term(e, b):
    """A plausible mistake in (29), kept to show the check discriminates."""
    return (b.lower_dot + b.upper_dot) / (b.upper - b.lower)


@pytest.mark.parametrize("t", [0.0, 0.4, 1.1, 2.5, 6.0])
def test_iota_satisfies_eq_28_along_a_trajectory(t):
    h = 1e-5
    dz1_fd = (z1_of_t(t + h) - z1_of_t(t - h)) / (2 * h)
    b = funnel.bounds(t, RHO0, RHO_INF, L, C_LOWER, C_UPPER)
    width = b.upper - b.lower
    predicted = 2.0 * e_dot_of_t(t) / width - funnel.iota(e_of_t(t), b)
    np.testing.assert_allclose(predicted, dz1_fd, rtol=1e-6, atol=1e-8)
    wrong = 2.0 * e_dot_of_t(t) / width - iota_without_second_term(e_of_t(t), b)
    assert np.max(np.abs(wrong - dz1_fd)) > 1e-3


# ------------------------------------------------------------------- batching
def test_everything_works_on_batched_arrays():
    rng = np.random.default_rng(2021)
    n, m = 64, 3
    e0 = rng.normal(scale=3.0, size=(n, m))
    s1, s2 = np.array([0.4, 1.0, 0.7]), np.array([1.3, 1.0, 0.2])
    c_lower, c_upper = funnel.bound_scales(e0, s1, s2)
    assert c_lower.shape == c_upper.shape == (n, m)
    t = rng.uniform(0.0, 5.0, size=(n, 1))  # one time per vehicle
    b = funnel.bounds(t, RHO0, RHO_INF, L, c_lower, c_upper)
    e = rng.uniform(b.lower, b.upper)
    z1 = funnel.transform(e, b.lower, b.upper)
    io = funnel.iota(e, b)
    back = funnel.inverse_transform(z1, b.lower, b.upper)
    for arr in (b.lower, b.upper, b.lower_dot, b.upper_ddot, z1, io, back):
        assert arr.shape == (n, m)
    assert np.all(np.abs(z1) < 1.0)
    np.testing.assert_allclose(back, e, rtol=1e-12, atol=1e-12)
    for k in range(n):  # row k equals the unbatched computation
        ck_lo, ck_up = funnel.bound_scales(e0[k], s1, s2)
        bk = funnel.bounds(float(t[k, 0]), RHO0, RHO_INF, L, ck_lo, ck_up)
        np.testing.assert_allclose(b.lower[k], bk.lower, rtol=1e-15)
        np.testing.assert_allclose(b.upper_dot[k], bk.upper_dot, rtol=1e-15)
        np.testing.assert_allclose(z1[k], funnel.transform(e[k], bk.lower, bk.upper), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(io[k], funnel.iota(e[k], bk), rtol=1e-13, atol=1e-15)


def test_iota_batched_matches_finite_difference():
    """Eq. (28) row by row on a batch of trajectories e_k(t) = a_k sin(w_k t + p_k)."""
    rng = np.random.default_rng(28)
    n, m = 20, 3
    a = rng.uniform(0.1, 2.0, size=(n, m))
    w = rng.uniform(0.5, 3.0, size=(n, m))
    p = rng.uniform(0.0, 2 * np.pi, size=(n, m))
    c_lower = -rng.uniform(0.2, 1.5, size=(n, m))
    c_upper = rng.uniform(0.2, 1.5, size=(n, m))

    def z1(t):
        b = funnel.bounds(t, RHO0, RHO_INF, L, c_lower, c_upper)
        return funnel.transform(a * np.sin(w * t + p), b.lower, b.upper)

    t, h = 0.9, 1e-5
    b = funnel.bounds(t, RHO0, RHO_INF, L, c_lower, c_upper)
    e, e_dot = a * np.sin(w * t + p), a * w * np.cos(w * t + p)
    predicted = 2.0 * e_dot / (b.upper - b.lower) - funnel.iota(e, b)
    np.testing.assert_allclose(predicted, (z1(t + h) - z1(t - h)) / (2 * h), rtol=1e-6, atol=1e-8)
