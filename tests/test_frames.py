"""Tests of sitl.frames: quaternions, DCMs, 3-2-1 Euler angles and their rates."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sitl.frames import (
    SINGULARITY_TOLERANCE_RAD,
    body_rates_to_euler_rates,
    dcm_to_quat,
    euler_rates_to_body_rates,
    euler_to_quat,
    euler_to_quat_rows,
    quat_multiply,
    quat_to_dcm,
    quat_to_euler,
    unwrap_angle,
    wrap_pi,
    wrap_pi_float,
)

PI = math.pi

# Grid over the whole (-pi, pi] x [-pi/2, pi/2] x (-pi, pi] box, pitch kept
# 0.05 rad off gimbal lock, including the +pi edge of roll and yaw.
ROLLS = np.linspace(-PI, PI, 9)[1:]
PITCHES = np.linspace(-PI / 2 + 0.05, PI / 2 - 0.05, 7)
YAWS = np.linspace(-PI, PI, 9)[1:]
GRID = list(itertools.product(ROLLS, PITCHES, YAWS))


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def conj(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_exp(v):
    """exp of the pure quaternion [0, v / 2]: the rotation by |v| about v."""
    a = np.linalg.norm(v)
    if a == 0.0:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate(([math.cos(a / 2)], math.sin(a / 2) * np.asarray(v) / a))


# ---------------------------------------------------------------- products and DCM


@pytest.mark.parametrize(
    "a, b, expected",
    [
        ([1, 0, 0, 0], [0.3, -0.1, 0.5, 0.2], [0.3, -0.1, 0.5, 0.2]),  # identity on the left
        ([0.3, -0.1, 0.5, 0.2], [1, 0, 0, 0], [0.3, -0.1, 0.5, 0.2]),  # and on the right
        ([0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]),  # i j = k
        ([0, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, -1]),  # j i = -k
        ([0, 0, 1, 0], [0, 0, 0, 1], [0, 1, 0, 0]),  # j k = i
        ([0, 0, 0, 1], [0, 0, 0, 1], [-1, 0, 0, 0]),  # k k = -1
        ([1, 2, 3, 4], [5, 6, 7, 8], [-60, 12, 30, 24]),  # by hand
    ],
)
def test_quat_multiply_table(a, b, expected):
    np.testing.assert_allclose(quat_multiply(np.array(a, float), b), expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize("roll, pitch, yaw", GRID[::5])
def test_dcm_of_euler_is_rz_ry_rx(roll, pitch, yaw):
    expected = rz(yaw) @ ry(pitch) @ rx(roll)
    np.testing.assert_allclose(quat_to_dcm(euler_to_quat(roll, pitch, yaw)), expected, rtol=0, atol=1e-15)


def test_dcm_rotates_like_the_quaternion_sandwich():
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        v = rng.normal(size=3)
        rotated = quat_multiply(quat_multiply(q, np.concatenate(([0.0], v))), conj(q))
        np.testing.assert_allclose(quat_to_dcm(q) @ v, rotated[1:], rtol=0, atol=1e-14)
        r = quat_to_dcm(q)
        np.testing.assert_allclose(r @ r.T, np.eye(3), rtol=0, atol=1e-15)
        # Scale invariance: a non-unit q describes the same rotation.
        np.testing.assert_allclose(quat_to_dcm(3.0 * q), r, rtol=0, atol=1e-15)


def test_body_axes_in_ned_for_known_attitudes():
    # Yaw 90 deg: nose (body x) points east. Pitch up 90 deg: nose points up (-z NED).
    np.testing.assert_allclose(quat_to_dcm(euler_to_quat(0, 0, PI / 2))[:, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(quat_to_dcm(euler_to_quat(0, PI / 2, 0))[:, 0], [0, 0, -1], atol=1e-15)
    # Roll right 90 deg: the right wing (body y) points down (+z NED).
    np.testing.assert_allclose(quat_to_dcm(euler_to_quat(PI / 2, 0, 0))[:, 1], [0, 0, 1], atol=1e-15)


@pytest.mark.parametrize("bad", [[1, 0, 0], [1, 0, 0, 0, 0]])
def test_quaternion_length_is_checked(bad):
    for fn in (quat_to_euler, quat_to_dcm):
        with pytest.raises(ValueError, match="4 entries"):
            fn(bad)
    with pytest.raises(ValueError, match="4 entries"):
        quat_multiply(bad, [1, 0, 0, 0])


@pytest.mark.parametrize("bad", [[0, 0, 0, 0], [math.nan, 0, 0, 1]])
def test_dcm_rejects_degenerate_quaternion(bad):
    with pytest.raises(ValueError, match="non-zero"):
        quat_to_dcm(bad)


# ---------------------------------------------------------------- Euler angles


@pytest.mark.parametrize("roll, pitch, yaw", GRID)
def test_euler_quat_round_trip(roll, pitch, yaw):
    q = euler_to_quat(roll, pitch, yaw)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-15
    got = quat_to_euler(q)
    # roll and yaw are compared mod 2 pi: the grid holds +pi, which is its own image.
    assert abs(wrap_pi(got[0] - roll)) < 1e-13
    assert abs(got[1] - pitch) < 1e-13
    assert abs(wrap_pi(got[2] - yaw)) < 1e-13
    # quat -> euler -> quat gives q or -q (the same rotation).
    back = euler_to_quat(*got)
    assert min(np.max(np.abs(back - q)), np.max(np.abs(back + q))) < 1e-14


@pytest.mark.parametrize(
    "q, expected",
    [
        ([1, 0, 0, 0], (0.0, 0.0, 0.0)),
        ([0, 0, 0, 1], (0.0, 0.0, PI)),  # yaw 180 deg, reported as +pi
        ([0, 0, 0, -1], (0.0, 0.0, PI)),
        ([-0.0, 1.0, -0.0, 0.0], (PI, 0.0, 0.0)),  # atan2(-0.0, -1) = -pi, mapped to +pi
        ([math.cos(0.2), 0, 0, math.sin(0.2)], (0.0, 0.0, 0.4)),
        ([math.cos(0.2), 0, 0, -math.sin(0.2)], (0.0, 0.0, -0.4)),
        ([2.0, 0, 0, 0], (0.0, 0.0, 0.0)),  # not unit
    ],
)
def test_quat_to_euler_table(q, expected):
    got = quat_to_euler(np.array(q, float))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)
    assert -PI < got[0] <= PI and -PI < got[2] <= PI


def test_quat_to_euler_is_scale_invariant_and_accurate_near_gimbal_lock():
    q = euler_to_quat(0.3, -0.7, 2.0)
    np.testing.assert_allclose(quat_to_euler(5.0 * q), quat_to_euler(q), rtol=0, atol=1e-15)
    # asin would lose ~8 digits here; the atan2 form keeps the pitch to ~1e-15.
    pitch = PI / 2 - 1e-7
    assert abs(quat_to_euler(euler_to_quat(0.0, pitch, 0.0))[1] - pitch) < 1e-14


# ---------------------------------------------------------------- Euler rates


RATE_CASES = [
    ((0.0, 0.0, 0.0), (0.1, -0.2, 0.3)),
    ((0.5, -0.4, 1.0), (1.0, 2.0, -3.0)),
    ((-2.5, 1.2, -3.0), (-0.7, 0.4, 0.9)),
    ((PI, PI / 2 - 1e-3, 0.0), (0.2, 0.3, 0.4)),
]


@pytest.mark.parametrize("euler, omega", RATE_CASES)
def test_body_euler_rates_round_trip(euler, omega):
    rates = body_rates_to_euler_rates(euler, omega)
    # Closeness to gimbal lock amplifies by ~1/cos(pitch) = 1e3 in the last case.
    np.testing.assert_allclose(euler_rates_to_body_rates(euler, rates), omega, rtol=0, atol=1e-12)
    # And the other way round: Euler rates -> body rates -> Euler rates.
    back = body_rates_to_euler_rates(euler, euler_rates_to_body_rates(euler, omega))
    np.testing.assert_allclose(back, omega, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "euler, omega, expected",
    [
        ((0.0, 0.0, 0.0), (0.1, 0.2, 0.3), (0.1, 0.2, 0.3)),  # level: the same
        # Rolled 90 deg: body y is world down, so a body-y rate is a yaw rate.
        ((PI / 2, 0.0, 0.0), (0.0, 0.5, 0.0), (0.0, 0.0, 0.5)),
        # Pitched 60 deg: a body-z rate yaws at r / cos(theta) and rolls at r tan(theta).
        ((0.0, PI / 3, 0.0), (0.0, 0.0, 1.0), (math.tan(PI / 3), 0.0, 2.0)),
    ],
)
def test_body_rates_to_euler_rates_by_hand(euler, omega, expected):
    np.testing.assert_allclose(body_rates_to_euler_rates(euler, omega), expected, rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize(
    "q0, omega",
    [
        (euler_to_quat(0.3, -0.5, 1.0), np.array([0.4, -0.6, 0.9])),
        (euler_to_quat(-2.0, 1.1, 3.1), np.array([-1.5, 0.2, 0.7])),  # yaw near the +-pi cut
        (euler_to_quat(0.0, 0.0, 0.0), np.array([0.0, 0.0, 2.0])),
    ],
)
def test_body_rates_match_finite_difference_of_euler(q0, omega):
    # Constant body rates: q(t) = q0 (x) exp([0, omega t / 2]). Central
    # difference, error ~ h^2 |euler'''| / 6 ~ 1e-10; the unwrap keeps the
    # +-pi cut out of the difference.
    h = 1e-5
    e0 = quat_to_euler(q0)
    e_plus = quat_to_euler(quat_multiply(q0, quat_exp(omega * h)))
    e_minus = quat_to_euler(quat_multiply(q0, quat_exp(-omega * h)))
    fd = [(unwrap_angle(a0, ap) - unwrap_angle(a0, am)) / (2 * h) for a0, ap, am in zip(e0, e_plus, e_minus)]
    np.testing.assert_allclose(body_rates_to_euler_rates(e0, omega), fd, rtol=0, atol=1e-8)
    np.testing.assert_allclose(euler_rates_to_body_rates(e0, fd), omega, rtol=0, atol=1e-8)


@pytest.mark.parametrize(
    "pitch",
    [PI / 2, -PI / 2, PI / 2 - 0.5e-6, PI / 2 + 0.9e-6, -PI / 2 + 0.5e-6, 3 * PI / 2],
)
def test_euler_rates_singularity_raises(pitch):
    with pytest.raises(ValueError, match="singular"):
        body_rates_to_euler_rates((0.1, pitch, 0.2), (0.1, 0.2, 0.3))


@pytest.mark.parametrize("pitch", [PI / 2 - 2 * SINGULARITY_TOLERANCE_RAD, -PI / 2 + 1e-3])
def test_euler_rates_just_outside_the_singularity_are_finite(pitch):
    assert all(map(math.isfinite, body_rates_to_euler_rates((0.1, pitch, 0.2), (0.1, 0.2, 0.3))))
    # The inverse direction is defined everywhere, including gimbal lock.
    np.testing.assert_allclose(euler_rates_to_body_rates((0.0, PI / 2, 0.0), (1.0, 0.0, 1.0)), [0, 0, 0], atol=1e-15)


# ---------------------------------------------------------------- wrapping


@pytest.mark.parametrize(
    "a, expected",
    [
        (0.0, 0.0),
        (1.0, 1.0),
        (-1.0, -1.0),
        (PI, PI),
        (-PI, PI),
        (3 * PI, PI),
        (-3 * PI, PI),
        (2 * PI, 0.0),
        (-2 * PI, 0.0),
        (1.5 * PI, -0.5 * PI),
        (-1.5 * PI, 0.5 * PI),
        (100.0, 100.0 - 32 * PI),
        (1e-300, 1e-300),
    ],
)
def test_wrap_pi_table(a, expected):
    got = wrap_pi(a)
    assert isinstance(got, float)
    assert got == pytest.approx(expected, abs=1e-13)
    assert -PI < got <= PI


def _wrap_by_remainder(a: float) -> float:
    r = math.remainder(a, 2 * PI)  # exact, ties to the even quotient
    return r + 2 * PI if r <= -PI else r


def test_wrap_pi_float_is_the_ieee_remainder_bit_for_bit():
    """The scalar wrap is built from fmod (which compiled code has) and must be
    math.remainder's exact result, halfway cases (odd multiples of pi) included."""
    rng = np.random.default_rng(0)
    values = [*rng.uniform(-50.0, 50.0, 20000), *rng.normal(0.0, 1e6, 2000), *rng.normal(0.0, 1e-300, 100)]
    values += [k * PI for k in range(-300, 301)] + [q * 2 * PI + PI for q in range(-300, 300)]
    values += [math.nextafter(k * PI, d) for k in range(-60, 61) for d in (-math.inf, math.inf)]
    values += [0.0, -0.0, 5e-324, -5e-324, 1e308, -1e308]
    halfway = [v for v in values if abs(math.fmod(v, 2 * PI)) == PI]
    assert len(halfway) >= 8  # the tie-breaking branch is exercised (exact odd multiples of pi are few), both parities
    assert {round(v / (2 * PI) - 0.5) % 2 for v in halfway} == {0, 1}
    for v in values:
        assert wrap_pi_float(float(v)).hex() == _wrap_by_remainder(float(v)).hex(), v
    with pytest.raises(ValueError):
        wrap_pi_float(math.inf)
    assert math.isnan(wrap_pi_float(math.nan))


