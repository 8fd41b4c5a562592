"""The multicopter land detector's stages and timing, and MAV_LANDED_STATE."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot import land_detector as ld
from ppc_mav.autopilot.topics import (
    LandedState,
    VehicleLandDetected,
    VehicleLocalPosition,
)

P = ld.LandDetectorParams()
HOVER = 0.5


def run(state, t0, seconds, *, vz=0.0, vxy=0.0, thrust=0.12, rates=0.0, sp_vz=0.7, armed=True, dt=0.01):
    out = None
    n = round(seconds / dt)
    for k in range(n):
        t = t0 + k * dt
        lp = VehicleLocalPosition(t, (0.0, 0.0, 0.0), (vxy, 0.0, vz))
        out, state = ld.update(
            P,
            state,
            t,
            armed=armed,
            lpos=lp,
            rates_xy_rad_s=rates,
            thrust=thrust,
            hover_thrust=HOVER,
            climb_rate_controlled=True,
            setpoint_vz_m_s=sp_vz,
        )
    return out, state, t0 + n * dt


def flying():
    """A state in flight: everything false."""
    out, s, t = run(ld.LandDetectorState(), 0.0, 0.1, vz=-1.0, thrust=0.6, sp_vz=-1.0)
    assert not (out.ground_contact or out.maybe_landed or out.landed)
    return s, t


def test_defaults_are_px4s():
    assert (P.trig_time_s, P.z_vel_max_m_s, P.xy_vel_max_m_s) == (1.0, 0.25, 1.5)
    assert math.degrees(P.rot_max_rad_s) == pytest.approx(20.0)


def test_three_stages_each_take_a_third_of_the_trigger_time():
    s, t = flying()
    stage = P.trig_time_s / 3.0
    seen = {}
    dt = 0.01
    for k in range(200):
        out, s, _ = run(s, t + k * dt, dt)
        for name in ("ground_contact", "maybe_landed", "landed"):
            if getattr(out, name) and name not in seen:
                seen[name] = k * dt
    assert seen["ground_contact"] == pytest.approx(stage, abs=0.015)
    assert seen["maybe_landed"] == pytest.approx(2 * stage, abs=0.025)
    assert seen["landed"] == pytest.approx(3 * stage, abs=0.035)


@pytest.mark.parametrize("kw", [{"vz": 0.5}, {"vxy": 2.0}, {"thrust": 0.4}, {"sp_vz": 0.0}])
def test_no_ground_contact_while_moving_pushing_or_not_descending(kw):
    s, t = flying()
    out, _, _ = run(s, t, 2.0, **kw)
    assert not out.ground_contact and not out.landed


def test_rotation_blocks_maybe_landed_and_loss_of_a_condition_is_immediate():
    s, t = flying()
    out, _s2, _t2 = run(s, t, 2.0, rates=math.radians(30))
    assert out.ground_contact and not out.maybe_landed
    out, s3, t3 = run(s, t, 2.0)
    assert out.landed
    out, _, _ = run(s3, t3, 0.01, thrust=0.6)  # throttle up: out at once
    assert not (out.ground_contact or out.maybe_landed or out.landed)


def test_disarmed_is_landed():
    out, _, _ = run(ld.LandDetectorState(), 0.0, 0.01, armed=False, vz=3.0, thrust=0.9)
    assert out.landed and out.maybe_landed and out.ground_contact


def test_landed_state_values_are_mav_landed_state():
    assert LandedState.ON_GROUND == M.MAV_LANDED_STATE_ON_GROUND
    assert LandedState.IN_AIR == M.MAV_LANDED_STATE_IN_AIR
    assert LandedState.TAKEOFF == M.MAV_LANDED_STATE_TAKEOFF
    assert LandedState.LANDING == M.MAV_LANDED_STATE_LANDING
    assert LandedState.UNDEFINED == M.MAV_LANDED_STATE_UNDEFINED
    air = VehicleLandDetected(0.0, False, False, False)
    ground = VehicleLandDetected(0.0, True, True, True)
    assert ld.landed_state(ground, "takeoff") == LandedState.ON_GROUND
    assert ld.landed_state(air) == LandedState.IN_AIR
    assert ld.landed_state(air, "takeoff") == LandedState.TAKEOFF
    assert ld.landed_state(air, "land") == LandedState.LANDING


def test_bad_parameters_are_errors():
    with pytest.raises(ValueError, match="trig_time_s"):
        ld.LandDetectorParams(trig_time_s=0.0)
