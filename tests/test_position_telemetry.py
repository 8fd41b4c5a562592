"""Records to MAVLink: units, scaling and "unknown" values, checked on the wire
(each message is packed and parsed back by pymavlink)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot import position_telemetry as pt
from ppc_mav.autopilot.topics import (
    BatteryStatus,
    HomePosition,
    LandedState,
    SensorGps,
    VehicleGlobalPosition,
    VehicleLocalPosition,
)
from sitl.gnss import Gnss, GnssParams

MAV = M.MAVLink(None, srcSystem=1, srcComponent=1)
RX = M.MAVLink(None)


def wire(msg):
    out = RX.parse_buffer(msg.pack(MAV))
    assert out and len(out) == 1
    return out[0]


LPOS = VehicleLocalPosition(12.345, (1.0, -2.0, -3.5), (0.5, -0.25, -1.0), heading_rad=-0.5)
GPOS = VehicleGlobalPosition(12.345, 47.3977421, 8.5455943, 491.5, 3.5)


def test_global_position_int():
    m = wire(pt.global_position_int(GPOS, LPOS))
    assert (m.time_boot_ms, m.lat, m.lon) == (12345, 473977421, 85455943)
    assert (m.alt, m.relative_alt) == (491500, 3500)
    assert (m.vx, m.vy, m.vz) == (50, -25, -100)
    assert m.hdg == round(math.degrees(-0.5) * 100) % 36000
    unknown = VehicleLocalPosition(0.0, (0, 0, 0), (0, 0, 0), heading_rad=math.nan)
    assert wire(pt.global_position_int(GPOS, unknown)).hdg == pt.UINT16_MAX


def test_local_position_ned():
    m = wire(pt.local_position_ned(LPOS))
    assert (m.x, m.y, m.z, m.vx, m.vy, m.vz) == pytest.approx((1.0, -2.0, -3.5, 0.5, -0.25, -1.0))


def test_gps_raw_int_from_the_sitl_receiver():
    fix = Gnss(GnssParams(horizontal_std_m=0.0, vertical_std_m=0.0, velocity_std_m_s=0.0)).sample(
        0, 2.0, (0.0, 0.0, -10.0), (3.0, 4.0, 0.0)
    )
    gps = SensorGps(
        fix.time_s,
        fix.fix_type,
        fix.satellites_visible,
        fix.lat_deg,
        fix.lon_deg,
        fix.alt_m,
        fix.velocity_ned_m_s,
        0.3,
        0.5,
        fix.hdop,
        fix.vdop,
    )
    m = wire(pt.gps_raw_int(gps))
    assert (m.time_usec, m.fix_type, m.satellites_visible) == (2_000_000, M.GPS_FIX_TYPE_3D_FIX, 10)
    assert (m.lat, m.lon, m.alt) == (473977420, 85455940, 498000)
    assert (m.eph, m.epv) == (80, 120)  # HDOP, VDOP x 100
    assert (m.h_acc, m.v_acc) == (300, 500)  # mm
    assert m.vel == 500 and m.cog == round(math.degrees(math.atan2(4, 3)) * 100)


def test_gps_raw_int_without_a_fix_says_unknown():
    fix = Gnss(GnssParams(time_to_fix_s=5.0)).sample(0, 1.0, (0, 0, 0), (0, 0, 0))
    gps = SensorGps(
        fix.time_s,
        fix.fix_type,
        fix.satellites_visible,
        fix.lat_deg,
        fix.lon_deg,
        fix.alt_m,
        fix.velocity_ned_m_s,
        fix.eph_m,
        fix.epv_m,
        fix.hdop,
        fix.vdop,
    )
    m = wire(pt.gps_raw_int(gps))
    assert m.fix_type == M.GPS_FIX_TYPE_NO_FIX and (m.lat, m.lon, m.satellites_visible) == (0, 0, 0)
    assert (m.eph, m.epv, m.vel, m.cog) == (pt.UINT16_MAX,) * 4


def test_home_position():
    m = wire(pt.home_position(HomePosition(47.397742, 8.545594, 488.0, (0.0, 0.0, 0.0), yaw_rad=math.pi / 2), 3.0))
    assert (m.latitude, m.longitude, m.altitude) == (473977420, 85455940, 488000)
    assert list(m.q) == pytest.approx([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])


@pytest.mark.parametrize("state", list(LandedState))
def test_extended_sys_state(state):
    m = wire(pt.extended_sys_state(state))
    assert m.landed_state == state and m.vtol_state == M.MAV_VTOL_STATE_UNDEFINED


def test_battery_status_pack_and_cells():
    m = wire(pt.battery_status(BatteryStatus(0.0, 15.8, 18.4, 1234.4, 0.753)))
    assert m.voltages[0] == 15800 and all(v == pt.UINT16_MAX for v in m.voltages[1:])
    assert (m.current_battery, m.current_consumed, m.battery_remaining) == (1840, 1234, 75)
    m = wire(pt.battery_status(BatteryStatus(0.0, 16.0, math.nan, 0.0, math.nan, cell_count=4)))
    assert list(m.voltages[:4]) == [4000] * 4 and m.voltages[4] == pt.UINT16_MAX
    assert (m.current_battery, m.battery_remaining) == (-1, -1)
    m = wire(pt.battery_status(BatteryStatus(0.0, 70.0, 1.0, 0.0, 0.5)))  # above 65.534 V: cell 0 full, cell 1 the rest
    assert (m.voltages[0], m.voltages[1]) == (65534, 4466)


def test_vfr_hud():
    m = wire(pt.vfr_hud(LPOS, GPOS, 0.55))
    assert m.groundspeed == pytest.approx(math.hypot(0.5, -0.25)) and m.climb == pytest.approx(1.0)
    assert (m.heading, m.throttle) == (round(math.degrees(-0.5)) % 360, 55) and m.alt == pytest.approx(491.5)


def test_local_position_ned_says_nothing_until_xy_is_valid():
    import dataclasses

    assert pt.local_position_ned(dataclasses.replace(LPOS, xy_valid=False)) is None
    assert pt.local_position_ned(dataclasses.replace(LPOS, v_xy_valid=False)) is None


def test_global_position_int_velocities_stay_in_int16():
    fast = VehicleLocalPosition(0.0, (0, 0, 0), (400.0, -400.0, 1.0))
    m = wire(pt.global_position_int(GPOS, fast))
    assert (m.vx, m.vy, m.vz) == (32767, -32767, 100)


def test_altitude_as_px4_fills_it():
    from ppc_mav.autopilot.topics import VehicleAirData

    air = VehicleAirData(1.0, 491.4, 95000.0, 12.0)
    home = HomePosition(47.0, 8.0, 488.0, (0.0, 0.0, -1.0))
    m = wire(pt.altitude(12.345, LPOS, air, GPOS, home))
    assert m.altitude_monotonic == pytest.approx(491.4) and m.altitude_amsl == pytest.approx(491.5)
    assert m.altitude_local == pytest.approx(3.5) and m.altitude_relative == pytest.approx(2.5)
    assert math.isnan(m.altitude_terrain) and math.isnan(m.bottom_clearance)
    baro_only = wire(pt.altitude(1.0, None, air, None, None))
    assert baro_only.altitude_monotonic == pytest.approx(491.4) and math.isnan(baro_only.altitude_local)
    assert pt.altitude(1.0, None, None, None, None) is None


def test_sys_status_bits_say_position_valid_only_once_it_is():
    import dataclasses

    from ppc_mav.autopilot.topics import VehicleAirData

    gps = SensorGps(1.0, 3, 10, 47.0, 8.0, 488.0, (0.0, 0.0, 0.0), 0.3, 0.5)
    air = VehicleAirData(1.0, 488.0, 95000.0, 12.0)
    bat = BatteryStatus(1.0, 16.0, 10.0, 100.0, 0.9, 4)
    GPS, XY = M.MAV_SYS_STATUS_SENSOR_GPS, M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    BARO, BAT = M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, M.MAV_SYS_STATUS_SENSOR_BATTERY
    waiting = dataclasses.replace(LPOS, xy_valid=False, v_xy_valid=False)
    present, enabled, health = pt.sys_status_sensors(gps, waiting, air, bat)
    assert present == GPS | XY | BARO | BAT and enabled == present
    assert health & (GPS | XY) == 0 and health & (BARO | BAT) == BARO | BAT
    present, enabled, health = pt.sys_status_sensors(gps, LPOS, air, bat)
    assert health & present == present  # all healthy: MAVSDK's global and local position ok
    # the rig: nothing present, nothing failing (MAVSDK falls back to GPS_RAW_INT, which the rig does not send)
    present, enabled, health = pt.sys_status_sensors(None, None, None, None)
    assert present == 0 and enabled == 0 and health == GPS | XY | BARO | BAT
    low = dataclasses.replace(bat, remaining=0.1)
    assert pt.sys_status_sensors(gps, LPOS, air, low)[2] & BAT == 0


def test_sys_status_battery_fields():
    bat = BatteryStatus(1.0, 15.8768, 12.3456, 100.0, 0.871, 4)
    assert pt.sys_status_battery(bat) == (15876, 1234, 88)  # mV, cA truncated, % rounded up, as PX4 does
    assert pt.sys_status_battery(None) == (pt.UINT16_MAX, -1, -1)