def test_wrap_pi_arrays_agree_with_scalars():
    a = np.array([-7.0, -PI, -1.0, 0.0, PI, 4.0, 3 * PI, 50.0])
    got = wrap_pi(a)
    assert got.shape == a.shape
    np.testing.assert_allclose(got, [wrap_pi(float(v)) for v in a], rtol=0, atol=1e-13)
    assert np.all((got > -PI) & (got <= PI))


@pytest.mark.parametrize("rate", [0.7, -0.7, 3.0])
def test_unwrap_angle_recovers_a_yaw_ramp_over_several_turns(rate):
    # psi(t) = -1 + rate t over 20 s: 2.2 to 9.5 turns, crossing +-pi each turn.
    t = np.arange(0.0, 20.0, 0.01)
    truth = -1.0 + rate * t
    wrapped = [wrap_pi(v) for v in truth]
    assert sum(abs(b - a) > PI for a, b in zip(wrapped, wrapped[1:])) >= 2  # the cut is crossed
    out = [wrapped[0]]
    for w in wrapped[1:]:
        out.append(unwrap_angle(out[-1], w))
    np.testing.assert_allclose(out, truth, rtol=0, atol=1e-11)


@pytest.mark.parametrize(
    "previous, wrapped, expected",
    [
        (3.0, -3.0, 2 * PI - 3.0),  # across +pi
        (-3.0, 3.0, 3.0 - 2 * PI),  # across -pi
        (10 * PI + 0.1, 0.2, 10 * PI + 0.2),
        (0.0, 0.5, 0.5),
    ],
)
def test_unwrap_angle_table(previous, wrapped, expected):
    assert unwrap_angle(previous, wrapped) == pytest.approx(expected, abs=1e-12)


