"""Allocation for the quadrotor: the mixer inverts the airframe's own
allocation matrix, and its commands produce the asked thrust and torques."""

import numpy as np
import pytest

from ppc_mav.autopilot.mixer import QuadMixer, RigMixer
from sitl.dynamics import quadrotor as quad

P = quad.QuadrotorParams()


@pytest.mark.parametrize(
    "thrust,torque",
    [
        (0.5, (0.0, 0.0, 0.0)),
        (0.5, (0.3, 0.0, 0.0)),
        (0.6, (0.0, -0.2, 0.0)),
        (0.5, (0.0, 0.0, 0.05)),
        (0.55, (0.1, 0.1, -0.03)),
    ],
)
def test_commands_produce_the_asked_thrust_and_torque(thrust, torque):
    mixer = QuadMixer(P)
    c = mixer.mix(np.array(torque), thrust)
    assert np.all((0.0 <= c) & (c <= 1.0))
    rotor_thrust = P.max_motor_thrust_n * c**2  # the airframe's thrust curve
    wrench = quad.allocation_matrix(P) @ rotor_thrust
    np.testing.assert_allclose(wrench[0], thrust * P.max_total_thrust_n, rtol=1e-12)
    np.testing.assert_allclose(wrench[1:], torque, atol=1e-12)


def test_saturating_rotors_are_clipped_not_negative():
    mixer = QuadMixer(P)
    c = mixer.mix(np.array([5.0, 0.0, 0.0]), 0.5)  # far more roll torque than the arms can make
    assert np.all((0.0 <= c) & (c <= 1.0)) and (c.min() == 0.0 or c.max() == 1.0)


def test_hover_thrust_balances_weight_and_tilt_compensates():
    mixer = QuadMixer(P)
    np.testing.assert_allclose(mixer.hover_thrust * P.max_total_thrust_n, P.mass_kg * P.gravity_m_s2)
    assert mixer.level_thrust(0.3, 0.0) == pytest.approx(mixer.hover_thrust / np.cos(0.3))
    c = mixer.mix(np.zeros(3), mixer.hover_thrust)
    np.testing.assert_allclose(c, quad.hover_command(P), rtol=1e-12)


def test_rig_passes_torques_through():
    np.testing.assert_array_equal(RigMixer().mix([1.0, -2.0, 3.0], 0.7), [1.0, -2.0, 3.0])
