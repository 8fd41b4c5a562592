"""Telemetry builders for the multicopter's position, GNSS, home, landed state
and battery: records in (:mod:`.topics`), pymavlink messages out, with the
MAVLink units and "unknown" values of common.xml.

=====================  ==========================================================
message                fields and units
=====================  ==========================================================
GLOBAL_POSITION_INT    lat/lon degE7, alt and relative_alt mm, vx/vy/vz cm/s NED,
                       hdg cdeg [0, 35999] (UINT16_MAX unknown)
LOCAL_POSITION_NED     x/y/z m, vx/vy/vz m/s; only while xy and v_xy are valid (PX4's stream)
ALTITUDE               monotonic = baro altitude, amsl, local (-z), relative (to home) m;
                       terrain and bottom clearance NaN (no distance sensor); PX4's stream
GPS_RAW_INT            fix_type, lat/lon degE7, alt mm AMSL, eph/epv = HDOP/VDOP x 100
                       (UINT16_MAX unknown), vel cm/s, cog cdeg (UINT16_MAX unknown),
                       h_acc/v_acc/vel_acc mm and mm/s (extensions)
HOME_POSITION          latitude/longitude degE7, altitude mm, x/y/z m local, q
EXTENDED_SYS_STATE     vtol_state MAV_VTOL_STATE_UNDEFINED (a multicopter), landed_state
BATTERY_STATUS         voltages mV (cell 0 = the pack when cells are unknown, others
                       UINT16_MAX), current cA (-1 unknown), consumed mAh, remaining %
                       (-1 unknown)
VFR_HUD                airspeed 0 (no airspeed sensor), groundspeed m/s, heading deg [0, 360), throttle %, alt m AMSL,
                       climb m/s (up positive)
=====================  ==========================================================

PX4 fills GPS_RAW_INT's eph/epv with the dilution of precision and its
h_acc/v_acc with the accuracies in millimetres; so do these.

SYS_STATUS's position bits (:func:`sys_status_sensors`) follow PX4's
SYS_STATUS stream, which fills each bit from its health report: a sensor is
*present* when it exists, *healthy* when it reports no error, *enabled* when
present or unhealthy. MAVSDK's ``is_global_position_ok`` is GPS present and
healthy; its ``is_local_position_ok`` is the same (or flow / vision) -- and
any LOCAL_POSITION_NED sets it until the next SYS_STATUS, which is why that
stream, as PX4's, says nothing until the horizontal position is valid.

Default rates (Hz), PX4's normal link / onboard link (``mavlink_main.cpp``,
``configure_streams``): GLOBAL_POSITION_INT 5 / 50, GPS_RAW_INT 1 / unlimited,
HOME_POSITION 0.5 / 0.5, EXTENDED_SYS_STATE 1 / 5, BATTERY_STATUS 0.5 / 0.5,
VFR_HUD 4 / 10, ALTITUDE 1 / 10, SYS_STATUS 1 / 5, LOCAL_POSITION_NED 1 / 30
(the extvision links' figure; the onboard list leaves it to the client).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from sitl.frames import course_over_ground, euler_to_quat

from .topics import (
    BatteryStatus,
    HomePosition,
    LandedState,
    SensorGps,
    VehicleAirData,
    VehicleGlobalPosition,
    VehicleLocalPosition,
)

M = mavlink
UINT16_MAX = 65535
INT16_MAX = 32767
BAT_LOW_THR = 0.15  #: PX4's BAT_LOW_THR: below this remaining charge the battery reports a warning


def _ms(t_s: float) -> int:
    return int(t_s * 1000.0) & 0xFFFFFFFF


def _e7(deg: float) -> int:
    return round(deg * 1e7)


def _cdeg_heading(rad: float) -> int:
    """Heading in centidegrees, [0, 35999]; UINT16_MAX when unknown."""
    if not math.isfinite(rad):
        return UINT16_MAX
    return round(math.degrees(rad) * 100.0) % 36000


def _u16(value: float, scale: float) -> int:
    """A uint16 field: value x scale, clamped below UINT16_MAX; UINT16_MAX when unknown."""
    if not math.isfinite(value):
        return UINT16_MAX
    return max(0, min(round(value * scale), UINT16_MAX - 1))


def _i16(value: float, scale: float) -> int:
    """An int16 field: value x scale, clamped to +-INT16_MAX."""
    return max(-INT16_MAX, min(round(value * scale), INT16_MAX))


def global_position_int(gpos: VehicleGlobalPosition, lpos: VehicleLocalPosition):
    vx, vy, vz = (_i16(v, 100.0) for v in lpos.velocity_ned_m_s)
    return M.MAVLink_global_position_int_message(
        _ms(gpos.timestamp_s),
        _e7(gpos.lat_deg),
        _e7(gpos.lon_deg),
        round(gpos.alt_m * 1000.0),
        round(gpos.relative_alt_m * 1000.0),
        vx,
        vy,
        vz,
        _cdeg_heading(lpos.heading_rad),
    )


def local_position_ned(lpos: VehicleLocalPosition):
    """None until the horizontal position and velocity are valid (PX4's stream)."""
    if not (lpos.xy_valid and lpos.v_xy_valid):
        return None
    x, y, z = lpos.position_ned_m
    vx, vy, vz = lpos.velocity_ned_m_s
    return M.MAVLink_local_position_ned_message(_ms(lpos.timestamp_s), x, y, z, vx, vy, vz)


def gps_raw_int(gps: SensorGps):
    vn, ve, _ = gps.velocity_ned_m_s
    has_fix = gps.fix_type >= M.GPS_FIX_TYPE_2D_FIX and math.isfinite(gps.lat_deg)
    speed = math.hypot(vn, ve) if has_fix else math.nan
    cog = course_over_ground(vn, ve) if has_fix else math.nan
    return M.MAVLink_gps_raw_int_message(
        int(gps.timestamp_s * 1e6),
        gps.fix_type,
        _e7(gps.lat_deg) if has_fix else 0,
        _e7(gps.lon_deg) if has_fix else 0,
        round(gps.alt_m * 1000.0) if has_fix else 0,
        _u16(gps.hdop, 100.0),
        _u16(gps.vdop, 100.0),
        _u16(speed, 100.0),
        _cdeg_heading(cog),
        gps.satellites_used if has_fix else 0,
        0,
        _uint32_mm(gps.eph_m),
        _uint32_mm(gps.epv_m),
        0,
        0,
        0,
    )


def _uint32_mm(m: float) -> int:
    return round(m * 1000.0) if math.isfinite(m) else 0


def home_position(home: HomePosition, t_s: float):
    x, y, z = home.position_ned_m
    return M.MAVLink_home_position_message(
        _e7(home.lat_deg),
        _e7(home.lon_deg),
        round(home.alt_m * 1000.0),
        x,
        y,
        z,
        euler_to_quat(0.0, 0.0, home.yaw_rad).tolist(),
        0.0,
        0.0,
        0.0,
        int(t_s * 1e6),
    )


def extended_sys_state(landed: LandedState):
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, int(landed))