def test_unwrap_angle_rejects_non_finite():
    with pytest.raises(ValueError, match="finite"):
        unwrap_angle(math.nan, 0.0)


# -- dcm_to_quat: the inverse of quat_to_dcm -------------------------------------------------
@pytest.mark.parametrize("roll,pitch,yaw", GRID[::5])
def test_dcm_to_quat_inverts_quat_to_dcm(roll, pitch, yaw):
    q = euler_to_quat(roll, pitch, yaw)
    q = q if q[0] >= 0.0 else -q  # the same rotation, with the sign dcm_to_quat picks
    got = dcm_to_quat(quat_to_dcm(q))
    np.testing.assert_allclose(got, q, atol=1e-15, rtol=0)
    assert got[0] >= 0.0


@pytest.mark.parametrize("axis", range(4))
def test_dcm_to_quat_takes_every_branch_of_shepperds_method(axis):
    """Half-turns about x, y, z (trace -1: w = 0) and the identity: each a different
    largest component, so each branch runs, and a nested-tuple matrix is accepted."""
    q = np.zeros(4)
    q[axis] = 1.0
    r = tuple(tuple(row) for row in quat_to_dcm(q).tolist())
    np.testing.assert_allclose(dcm_to_quat(r), q, atol=1e-15, rtol=0)


