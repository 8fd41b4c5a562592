"""Tests of the 6-DOF quadrotor (sitl.dynamics.quadrotor), its torque disturbances
(sitl.wind) and the sensor models (sitl.sensors)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sitl.disturbances import Sinusoids
from sitl.dynamics import quadrotor as quad
from sitl.dynamics.quadrotor import (
    ENTRY_NAME,
    MOTORS,
    QuadrotorModel,
    QuadrotorParams,
    QuadrotorPlant,
    allocation_matrix,
    derivative,
    hover_command,
    hover_motor_speed,
    initial_state,
    motor_thrusts,
    normalise_state,
    thrust_to_command,
)
from sitl.frames import euler_to_quat, quat_to_dcm
from sitl.integrators import rk4_step
from sitl.sensors import RateNoise, TransportDelay
from sitl.wind import WIND, ConstantTorque, GustTorque, SinusoidTorque, TurbulenceTorque

DT = 1e-3
P = QuadrotorParams()
D = P.arm_length_m / math.sqrt(2.0)
ZERO4 = np.zeros(4)


def run(plant, x, c, t_end, dt=DT, t0=0.0, every=None):
    """RK4 + normalise at step dt for t_end s; the final state, or all states if ``every``."""
    n = int(round(t_end / dt))
    c = np.asarray(c, dtype=float)
    states = [x]
    for k in range(n):
        x = plant.normalise(rk4_step(plant.derivative, t0 + k * dt, x, c, dt))
        if every:
            states.append(x)
    return np.array(states) if every else x


def airborne(p=P, euler=(0.0, 0.0, 0.0), z=-10.0):
    return initial_state(p, (0.0, 0.0, z), euler, on_ground=False)


# ---------------------------------------------------------------- parameters


def test_defaults_are_the_documented_vehicle():
    assert P.mass_kg == 1.5 and P.inertia_kg_m2 == (0.029125, 0.029125, 0.055225)
    assert (P.arm_length_m, P.thrust_coefficient, P.moment_ratio_m) == (0.25, 5.84e-6, 0.016)
    assert P.moment_coefficient == pytest.approx(0.016 * 5.84e-6, rel=1e-15)
    # ~1.9 thrust-to-weight, hover at ~72 % command.
    ratio = P.max_total_thrust_n / (P.mass_kg * P.gravity_m_s2)
    assert ratio > 1.8 and ratio < 2.0
    assert hover_command(P) == pytest.approx(math.sqrt(1.5 * 9.80665 / (4 * 5.84e-6)) / 1100.0, rel=1e-15)


@pytest.mark.parametrize(
    "field, value",
    [
        ("mass_kg", 0.0),
        ("mass_kg", -1.0),
        ("mass_kg", math.nan),
        ("mass_kg", True),
        ("inertia_kg_m2", (0.01, 0.0, 0.02)),
        ("inertia_kg_m2", (0.01, 0.02)),
        ("inertia_kg_m2", 0.01),
        ("arm_length_m", 0.0),
        ("thrust_coefficient", -1e-6),
        ("moment_ratio_m", -0.01),
        ("max_motor_speed_rad_s", 0.0),
        ("motor_time_constant_s", 0.0),
        ("linear_drag_n_s_m", -0.1),
        ("gravity_m_s2", -9.8),
        ("gravity_m_s2", math.inf),
        ("ground_contact", 1),
        ("ground_damping_s", 0.0),
    ],
)
def test_params_reject_bad_fields(field, value):
    with pytest.raises(ValueError, match=field):
        QuadrotorParams(**{field: value})


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mass_kg": 2.5},  # 28.3 N max < 1.2 x 24.5 N
        {"max_motor_speed_rad_s": 800.0},  # 15.0 N max < 1.2 x 14.7 N
        {"thrust_coefficient": 3e-6},
    ],
)
def test_params_reject_a_vehicle_that_cannot_hover(kwargs):
    with pytest.raises(ValueError, match="cannot hover"):
        QuadrotorParams(**kwargs)


def test_params_accept_the_hover_margin_boundary_from_above():
    w = math.sqrt(1.2 * 1.5 * 9.80665 / (4 * 5.84e-6)) * 1.001
    assert QuadrotorParams(max_motor_speed_rad_s=w).max_total_thrust_n > 1.2 * 1.5 * 9.80665


# ---------------------------------------------------------------- allocation


@pytest.mark.parametrize("thrust", [0.0, 1.0, 3.7])
def test_equal_thrusts_give_pure_thrust(thrust):
    np.testing.assert_allclose(allocation_matrix(P) @ np.full(4, thrust), [4 * thrust, 0, 0, 0], rtol=0, atol=1e-15)


def test_allocation_matrix_by_hand_and_invertible():
    k = P.moment_ratio_m
    expected = [[1, 1, 1, 1], [-D, D, D, -D], [D, -D, D, -D], [k, k, -k, -k]]
    a = allocation_matrix(P)
    np.testing.assert_allclose(a, expected, rtol=1e-15)
    assert np.linalg.matrix_rank(a) == 4


def test_allocation_matches_the_derivative():
    # At omega = 0 the body-rate derivative is exactly J^-1 [tau_x, tau_y, tau_z].
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = airborne()
        x[MOTORS] = rng.uniform(300.0, 1100.0, size=4)
        wrench = allocation_matrix(P) @ motor_thrusts(x, P)
        omega_dot = derivative(0.0, x, np.full(4, 0.5), P)[10:13]
        np.testing.assert_allclose(omega_dot * P.inertia_kg_m2, wrench[1:], rtol=1e-13, atol=1e-13)


def test_thrust_to_command_inverts_the_static_motor_map():
    c = np.array([0.0, 0.25, 0.72, 1.0])
    thrusts = P.max_motor_thrust_n * c**2
    np.testing.assert_allclose(thrust_to_command(thrusts, P), c, rtol=1e-15)
    np.testing.assert_array_equal(thrust_to_command([-1.0, 0.0, 1e3, P.max_motor_thrust_n], P), [0, 0, 1, 1])


# ---------------------------------------------------------------- torque signs

# Motors 1 FR CCW, 2 RL CCW, 3 FL CW, 4 RR CW. (pattern, axis, sign): more speed
# on the pattern's motors accelerates body rate `axis` with `sign`, and no other.
SIGN_CASES = [
    pytest.param((0, 1, 1, 0), 0, +1, id="left-rolls-right-wing-down"),
    pytest.param((1, 0, 0, 1), 0, -1, id="right-rolls-left"),
    pytest.param((1, 0, 1, 0), 1, +1, id="front-pitches-nose-up"),
    pytest.param((0, 1, 0, 1), 1, -1, id="rear-pitches-nose-down"),
    pytest.param((1, 1, 0, 0), 2, +1, id="ccw-yaws-clockwise-from-above"),
    pytest.param((0, 0, 1, 1), 2, -1, id="cw-yaws-counter-clockwise"),
]


@pytest.mark.parametrize("pattern, axis, sign", SIGN_CASES)
def test_torque_sign_from_motor_speeds(pattern, axis, sign):
    x = airborne()
    x[MOTORS] += 50.0 * np.array(pattern)
    omega_dot = derivative(0.0, x, np.full(4, hover_command(P)), P)[10:13]
    assert sign * omega_dot[axis] > 0.1  # rad/s^2, clearly non-zero (yaw, the weakest, ~0.28)
    others = [i for i in range(3) if i != axis]
    np.testing.assert_allclose(omega_dot[others], 0.0, atol=1e-12)


@pytest.mark.parametrize("pattern, axis, sign", SIGN_CASES)
def test_torque_sign_from_commands_through_the_motor_lag(pattern, axis, sign):
    plant = QuadrotorPlant(P)
    c = hover_command(P) + 0.02 * np.array(pattern)
    x = run(plant, airborne(), c, 0.1)
    euler = plant.euler(x)
    assert sign * plant.body_rates(x)[axis] > 5e-3  # rad/s (yaw, the weakest, ~0.0096)
    assert sign * euler[axis] > 2e-4
    others = [i for i in range(3) if i != axis]
    np.testing.assert_allclose(np.array(euler)[others], 0.0, atol=1e-12)


@pytest.mark.parametrize(
    "euler, direction",
    [
        ((0.1, 0.0, 0.0), (0, +1, 0)),  # rolled right: thrust tilts east
        ((0.0, 0.1, 0.0), (-1, 0, 0)),  # nose up: thrust tilts back (south)
        ((0.0, 0.1, math.pi / 2), (0, -1, 0)),  # nose east and up: thrust tilts west
        ((0.0, -0.1, math.pi), (-1, 0, 0)),  # nose south and down: thrust tilts south
    ],
)
def test_tilted_thrust_accelerates_the_right_way(euler, direction):
    x = airborne(euler=euler)
    a = derivative(0.0, x, np.full(4, hover_command(P)), P)[3:6]
    horizontal = a[:2] / np.linalg.norm(a[:2])
    np.testing.assert_allclose(horizontal, direction[:2], atol=1e-12)
    # The vertical balance is lost by (1 - cos 0.1) of the weight: sinking.
    assert a[2] == pytest.approx(P.gravity_m_s2 * (1 - math.cos(0.1)), rel=1e-9)


def test_more_thrust_climbs():
    x = airborne()
    x[MOTORS] *= 1.1
    assert derivative(0.0, x, ZERO4, P)[5] == pytest.approx(-P.gravity_m_s2 * 0.21, rel=1e-12)


# ---------------------------------------------------------------- flight


@pytest.mark.parametrize(
    "params",
    [P, QuadrotorParams(mass_kg=1.0, linear_drag_n_s_m=0.0), QuadrotorParams(mass_kg=2.0, arm_length_m=0.3)],
    ids=["default", "light-no-drag", "heavy"],
)
def test_hover_holds_altitude(params):
    plant = QuadrotorPlant(params)
    xs = run(plant, airborne(params), np.full(4, hover_command(params)), 2.0, every=True)
    assert np.max(np.abs(xs[:, 2] + 10.0)) < 1e-3
    assert np.max(np.abs(xs[:, :2])) < 1e-9
    # ... and does not hover at 1 % less command (the test can tell).
    x = run(plant, airborne(params), np.full(4, 0.99 * hover_command(params)), 2.0)
    assert x[2] + 10.0 > 0.1


@pytest.mark.parametrize("z0, g", [(-10.0, 9.80665), (-20.0, 3.7), (-10.0, 0.0)])
def test_free_fall_with_motors_off(z0, g):
    p = QuadrotorParams(linear_drag_n_s_m=0.0, gravity_m_s2=g)
    plant = QuadrotorPlant(p)
    x0 = airborne(p, z=z0)
    x0[MOTORS] = 0.0
    xs = run(plant, x0, ZERO4, 1.0, every=True)
    t = np.arange(xs.shape[0]) * DT
    np.testing.assert_allclose(xs[:, 2], z0 + 0.5 * g * t**2, rtol=0, atol=1e-6)
    np.testing.assert_allclose(xs[:, 5], g * t, rtol=0, atol=1e-9)


def test_free_fall_drag_slows_the_fall():
    plant = QuadrotorPlant(P)
    x0 = airborne()
    x0[MOTORS] = 0.0
    v = run(plant, x0, ZERO4, 1.0)[5]
    # Exact solution of v' = g - (c_d/m) v from rest.
    k = P.linear_drag_n_s_m / P.mass_kg
    assert v == pytest.approx(P.gravity_m_s2 / k * (1 - math.exp(-k)), rel=1e-10)


@pytest.mark.parametrize(
    "position, euler",
    [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((3.0, -4.0, 0.0), (0.0, 0.0, 2.5)), ((0.0, 0.0, 0.0), (0.05, -0.03, 0.0))],
)
def test_at_rest_on_the_ground_stays_exactly_at_rest(position, euler):
    plant = QuadrotorPlant(P)
    x0 = initial_state(P, position, euler, on_ground=True)
    assert np.array_equal(plant.derivative(0.0, x0, ZERO4), np.zeros(17))
    x = run(plant, x0, ZERO4, 1.0)
    assert np.array_equal(x, x0)


def test_below_hover_on_the_ground_stays_put():
    plant = QuadrotorPlant(P, ConstantTorque((0.3, -0.2, 0.1)))  # the gear holds torques too
    x0 = initial_state(P)
    x = run(plant, x0, np.full(4, 0.9 * hover_command(P)), 1.0)
    assert np.array_equal(x[:13], x0[:13])
    assert np.all(x[MOTORS] > 0.85 * hover_motor_speed(P))


def test_lift_off_above_hover():
    plant = QuadrotorPlant(P)
    x = run(plant, initial_state(P), np.full(4, 1.1 * hover_command(P)), 1.0)
    assert x[2] < -0.5 and x[5] < -1.0


@pytest.mark.parametrize(
    "omega0, v0",
    [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((0.5, -0.3, 0.2), (1.0, -0.5, 0.0))],
    ids=["level", "tumbling-and-drifting"],
)
def test_dropped_from_one_metre_ends_at_rest(omega0, v0):
    plant = QuadrotorPlant(P)
    x0 = airborne(z=-1.0)
    x0[MOTORS] = 0.0
    x0[10:13] = omega0
    x0[3:6] = v0
    xs = run(plant, x0, ZERO4, 2.0, every=True)
    # Falls ~freely first (drag 0.1 N s/m changes 1 m by ~1 %), then sits.
    impact = int(np.argmax(xs[:, 2] >= 0.0))
    assert 0.44 < impact * DT < 0.47
    assert np.all(xs[impact:, 2] == 0.0) and np.all(xs[impact:, 5] == 0.0)
    end = xs[-1]
    assert np.max(np.abs(end[3:6])) < 1e-12 and np.max(np.abs(end[10:13])) < 1e-12
    assert np.max(np.abs(plant.derivative(2.0, end, ZERO4))) < 1e-10


def test_normalise_state_clamps_only_what_it_should():
    x = airborne()
    x[6:10] *= 1.5
    x[5] = 2.0
    out = normalise_state(x)
    assert out is not x and np.linalg.norm(out[6:10]) == pytest.approx(1.0, abs=1e-15)
    assert out[5] == 2.0  # in the air: velocity untouched
    x[2], x[5] = 0.01, 2.0
    out = normalise_state(x)
    assert (out[2], out[5]) == (0.0, 0.0)
    x[5] = -2.0
    assert normalise_state(x)[5] == -2.0  # leaving the ground: kept
    assert normalise_state(x, ground_contact=False)[2] == 0.01
    with pytest.raises(ValueError, match="quaternion"):
        normalise_state(np.zeros(17))
    with pytest.raises(ValueError, match="shape"):
        normalise_state(np.zeros(13))


def test_quaternion_stays_unit_while_tumbling():
    # Fast asymmetric tumbling with thrust and torques: without renormalising,
    # RK4's norm drift over 10 s here is ~1e-10, so 1e-12 needs normalise_state.
    p = QuadrotorParams(inertia_kg_m2=(0.02, 0.03, 0.05), ground_contact=False)
    plant = QuadrotorPlant(p, SinusoidTorque((0.2, -0.1, 0.05), (3.0, 5.0, 7.0), (0.0, 1.0, 2.0)))
    x = airborne(p, euler=(0.4, -0.2, 1.0))
    x[10:13] = (20.0, -15.0, 10.0)
    c = np.array([0.3, 0.5, 0.6, 0.2])
    raw = x.copy()
    worst = 0.0
    for k in range(10_000):
        x = plant.normalise(rk4_step(plant.derivative, k * DT, x, c, DT))
        raw = rk4_step(plant.derivative, k * DT, raw, c, DT)
        worst = max(worst, abs(math.sqrt(float(x[6:10] @ x[6:10])) - 1.0))
    assert worst < 1e-12
    assert abs(np.linalg.norm(raw[6:10]) - 1.0) > 1e-11  # the check above has teeth


def test_rotational_energy_and_momentum_are_conserved_torque_free():
    p = QuadrotorParams(inertia_kg_m2=(0.02, 0.03, 0.05), linear_drag_n_s_m=0.0, gravity_m_s2=0.0, ground_contact=False)
    plant = QuadrotorPlant(p)
    j = np.array(p.inertia_kg_m2)
    x = airborne(p, euler=(0.2, 0.1, -0.3))
    x[MOTORS] = 0.0
    x[10:13] = (1.0, 2.0, 3.0)  # not along a principal axis: it tumbles

    def energy(s):
        return 0.5 * float(s[10:13] ** 2 @ j)

    def momentum_ned(s):
        return quat_to_dcm(s[6:10]) @ (j * s[10:13])

    e0, h0 = energy(x), momentum_ned(x)
    xs = run(plant, x, ZERO4, 5.0, every=True)
    assert np.ptp(xs[:, 10]) > 1.0  # really tumbling (omega_x swings)
    assert max(abs(energy(s) - e0) for s in xs) / e0 < 1e-9
    # Energy alone is blind to a sign error in omega x J omega; the world-frame
    # angular momentum is not.
    assert max(np.max(np.abs(momentum_ned(s) - h0)) for s in xs) / np.linalg.norm(h0) < 1e-9
    np.testing.assert_array_equal(xs[-1][:3], x[:3])  # no force, no motion


def test_motor_lag_is_first_order():
    plant = QuadrotorPlant(P)
    x0 = initial_state(P)
    xs = run(plant, x0, [0.2, 0.4, 0.6, 0.3], 0.1, every=True)
    t = np.arange(xs.shape[0])[:, None] * DT
    expected = P.max_motor_speed_rad_s * np.array([0.2, 0.4, 0.6, 0.3]) * (1 - np.exp(-t / P.motor_time_constant_s))
    # RK4 on a lag with h / tau_m = 0.05 errs by ~(h/tau)^4 / 120 ~ 5e-8 of the
    # speed; a 1 % error in tau_m would show as ~2 rad/s.
    np.testing.assert_allclose(xs[:, MOTORS], expected, rtol=0, atol=1e-7 * P.max_motor_speed_rad_s)


@pytest.mark.parametrize("c, equivalent", [((1.5, 1.0, 2.0, 7.0), (1, 1, 1, 1)), ((-0.2, 0.5, -3, 0), (0, 0.5, 0, 0))])
def test_commands_are_clipped(c, equivalent):
    x = airborne()
    np.testing.assert_array_equal(
        derivative(0.0, x, np.array(c, float), P), derivative(0.0, x, np.array(equivalent, float), P)
    )


@pytest.mark.parametrize("c", [(math.nan, 0, 0, 0), (0, 0, math.inf, 0)])
def test_non_finite_commands_are_errors(c):
    with pytest.raises(ValueError, match="finite"):
        derivative(0.0, airborne(), np.array(c), P)


def test_torque_disturbance_adds_to_the_body_torque():
    d = ConstantTorque((0.1, -0.2, 0.05))
    x = airborne()
    x[10:13] = (0.3, -0.2, 0.5)
    c = np.full(4, hover_command(P))
    diff = derivative(1.0, x, c, P, d) - derivative(1.0, x, c, P)
    np.testing.assert_allclose(diff[10:13], np.array([0.1, -0.2, 0.05]) / P.inertia_kg_m2, rtol=1e-12)
    np.testing.assert_array_equal(np.delete(diff, [10, 11, 12]), 0.0)
    plant = QuadrotorPlant(P, d)
    np.testing.assert_array_equal(plant.derivative(1.0, x, c), derivative(1.0, x, c, P, d))
    np.testing.assert_array_equal(plant.true_torque_disturbance(1.0, x), [0.1, -0.2, 0.05])
    np.testing.assert_array_equal(QuadrotorPlant(P).true_torque_disturbance(1.0, x), [0, 0, 0])


def test_plant_rejects_a_disturbance_of_the_wrong_width():
    with pytest.raises(ValueError, match="shape"):
        QuadrotorPlant(P, lambda t, x: np.zeros(2))
    with pytest.raises(TypeError):
        QuadrotorPlant("iris")


def test_plant_accessors():
    plant = QuadrotorPlant(P)
    x = initial_state(P, (1.0, 2.0, -3.0), (0.1, -0.2, 0.3), on_ground=False)
    x[3:6] = (4.0, 5.0, 6.0)
    x[10:13] = (7.0, 8.0, 9.0)
    assert plant.state_size == 17 and plant.input_size == 4
    np.testing.assert_allclose(plant.euler(x), (0.1, -0.2, 0.3), atol=1e-15)
    np.testing.assert_array_equal(plant.position_ned(x), [1, 2, -3])
    np.testing.assert_array_equal(plant.velocity_ned(x), [4, 5, 6])
    np.testing.assert_array_equal(plant.body_rates(x), [7, 8, 9])
    np.testing.assert_array_equal(plant.quaternion(x), euler_to_quat(0.1, -0.2, 0.3))
    np.testing.assert_array_equal(plant.motor_speeds(x), np.full(4, hover_motor_speed(P)))
    plant.body_rates(x)[0] = 99.0
    assert x[10] == 7.0  # accessors return copies


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"position": (0, 0, -1), "on_ground": True}, "position z"),
        ({"position": (0, 0, 0), "on_ground": False}, "position z"),
        ({"position": (0, 0)}, "position"),
        ({"euler": (0, math.nan, 0)}, "euler"),
    ],
)
def test_initial_state_validation(kwargs, word):
    with pytest.raises(ValueError, match=word):
        initial_state(P, **kwargs)


def test_model_accessors_and_entry_name():
    model = QuadrotorModel(P)
    np.testing.assert_array_equal(model.inertia(), np.diag(P.inertia_kg_m2))
    np.testing.assert_array_equal(model.allocation_matrix(), allocation_matrix(P))
    assert model.inertia() is model.inertia()
    with pytest.raises(ValueError):
        model.allocation_matrix()[0, 0] = 2.0
    assert ENTRY_NAME == "quadrotor" and quad.STATE_SIZE == 17


def test_params_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.mass_kg = 2.0  # type: ignore[misc]


# ---------------------------------------------------------------- wind


def test_wind_registry():
    assert WIND == {
        "constant": ConstantTorque,
        "sinusoid": SinusoidTorque,
        "gust": GustTorque,
        "turbulence": TurbulenceTorque,
    }


GUST = GustTorque(start_s=2.0, duration_s=1.0, peak_nm=(0.4, -0.2, 0.1))


@pytest.mark.parametrize(
    "t, fraction",
    [(0.0, 0.0), (1.999, 0.0), (2.0, 0.0), (2.25, 0.5), (2.5, 1.0), (2.75, 0.5), (3.0, 0.0), (3.001, 0.0), (50.0, 0.0)],
)
def test_gust_shape(t, fraction):
    np.testing.assert_allclose(GUST(t, None), fraction * np.array([0.4, -0.2, 0.1]), rtol=0, atol=1e-15)


def test_gust_peaks_at_mid_window_and_has_no_sinusoid_form():
    t = np.linspace(1.5, 3.5, 2001)
    roll = np.array([GUST(s, None)[0] for s in t])
    assert t[np.argmax(roll)] == pytest.approx(2.5, abs=1e-9)
    assert roll.max() == pytest.approx(0.4, rel=1e-12)
    assert not hasattr(GUST, "as_sinusoids")


TURB = TurbulenceTorque(rms_nm=(0.05, 0.04, 0.02), corner_frequency_rad_s=5.0, seed=11)


def test_turbulence_is_reproducible_and_seed_dependent():
    t = np.arange(0.0, 5.0, 0.01)
    a = np.array([TURB(s, None) for s in t])
    b = np.array([TurbulenceTorque(rms_nm=(0.05, 0.04, 0.02), corner_frequency_rad_s=5.0, seed=11)(s, None) for s in t])
    c = np.array([TurbulenceTorque(rms_nm=(0.05, 0.04, 0.02), corner_frequency_rad_s=5.0, seed=12)(s, None) for s in t])
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 0.02
    # Drawing from numpy's global RNG in between changes nothing.
    np.random.seed(0)
    np.random.random(100)
    np.testing.assert_array_equal(TurbulenceTorque((0.05, 0.04, 0.02), 5.0, 11)(1.23, None), TURB(1.23, None))


def test_turbulence_rms_and_spectrum():
    a, w, _ = TURB.as_sinusoids()[1:]
    np.testing.assert_allclose(np.sqrt(0.5 * np.sum(a**2, axis=1)), [0.05, 0.04, 0.02], rtol=1e-12)
    # Long-run RMS of the signal itself (64 tones over 200 s: within a few %).
    t = np.arange(0.0, 200.0, 0.02)
    sig = np.array([TURB(s, None) for s in t])
    np.testing.assert_allclose(np.sqrt(np.mean(sig**2, axis=0)), [0.05, 0.04, 0.02], rtol=0.05)
    # Amplitudes follow sqrt(S(w)), S = 1 / (1 + (w / w_c)^2): the spectrum
    # falls off above the corner, to ~1/10 in amplitude at the band edge 10 w_c.
    ratio = a * np.sqrt(1.0 + (w / 5.0) ** 2)
    np.testing.assert_allclose(ratio, np.broadcast_to(ratio[:, :1], ratio.shape), rtol=1e-12)
    assert np.all(a[:, -1] < 0.15 * a[:, 0])
    assert np.all((w > 0.0) & (w <= 50.0))


SINUSOID_MODELS = [
    ConstantTorque((0.1, -0.2, 0.3)),
    SinusoidTorque((0.1, 0.2, -0.3), (1.0, 2.5, 0.1), (0.0, 0.5, -1.0)),
    TURB,
]


@pytest.mark.parametrize("model", SINUSOID_MODELS, ids=lambda m: type(m).__name__)
def test_as_sinusoids_reproduces_the_model(model):
    s = model.as_sinusoids()
    assert isinstance(s, Sinusoids) and s.offset.shape == (3,) and model.width == 3
    for t in (0.0, 0.37, 12.5):
        expected = s.offset + np.sum(s.amplitude * np.sin(s.frequency_rad_s * t + s.phase_rad), axis=1)
        np.testing.assert_allclose(model(t, None), expected, rtol=1e-12, atol=1e-15)


def test_wind_results_do_not_alias_the_model():
    model = ConstantTorque((0.1, 0.2, 0.3))
    model(0.0, None)[0] = 5.0
    np.testing.assert_array_equal(model(0.0, None), [0.1, 0.2, 0.3])


@pytest.mark.parametrize(
    "cls, kwargs, word",
    [
        (ConstantTorque, {"torque_nm": (0.1, 0.2)}, "torque_nm"),
        (ConstantTorque, {"torque_nm": (0.1, math.nan, 0.2)}, "torque_nm"),
        (
            SinusoidTorque,
            {"amplitude_nm": (1, 1, 1), "frequency_rad_s": (1, 1), "phase_rad": (0, 0, 0)},
            "frequency_rad_s",
        ),
        (GustTorque, {"start_s": 0.0, "duration_s": 0.0, "peak_nm": (1, 1, 1)}, "duration_s"),
        (GustTorque, {"start_s": math.inf, "duration_s": 1.0, "peak_nm": (1, 1, 1)}, "start_s"),
        (TurbulenceTorque, {"rms_nm": (0.1, -0.1, 0.1)}, "rms_nm"),
        (TurbulenceTorque, {"rms_nm": (0.1, 0.1, 0.1), "seed": -1}, "seed"),
        (TurbulenceTorque, {"rms_nm": (0.1, 0.1, 0.1), "seed": 1.5}, "seed"),
        (TurbulenceTorque, {"rms_nm": (0.1, 0.1, 0.1), "components": 0}, "components"),
        (TurbulenceTorque, {"rms_nm": (0.1, 0.1, 0.1), "corner_frequency_rad_s": 0.0}, "corner_frequency_rad_s"),
        (TurbulenceTorque, {"rms_nm": (0.1, 0.1, 0.1), "max_frequency_rad_s": -1.0}, "max_frequency_rad_s"),
    ],
)
def test_wind_validation(cls, kwargs, word):
    with pytest.raises(ValueError, match=word):
        cls(**kwargs)


# ---------------------------------------------------------------- sensors


def test_rate_noise_is_independent_of_call_order():
    noise = RateNoise(std_rad_s=0.01, seed=42)
    forward = [noise.sample(k) for k in range(50)]
    backward = [noise.sample(k) for k in reversed(range(50))][::-1]
    scattered = {k: RateNoise(0.01, 42).sample(k) for k in (37, 3, 49, 0, 12)}
    np.testing.assert_array_equal(forward, backward)
    for k, v in scattered.items():
        np.testing.assert_array_equal(v, forward[k])
    assert forward[0].shape == (3,)
    assert len({tuple(v) for v in forward}) == 50  # steps differ


def test_rate_noise_statistics_and_seeds():
    n = 4000
    a = np.array([RateNoise(0.02, 1).sample(k) for k in range(n)])
    b = np.array([RateNoise(0.02, 2).sample(k) for k in range(n)])
    assert np.max(np.abs(a - b)) > 0.01
    # Standard errors: mean 0.02/sqrt(4000) = 3e-4, std ~2.2e-4, correlations ~0.016.
    assert np.max(np.abs(a.mean(axis=0))) < 1.5e-3
    np.testing.assert_allclose(a.std(axis=0), 0.02, rtol=0.05)
    lag1 = np.corrcoef(a[:-1, 0], a[1:, 0])[0, 1]
    cross = np.corrcoef(a[:, 0], a[:, 1])[0, 1]
    assert abs(lag1) < 0.08 and abs(cross) < 0.08
    np.testing.assert_array_equal(RateNoise(0.0, 1).sample(5), np.zeros(3))


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"std_rad_s": -1.0, "seed": 0}, "std_rad_s"),
        ({"std_rad_s": math.nan, "seed": 0}, "std_rad_s"),
        ({"std_rad_s": 0.1, "seed": -1}, "seed"),
        ({"std_rad_s": 0.1, "seed": 1.0}, "seed"),
    ],
)
def test_rate_noise_validation(kwargs, word):
    with pytest.raises(ValueError, match=word):
        RateNoise(**kwargs)


@pytest.mark.parametrize("step", [-1, 1.5, True])
def test_rate_noise_rejects_bad_steps(step):
    with pytest.raises(ValueError, match="step_index"):
        RateNoise(0.1, 0).sample(step)


@pytest.mark.parametrize(
    "steps, inputs, outputs",
    [
        (0, [1, 2, 3], [1, 2, 3]),
        (1, [1, 2, 3, 4], [1, 1, 2, 3]),
        (2, [1, 2, 3, 4, 5], [1, 1, 1, 2, 3]),
        (3, [5, 6, 7, 8, 9, 10, 11], [5, 5, 5, 5, 6, 7, 8]),
    ],
)
def test_transport_delay_by_hand(steps, inputs, outputs):
    delay = TransportDelay(steps)
    got = [float(delay.push([v, -v])[0]) for v in inputs]
    assert got == outputs


def test_transport_delay_vectors_copies_and_reset():
    delay = TransportDelay(2)
    x = np.array([1.0, 2.0, 3.0])
    out = delay.push(x)
    x[0] = 99.0  # the FIFO kept a copy
    np.testing.assert_array_equal(out, [1, 2, 3])
    np.testing.assert_array_equal(delay.push(x), [1, 2, 3])
    np.testing.assert_array_equal(delay.push(np.zeros(3)), [1, 2, 3])
    np.testing.assert_array_equal(delay.push(np.zeros(3)), [99, 2, 3])
    with pytest.raises(ValueError, match="shape"):
        delay.push(np.zeros(2))
    delay.reset()
    np.testing.assert_array_equal(delay.push([7.0, 7.0]), [7, 7])


@pytest.mark.parametrize("steps", [-1, 1.5, True])
def test_transport_delay_validation(steps):
    with pytest.raises(ValueError, match="steps"):
        TransportDelay(steps)
