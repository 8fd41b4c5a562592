"""The facade's position telemetry with the quadrotor SITL in memory: what a
ground station reads before and after PX4's GNSS check, and the landed state
through a takeoff and a landing (the land detector's, with the navigator's
phase)."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M
from test_vehicle_flight import NAN, Flight

from sitl.geo import MapProjection, distance_m

GPS, XY = M.MAV_SYS_STATUS_SENSOR_GPS, M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL


@pytest.fixture
def quad():
    f = Flight()
    yield f
    f.close()


def test_position_streams_start_once_the_gnss_check_has_passed(quad):
    f = quad
    f.run(9.0)
    kinds = {m.get_type() for m in f.inbox}
    assert {"GPS_RAW_INT", "ALTITUDE", "BATTERY_STATUS", "SYS_STATUS"} <= kinds
    assert not kinds & {"GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "HOME_POSITION", "VFR_HUD"}
    s = f.take("SYS_STATUS")[-1]
    assert s.onboard_control_sensors_present & GPS and not s.onboard_control_sensors_health & (GPS | XY)
    assert f.command(M.MAV_CMD_GET_HOME_POSITION) == M.MAV_RESULT_FAILED  # no home with coordinates yet
    f.inbox.clear()
    f.run(2.5)
    s = f.take("SYS_STATUS")[-1]
    assert s.onboard_control_sensors_health & (GPS | XY) == GPS | XY  # MAVSDK: global and local position ok
    assert s.voltage_battery > 16000 and s.battery_remaining == 100
    home = MapProjection()  # the SITL's default home: PX4 SITL's
    g = f.take("GLOBAL_POSITION_INT")[-1]
    assert distance_m(g.lat * 1e-7, g.lon * 1e-7, home.lat0_deg, home.lon0_deg) < 0.2
    h = f.take("HOME_POSITION")[-1]
    assert distance_m(h.latitude * 1e-7, h.longitude * 1e-7, home.lat0_deg, home.lon0_deg) < 0.2
    assert f.take("LOCAL_POSITION_NED") and f.take("VFR_HUD")
    assert f.command(M.MAV_CMD_GET_HOME_POSITION) == M.MAV_RESULT_ACCEPTED


def test_landed_state_through_takeoff_and_landing(quad):
    f = quad
    f.run(10.5)  # a valid position first, as PX4 asks
    assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert f.command(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == M.MAV_RESULT_ACCEPTED
    f.inbox.clear()
    f.run(1.5)
    states = [m.landed_state for m in f.take("EXTENDED_SYS_STATE")]
    assert M.MAV_LANDED_STATE_TAKEOFF in states
    f.run(8.0)
    assert f.take("EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_IN_AIR
    assert f.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    f.run(1.5)
    assert f.take("EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_LANDING
    assert f.run(15.0, until=lambda f: not f.v.armed)
    f.inbox.clear()
    f.run(2.1)
    assert f.take("EXTENDED_SYS_STATE")[-1].landed_state == M.MAV_LANDED_STATE_ON_GROUND
    b = f.take("BATTERY_STATUS")[-1]  # ~20 s near hover at ~18 A: ~100 mAh of 5000
    assert 50 < b.current_consumed < 200 and 96 <= b.battery_remaining <= 99, b