def test_the_rows_form_of_euler_to_quat_gives_the_same_bits():
    rng = np.random.default_rng(7)
    angles = np.concatenate([rng.uniform(-4, 4, (200, 3)), [[0.0, 0.0, 0.0], [-0.0, np.pi, -np.pi]]])
    rows = euler_to_quat_rows(angles)
    one_by_one = np.array([euler_to_quat(*a) for a in angles])
    assert rows.shape == (len(angles), 4)
    assert rows.tobytes() == one_by_one.tobytes()


def test_the_quadrotors_two_rotation_formulas_are_the_dcm_column_and_the_product():
    """quat_body_z is quat_to_dcm's third column for a unit q, and quat_rate
    is 1/2 q (x) [0, omega]: the quadrotor's hot path calls these two forms."""
    from sitl.frames import quat_body_z, quat_multiply, quat_rate, quat_to_dcm

    rng = np.random.default_rng(5)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w = rng.normal(size=3) * 3.0
        np.testing.assert_allclose(quat_body_z(*q), quat_to_dcm(q)[:, 2], rtol=0, atol=1e-15)
        np.testing.assert_allclose(quat_rate(*q, *w), 0.5 * quat_multiply(q, [0.0, *w]), rtol=0, atol=1e-15)


def test_course_over_ground_is_from_north_toward_east_and_nan_when_still():
    from sitl.frames import course_over_ground

    assert course_over_ground(1.0, 0.0) == 0.0 and course_over_ground(0.0, 2.0) == pytest.approx(math.pi / 2)
    assert course_over_ground(-1.0, 0.0) == pytest.approx(math.pi) and course_over_ground(0.0, -3.0) < 0.0
    assert math.isnan(course_over_ground(0.0, 0.0))
