"""Telemetry builders for the multicopter's position, GNSS, home, landed state
and battery: records in (:mod:`.topics`), pymavlink messages out, with the
MAVLink units and "unknown" values of common.xml.

=====================  ==========================================================
message                fields and units
=====================  ==========================================================
GLOBAL_POSITION_INT    lat/lon degE7, alt and relative_alt mm, vx/vy/vz cm/s NED,
                       hdg cdeg [0, 35999] (UINT16_MAX unknown)
LOCAL_POSITION_NED     x/y/z m, vx/vy/vz m/s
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
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from sitl.frames import euler_to_quat

from .topics import (
    BatteryStatus,
    HomePosition,
    LandedState,
    SensorGps,
    VehicleGlobalPosition,
    VehicleLocalPosition,
)

M = mavlink
UINT16_MAX = 65535
INT16_MAX = 32767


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


def global_position_int(gpos: VehicleGlobalPosition, lpos: VehicleLocalPosition):
    vx, vy, vz = (round(v * 100.0) for v in lpos.velocity_ned_m_s)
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
    x, y, z = lpos.position_ned_m
    vx, vy, vz = lpos.velocity_ned_m_s
    return M.MAVLink_local_position_ned_message(_ms(lpos.timestamp_s), x, y, z, vx, vy, vz)


def gps_raw_int(gps: SensorGps):
    vn, ve, _ = gps.velocity_ned_m_s
    has_fix = gps.fix_type >= M.GPS_FIX_TYPE_2D_FIX and math.isfinite(gps.lat_deg)
    speed = math.hypot(vn, ve) if has_fix else math.nan
    cog = math.atan2(ve, vn) if has_fix and speed > 0.0 else math.nan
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


def mission_item_reached(seq: int):
    return M.MAVLink_mission_item_reached_message(seq)
