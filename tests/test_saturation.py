"""Tests of the input saturation and its auxiliary system, eqs. (56)-(61).

NOTES point 10: (56) is printed with the vector norm; the printed reading is
written out below and shown to enlarge small channels.
"""

from __future__ import annotations

import numpy as np
import pytest

from ppc_mav.control import attitude_law, saturation

TANH_1 = np.tanh(1.0)


def printed_saturate(v, bound):
    """(56) as printed: sign(v) u_b if ||v|| >= u_b, else v."""
    v = np.asarray(v, dtype=float)
    return np.sign(v) * bound if np.linalg.norm(v) >= bound else v


def never_enlarges(sat, v, bound):
    """|u_s,i| <= |v_i| and |u_s,i| <= u_b for every channel, sign kept."""
    u = np.asarray(sat(v, bound), dtype=float)
    return bool(np.all(np.abs(u) <= np.abs(v)) and np.all(np.abs(u) <= bound) and np.all(u * v >= 0.0))


# -------------------------------------------------------------- saturate (56)
@pytest.mark.parametrize(
    "v, bound, expected",
    [
        ([0.2, 0.25, 0.0], 0.3, [0.2, 0.25, 0.0]),
        ([0.5, -0.1, 0.0], 0.3, [0.3, -0.1, 0.0]),
        ([-0.7, 0.31, -0.3], 0.3, [-0.3, 0.3, -0.3]),
        ([1e6, -1e6, 0.29], 0.3, [0.3, -0.3, 0.29]),
        ([2.0, -3.0], 2.5, [2.0, -2.5]),
        ([0.1, -0.2, 5.0], np.inf, [0.1, -0.2, 5.0]),
    ],
)
def test_saturate_clips_each_channel(v, bound, expected):
    np.testing.assert_array_equal(saturation.saturate(np.array(v), bound), expected)


def test_printed_norm_reading_enlarges_a_small_channel():
    v, ub = np.array([0.2, 0.25, 0.0]), 0.3
    assert np.linalg.norm(v) > ub  # the printed condition triggers
    np.testing.assert_allclose(printed_saturate(v, ub), [0.3, 0.3, 0.0])
    assert not never_enlarges(printed_saturate, v, ub)
    assert never_enlarges(saturation.saturate, v, ub)


def test_saturate_never_enlarges_random_inputs():
    rng = np.random.default_rng(56)
    for _ in range(500):
        v = rng.normal(scale=0.4, size=3)
        assert never_enlarges(saturation.saturate, v, 0.3)


def test_saturate_batched_and_per_channel_bounds():
    v = np.array([[0.5, -0.5, 0.1], [-2.0, 0.05, 3.0]])
    bound = np.array([0.3, 0.1, 1.0])
    np.testing.assert_array_equal(saturation.saturate(v, bound), [[0.3, -0.1, 0.1], [-0.3, 0.05, 1.0]])


# --------------------------------------------------------------- smooth (57)
@pytest.mark.parametrize("bound", [0.3, 1.0, 4.0])
def test_smooth_is_scaled_tanh(bound):
    v = np.linspace(-10 * bound, 10 * bound, 1001)
    h = saturation.smooth(v, bound)
    # (57)'s second form: (e^{v/u_b} - e^{-v/u_b}) / (e^{v/u_b} + e^{-v/u_b}) times u_b
    a, b = np.exp(v / bound), np.exp(-v / bound)
    np.testing.assert_allclose(h, bound * (a - b) / (a + b), rtol=1e-13, atol=1e-15)
    assert np.all(np.abs(h) < bound)
    assert np.all(np.diff(h) > 0.0)
    # slope 1 at the origin: h(v) ~ v for small v
    assert saturation.smooth(1e-6 * bound, bound) == pytest.approx(1e-6 * bound, rel=1e-10)


# ---------------------------------------------------- residual bound (58)-(59)
@pytest.mark.parametrize("bound", [0.3, 1.0, 2.5])
def test_residual_bound_with_equality_at_the_bound(bound):
    v = np.linspace(-6 * bound, 6 * bound, 120001)  # contains +-bound exactly
    g = saturation.residual(v, bound)
    np.testing.assert_allclose(g, np.clip(v, -bound, bound) - bound * np.tanh(v / bound), rtol=0, atol=1e-15)
    g_bar = bound * (1.0 - TANH_1)
    assert saturation.residual_bound(bound) == pytest.approx(g_bar, rel=1e-15)
    assert np.max(np.abs(g)) <= g_bar * (1 + 1e-12)
    # equality exactly at |v| = u_b, and that is where the maximum sits
    for sign in (1.0, -1.0):
        assert abs(saturation.residual(sign * bound, bound)) == pytest.approx(g_bar, rel=1e-13)
    peak = np.abs(v[np.argmax(np.abs(g))])
    assert peak == pytest.approx(bound, rel=1e-3)
    # strictly below the bound away from |v| = u_b
    away = np.abs(np.abs(v) - bound) > 0.01 * bound
    assert np.all(np.abs(g[away]) < g_bar)