def battery_status(bat: BatteryStatus, battery_id: int = 0):
    cells = [UINT16_MAX] * 10
    if bat.cell_count > 0:
        per_cell = _u16(bat.voltage_v / bat.cell_count, 1000.0)
        for i in range(min(bat.cell_count, 10)):
            cells[i] = per_cell
    else:
        mv = bat.voltage_v * 1000.0
        cells[0] = _u16(min(mv, UINT16_MAX - 1), 1.0)
        if mv > UINT16_MAX - 1:
            cells[1] = _u16(mv - (UINT16_MAX - 1), 1.0)
    current = round(bat.current_a * 100.0) if math.isfinite(bat.current_a) else -1
    remaining = round(min(max(bat.remaining, 0.0), 1.0) * 100.0) if math.isfinite(bat.remaining) else -1
    return M.MAVLink_battery_status_message(
        battery_id,
        M.MAV_BATTERY_FUNCTION_ALL,
        M.MAV_BATTERY_TYPE_LIPO,
        INT16_MAX,
        cells,
        current,
        round(bat.discharged_mah),
        -1,
        remaining,
    )


def vfr_hud(lpos: VehicleLocalPosition, gpos: VehicleGlobalPosition, thrust: float):
    vn, ve, vd = lpos.velocity_ned_m_s
    heading = round(math.degrees(lpos.heading_rad)) % 360
    throttle = round(min(max(thrust, 0.0), 1.0) * 100.0)
    return M.MAVLink_vfr_hud_message(0.0, math.hypot(vn, ve), heading, throttle, gpos.alt_m, -vd)


def altitude(
    t_s: float,
    lpos: VehicleLocalPosition | None,
    air: VehicleAirData | None,
    gpos: VehicleGlobalPosition | None,
    home: HomePosition | None,
):
    """ALTITUDE as PX4's stream fills it; None with neither a local position nor a baro."""
    if lpos is None and air is None:
        return None
    nan = math.nan
    monotonic = air.baro_alt_m if air is not None else nan
    amsl = local = relative = nan
    if lpos is not None and lpos.z_valid:
        amsl = gpos.alt_m if gpos is not None else monotonic
        local = -lpos.position_ned_m[2]
        relative = local + home.position_ned_m[2] if home is not None else local
    return M.MAVLink_altitude_message(int(t_s * 1e6), monotonic, amsl, local, relative, nan, nan)


def sys_status_sensors(
    gps: SensorGps | None,
    lpos: VehicleLocalPosition | None,
    air: VehicleAirData | None,
    battery: BatteryStatus | None,
) -> tuple[int, int, int]:
    """(present, enabled, health) bits of SYS_STATUS for GNSS, position
    estimate, barometer and battery (PX4's health-report mapping, see the
    module doc). A sensor that is absent reports healthy and not present,
    as PX4's does when nothing requires it."""
    present = health = 0
    bits = (
        (M.MAV_SYS_STATUS_SENSOR_GPS, gps is not None, lpos is not None and lpos.xy_valid),
        (M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL, lpos is not None, lpos is not None and lpos.xy_valid),
        (M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, air is not None, air is not None),
        (
            M.MAV_SYS_STATUS_SENSOR_BATTERY,
            battery is not None,
            battery is not None and not (battery.remaining < BAT_LOW_THR),
        ),
    )
    for bit, is_present, ok in bits:
        if is_present:
            present |= bit
            health |= bit if ok else 0
        else:
            health |= bit
    enabled = present | (~health & sum(b for b, _, _ in bits))
    return present, enabled, health


def sys_status_battery(battery: BatteryStatus | None) -> tuple[int, int, int]:
    """SYS_STATUS (voltage_battery mV, current_battery cA, battery_remaining %),
    as PX4 fills them (float to integer: truncated; remaining rounded up);
    unknown: UINT16_MAX, -1, -1."""
    if battery is None:
        return UINT16_MAX, -1, -1
    v, i = battery.voltage_v, battery.current_a
    mv = max(0, min(int(v * 1000.0), UINT16_MAX - 1)) if math.isfinite(v) else UINT16_MAX
    ca = max(-INT16_MAX, min(int(i * 100.0), INT16_MAX)) if math.isfinite(i) else -1
    pct = math.ceil(min(max(battery.remaining, 0.0), 1.0) * 100.0) if math.isfinite(battery.remaining) else -1
    return mv, ca, pct


def mission_item_reached(seq: int):
    return M.MAVLink_mission_item_reached_message(seq)
