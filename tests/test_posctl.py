"""The PX4-style position controller (ppc_mav/autopilot/posctl.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ppc_mav.autopilot import posctl as pc
from ppc_mav.autopilot.topics import NAN, TrajectorySetpoint, VehicleLocalPosition
from sitl.frames import quat_to_dcm

P = pc.PositionControlParams()


def lpos(p=(0.0, 0.0, -2.0), v=(0.0, 0.0, 0.0), a=(0.0, 0.0, 0.0), yaw=0.0):
    return VehicleLocalPosition(0.0, p, v, a, heading_rad=yaw)


def test_defaults_are_px4s():
    names = pc.PositionControlParams.px4_names()
    expected = {
        "MPC_XY_P": 0.95,
        "MPC_Z_P": 1.0,
        "MPC_XY_VEL_P_ACC": 1.8,
        "MPC_XY_VEL_I_ACC": 0.4,
        "MPC_XY_VEL_D_ACC": 0.2,
        "MPC_Z_VEL_P_ACC": 4.0,
        "MPC_Z_VEL_I_ACC": 2.0,
        "MPC_Z_VEL_D_ACC": 0.0,
        "MPC_XY_VEL_MAX": 12.0,
        "MPC_Z_VEL_MAX_UP": 3.0,
        "MPC_Z_VEL_MAX_DN": 1.5,
        "MPC_THR_HOVER": 0.5,
        "MPC_THR_MIN": 0.12,
        "MPC_THR_MAX": 1.0,
    }
    for k, v in expected.items():
        assert getattr(P, names[k]) == v, k
    assert math.degrees(P.tilt_max_rad) == pytest.approx(45.0)
    assert P.with_px4(MPC_TILTMAX_AIR=30).tilt_max_rad == pytest.approx(math.radians(30))
    assert math.degrees(P.yaw_rate_max_rad_s) == pytest.approx(45.0)  # MPC_YAWRAUTO_MAX, deg/s in PX4
    assert P.with_px4(MPC_YAWRAUTO_MAX=90).yaw_rate_max_rad_s == pytest.approx(math.radians(90))
    with pytest.raises(ValueError, match="unknown position-control parameter 'MPC_NOPE'"):
        P.with_px4(MPC_NOPE=1)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"thr_min": 0.6}, "MPC_THR_MIN"),
        ({"tilt_max_rad": 2.0}, "MPC_TILTMAX_AIR"),
        ({"xy_p_per_s": -1.0}, "MPC_XY_P"),
        ({"z_vel_p_per_s": math.nan}, "MPC_Z_VEL_P_ACC"),
        ({"yaw_rate_max_rad_s": 0.0}, "MPC_YAWRAUTO_MAX"),
    ],
)
def test_bad_parameters_are_errors_naming_the_px4_parameter(kw, match):
    with pytest.raises(ValueError, match=match):
        pc.PositionControlParams(**kw)


def test_the_yaw_setpoint_slews_at_most_the_rate_limit_the_short_way():
    rate, dt = math.radians(45.0), 0.01
    assert pc.limit_yaw_rate(math.pi / 2, 0.0, rate, dt) == pytest.approx(rate * dt)
    assert pc.limit_yaw_rate(-math.pi / 2, 0.0, rate, dt) == pytest.approx(-rate * dt)
    assert pc.limit_yaw_rate(0.001, 0.0, rate, dt) == 0.001  # within one step: reached
    # from 170 deg to -170 deg is 20 deg the short way, across +-180
    got = pc.limit_yaw_rate(math.radians(-170.0), math.radians(170.0), rate, dt)
    assert got == pytest.approx(math.radians(170.0 + 0.45))
    assert pc.limit_yaw_rate(1.0, 0.2, rate, 0.0) == 0.2  # no time, no move
    yaw = 0.0
    for _ in range(250):  # 2.5 s at 45 deg/s: a 90 deg turn done in 2 s, then held
        yaw = pc.limit_yaw_rate(math.pi / 2, yaw, rate, dt)
    assert yaw == pytest.approx(math.pi / 2)


def test_at_the_setpoint_it_hovers_level_at_the_hover_thrust():
    att, st, _out = pc.update(
        P, pc.initial_state(P), lpos(), TrajectorySetpoint(0.0, position_ned_m=(0, 0, -2), yaw_rad=0.3), 0.01
    )
    assert att.collective_thrust == pytest.approx(P.thr_hover)
    assert (att.roll_rad, att.pitch_rad, att.yaw_rad) == pytest.approx((0.0, 0.0, 0.3), abs=1e-12)
    assert st.vel_int == (0.0, 0.0, 0.0)


def test_a_position_error_north_pitches_the_nose_down_east_rolls_right():
    att, _, _ = pc.update(
        P, pc.initial_state(P), lpos(), TrajectorySetpoint(0.0, position_ned_m=(1, 0, -2), yaw_rad=0.0), 0.01
    )
    assert att.pitch_rad < 0.0 and att.roll_rad == pytest.approx(0.0, abs=1e-12)
    att, _, _ = pc.update(
        P, pc.initial_state(P), lpos(), TrajectorySetpoint(0.0, position_ned_m=(0, 1, -2), yaw_rad=0.0), 0.01
    )
    assert att.roll_rad > 0.0 and att.pitch_rad == pytest.approx(0.0, abs=1e-12)


def test_cascade_numbers_follow_the_equations():
    # e_p = 1 m north: v_sp = 0.95; a_sp = 1.8 * 0.95 = 1.71; body z = (-1.71, 0, g)/|.|
    att, _, out = pc.update(
        P, pc.initial_state(P), lpos(), TrajectorySetpoint(0.0, position_ned_m=(1, 0, -2), yaw_rad=0.0), 0.01
    )
    assert out.velocity_sp_ned_m_s == pytest.approx((0.95, 0.0, 0.0))
    assert out.acceleration_sp_ned_m_s2 == pytest.approx((1.71, 0.0, 0.0))
    assert att.pitch_rad == pytest.approx(-math.atan2(1.71, pc.G))
    assert out.thrust_sp_ned[2] == pytest.approx(-P.thr_hover)  # vertical thrust still the hover thrust


@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5, 3.0])
def test_the_attitude_setpoint_has_the_thrust_direction_and_the_yaw(yaw):
    body_z = np.array([0.3, -0.2, 0.9])
    q, euler = pc.body_z_to_attitude(body_z, yaw)
    r = quat_to_dcm(q)
    assert r[:, 2] == pytest.approx(body_z / np.linalg.norm(body_z))
    heading = math.atan2(r[1, 0], r[0, 0])
    assert math.remainder(heading - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    assert euler[2] == pytest.approx(math.atan2(math.sin(yaw), math.cos(yaw)))


def test_tilt_is_limited_to_mpc_tiltmax_air():
    att, _, _out = pc.update(
        P, pc.initial_state(P), lpos(), TrajectorySetpoint(0.0, position_ned_m=(100, 100, -2), yaw_rad=0.0), 0.01
    )
    r = quat_to_dcm(att.q_d)
    assert math.acos(r[2, 2]) == pytest.approx(P.tilt_max_rad)


def test_speed_limits_and_position_priority():
    _, _, out = pc.update(P, pc.initial_state(P), lpos(), TrajectorySetpoint(0.0, position_ned_m=(100, 0, -102)), 0.01)
    assert out.velocity_sp_ned_m_s[0] == pytest.approx(P.xy_vel_max_m_s)
    assert out.velocity_sp_ned_m_s[2] == pytest.approx(-P.z_vel_max_up_m_s)
    # constrain_xy keeps the first vector's share when the sum is too long
    v = pc.constrain_xy(np.array([3.0, 0.0]), np.array([0.0, 10.0]), 5.0)
    assert np.linalg.norm(v) == pytest.approx(5.0) and v[0] == pytest.approx(3.0)
    assert pc.constrain_xy(np.array([6.0, 0.0]), np.array([0.0, 1.0]), 5.0) == pytest.approx([5.0, 0.0])
    assert pc.constrain_xy(np.array([1.0, 0.0]), np.array([1.0, 0.0]), 5.0) == pytest.approx([2.0, 0.0])


def test_thrust_is_saturated_and_the_vertical_integrator_stops_there():
    st = pc.initial_state(P)
    sp = TrajectorySetpoint(0.0, position_ned_m=(0, 0, -2), velocity_ned_m_s=(NAN, NAN, 5.0))  # far too fast down
    for _ in range(100):
        att, st, out = pc.update(P, st, lpos(v=(0, 0, -3.0)), sp, 0.01)
    assert att.collective_thrust == pytest.approx(P.thr_min)
    assert out.saturated_z
    assert st.vel_int[2] == 0.0  # it did not wind up while at the limit
    sp = TrajectorySetpoint(0.0, position_ned_m=(0, 0, -50))
    for _ in range(100):
        att, st, out = pc.update(P, st, lpos(v=(0, 0, 3.0)), sp, 0.01)
    assert att.collective_thrust == pytest.approx(P.thr_max)
    assert st.vel_int[2] == 0.0


def test_horizontal_tracking_anti_windup_bounds_the_integrator():
    st = pc.initial_state(P)
    sp = TrajectorySetpoint(0.0, position_ned_m=(1000, 0, -2))
    for _ in range(2000):  # 20 s saturated at the tilt limit
        _, st, out = pc.update(P, st, lpos(), sp, 0.01)
    assert out.saturated_xy or abs(out.acceleration_sp_ned_m_s2[0]) > 9.0
    no_arw_growth = P.xy_vel_i_per_s2 * P.xy_vel_max_m_s * 20.0  # what a plain integrator would hold
    assert abs(st.vel_int[0]) < 0.5 * no_arw_growth


def test_nan_axes_add_nothing_and_an_empty_setpoint_is_an_error():
    _, _, out = pc.update(
        P, pc.initial_state(P), lpos(v=(1.0, 0, 0)), TrajectorySetpoint(0.0, velocity_ned_m_s=(1.0, NAN, NAN)), 0.01
    )
    assert out.acceleration_sp_ned_m_s2 == pytest.approx((0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="controls nothing"):
        pc.update(P, pc.initial_state(P), lpos(), TrajectorySetpoint(0.0), 0.01)
    with pytest.raises(ValueError, match="dt"):
        pc.update(P, pc.initial_state(P), lpos(), TrajectorySetpoint(0.0, position_ned_m=(0, 0, 0)), math.nan)


def test_velocity_d_term_uses_the_measured_acceleration():
    sp = TrajectorySetpoint(0.0, velocity_ned_m_s=(0.0, 0.0, 0.0))
    _, _, out = pc.update(P, pc.initial_state(P), lpos(a=(2.0, 0.0, 0.0)), sp, 0.01)
    assert out.acceleration_sp_ned_m_s2[0] == pytest.approx(-P.xy_vel_d * 2.0)


def test_hover_thrust_estimate_converges_on_a_vertical_model():
    true_hover = 0.62
    hte = pc.HoverThrustParams()
    s = pc.hover_thrust_initial(P, hte)
    rng = np.random.default_rng(0)
    for k in range(3000):  # 30 s at 100 Hz, thrust wandering about hover
        thrust = true_hover * (1.0 + 0.1 * math.sin(0.5 * k * 0.01))
        acc_down = pc.G - pc.G * thrust / true_hover + rng.normal(0.0, 0.3)
        s = pc.estimate_hover_thrust(hte, s, thrust, acc_down, 0.01)
    assert s.hover_thrust == pytest.approx(true_hover, abs=0.01)


def test_wants_takeoff():
    here = lpos(p=(0, 0, 0))
    assert not pc.wants_takeoff(TrajectorySetpoint(0.0, position_ned_m=(0, 0, -0.1)), here)
    assert pc.wants_takeoff(TrajectorySetpoint(0.0, position_ned_m=(0, 0, -0.5)), here)
    assert pc.wants_takeoff(TrajectorySetpoint(0.0, velocity_ned_m_s=(NAN, NAN, -1.0)), here)
    assert not pc.wants_takeoff(TrajectorySetpoint(0.0, velocity_ned_m_s=(NAN, NAN, 0.7)), here)


def test_acceleration_filter_differentiates_velocity():
    f = pc.AccelerationFilter(cutoff_hz=5.0)
    for k in range(200):
        f = f.update((0.5 * k * 0.01, 0.0, 0.0), 0.01)
    assert f.acceleration[0] == pytest.approx(0.5, rel=1e-3)