def test_residual_vector_norm_bound():
    """Per channel |g_i| <= g_bar, hence ||g|| <= sqrt(m) g_bar (not g_bar, as (59) prints)."""
    ub = 0.3
    v = np.full(3, ub)
    g = saturation.residual(v, ub)
    assert np.linalg.norm(g) == pytest.approx(np.sqrt(3) * saturation.residual_bound(ub), rel=1e-13)
    assert np.linalg.norm(g) > saturation.residual_bound(ub)


# ----------------------------------------------------------- gamma rate (61)
B_NONSYM = np.array([[2.0, 0.5, -0.1], [-0.3, 1.5, 0.2], [0.0, 0.7, 1.0]])


@pytest.mark.parametrize(
    "gamma, v, bound",
    [
        ([0.0, 0.0, 0.0], [0.1, -0.2, 0.05], 0.3),
        ([0.1, -0.4, 0.2], [1.0, -2.0, 0.3], 0.3),
        ([1.0, 2.0, 3.0], [-5.0, 0.0, 5.0], 1.0),
    ],
)
def test_gamma_rate_formula(gamma, v, bound):
    gamma, v = np.array(gamma), np.array(v)
    h_minus_v = bound * np.tanh(v / bound) - v
    expected = -gamma + np.array([sum(B_NONSYM[i, j] * h_minus_v[j] for j in range(3)) for i in range(3)])
    got = saturation.gamma_rate(gamma, v, bound, B_NONSYM)
    np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-15)
    # b, not b^T: with a nonsymmetric b the two differ
    wrong = -gamma + B_NONSYM.T @ h_minus_v
    if np.any(np.abs(h_minus_v) > 1e-3):
        assert np.max(np.abs(got - wrong)) > 1e-4


def test_gamma_rate_batched():
    rng = np.random.default_rng(61)
    gamma = rng.normal(size=(10, 3))
    v = rng.normal(scale=1.0, size=(10, 3))
    got = saturation.gamma_rate(gamma, v, 0.3, B_NONSYM)
    for k in range(10):
        expected = -gamma[k] + B_NONSYM @ (0.3 * np.tanh(v[k] / 0.3) - v[k])
        np.testing.assert_allclose(got[k], expected, rtol=1e-13, atol=1e-15)


# ------------------------------------------- one clip, two evaluations (floats and arrays)
EDGES = [0.0, -0.0, 0.3, -0.3, 0.2999999999999999, 1e300, -1e300, np.inf, -np.inf, np.nan, 5e-324]


def test_the_float_clip_is_the_array_clip_bit_for_bit():
    """attitude_law.clip with the builtin min and max (what the compiled kernels
    evaluate) and saturation.saturate (numpy's ufuncs, the reference) give the
    same bits, signed zeros, infinities and NaN included."""
    rng = np.random.default_rng(56)
    v = np.concatenate([EDGES, rng.normal(scale=0.5, size=200)])
    bound = 0.3
    floats = np.array([attitude_law.clip(float(a), bound, min, max) for a in v])
    arrays = saturation.saturate(v, bound)
    assert floats.tobytes() == arrays.tobytes()
    assert arrays.tobytes() == np.clip(v, -bound, bound).tobytes()  # and what np.clip gives


def test_the_float_and_array_smooth_and_compensator_agree():
    """h(v) and gamma' on floats are saturation.smooth / gamma_rate on arrays:
    bit for bit with the same tanh, within an ulp of tanh with math's (the
    compiled step's choice)."""
    import math

    rng = np.random.default_rng(57)
    v, gamma = rng.normal(scale=0.5, size=50), rng.normal(size=50)
    same = np.array([attitude_law.smooth(float(a), 0.3, np.tanh) for a in v])
    assert same.tobytes() == saturation.smooth(v, 0.3).tobytes()
    floats = np.array([attitude_law.smooth(float(a), 0.3, math.tanh) for a in v])
    np.testing.assert_allclose(floats, saturation.smooth(v, 0.3), rtol=4.5e-16, atol=0)
    b = np.array([[2.0]])
    rate = [attitude_law.compensator_rate(float(g), 2.0, 0.3, float(a), np.tanh) for g, a in zip(gamma, v)]
    np.testing.assert_array_equal(rate, saturation.gamma_rate(gamma[:, None], v[:, None], 0.3, b)[:, 0])
