"""The vehicle's position, GNSS, barometer and battery state, between the SITL
link and the telemetry: what the facade hands over and asks for.

In: the sensor frames of each new SITL state (HIL_GPS, HIL_SENSOR, decoded
by :mod:`ppc_mav.mavlink.wire`, the scalings both processes share) and the
state itself (LOCAL_POSITION_NED and the yaw), then, at every step, the motor
commands for the battery. Out: the records (:mod:`.estimator`,
:mod:`.battery`) and the MAVLink messages built from them
(:mod:`.position_telemetry`), each None while there is nothing true to say.

The rig sends no position and no sensors and has no motors: everything here
stays None for it, and the ground tools are told no position, no GNSS, no
home, no battery.

The battery is integrated at :data:`BATTERY_RATE_HZ` (zero-order hold on the
motor commands between updates), not at every control step.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as M

from ..mavlink.wire import HIL_GPS, HIL_SENSOR, hil_gps_values, hil_sensor_baro_values
from . import position_telemetry as pt
from .battery import SimulatedBattery
from .estimator import Estimator, EstimatorParams, sensor_gps
from .topics import HomePosition

BATTERY_RATE_HZ = 10.0

#: the streams this module builds, by message id
STREAMS = {
    "GLOBAL_POSITION_INT": M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    "GPS_RAW_INT": M.MAVLINK_MSG_ID_GPS_RAW_INT,
    "HOME_POSITION": M.MAVLINK_MSG_ID_HOME_POSITION,
    "BATTERY_STATUS": M.MAVLINK_MSG_ID_BATTERY_STATUS,
    "VFR_HUD": M.MAVLINK_MSG_ID_VFR_HUD,
    "ALTITUDE": M.MAVLINK_MSG_ID_ALTITUDE,
    "LOCAL_POSITION_NED": M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
}


def default_intervals(rates, has_position: bool) -> dict[int, float]:
    """{message id: interval s} of these streams (the rig: none of them)."""
    by_name = {
        "GLOBAL_POSITION_INT": rates.global_position_int,
        "GPS_RAW_INT": rates.gps_raw_int,
        "HOME_POSITION": rates.home_position,
        "BATTERY_STATUS": rates.battery_status,
        "VFR_HUD": rates.vfr_hud,
        "ALTITUDE": rates.altitude,
        "LOCAL_POSITION_NED": rates.local_position_ned,
    }
    return {STREAMS[k]: (1.0 / hz if hz > 0 and has_position else math.inf) for k, hz in by_name.items()}


class PositionState:
    def __init__(self, has_position: bool, params: EstimatorParams | None = None):
        self.has_position = has_position
        self.estimator = Estimator(params or EstimatorParams())
        self.battery = SimulatedBattery() if has_position else None
        self._battery_due = 0.0
        self.gps_frames = self.baro_frames = 0

    # ------------------------------------------------------------------ in
    def on_state(self, t: float, position_ned_m, velocity_ned_m_s, heading_rad: float) -> None:
        self.estimator.on_state(t, position_ned_m, velocity_ned_m_s, heading_rad)

    def on_sensor_frame(self, t: float, msgid: int, fields: tuple) -> None:
        """A HIL_GPS or HIL_SENSOR frame of the state at ``t`` (after :meth:`on_state`)."""
        if msgid == HIL_GPS:
            self.gps_frames += 1
            self.estimator.on_gps(t, sensor_gps(t, hil_gps_values(fields)))
        elif msgid == HIL_SENSOR:
            baro = hil_sensor_baro_values(fields)
            if baro is not None:
                self.baro_frames += 1
                self.estimator.on_baro(t, baro["pressure_pa"], baro["altitude_m"], baro["temperature_k"])

    def on_step(self, t: float, motor_commands, armed: bool) -> None:
        """Every control step; integrates the battery when it is due."""
        if self.battery is not None and t + 1e-9 >= self._battery_due:
            self.battery.update(t, motor_commands, armed)
            self._battery_due = t + 1.0 / BATTERY_RATE_HZ

    def arm(self) -> HomePosition | None:
        """At arming: home where the vehicle stands (PX4), when the global position is valid."""
        return self.estimator.arm()

    def reset(self) -> None:
        """A new SITL session: nothing of the old one is known."""
        self.__init__(self.has_position, self.estimator.p)

    # ------------------------------------------------------------------ out
    @property
    def home(self) -> HomePosition | None:
        return self.estimator.home

    def sys_status_sensors(self) -> tuple[int, int, int]:
        e = self.estimator
        bat = self.battery.status if self.battery is not None else None
        return pt.sys_status_sensors(e.gps, e.local if self.has_position else None, e.air_data, bat)

    def sys_status_battery(self) -> tuple[int, int, int]:
        return pt.sys_status_battery(self.battery.status if self.battery is not None else None)

    def message(self, mid: int, t: float, thrust: float):
        """The stream message ``mid`` now, or None (not one of these, or nothing true to say yet)."""
        if not self.has_position:
            return None
        e = self.estimator
        if mid == STREAMS["LOCAL_POSITION_NED"]:
            lpos = e.local
            return pt.local_position_ned(lpos) if lpos is not None else None
        if mid == STREAMS["GLOBAL_POSITION_INT"]:
            gpos = e.global_position
            return pt.global_position_int(gpos, e.local) if gpos is not None else None
        if mid == STREAMS["GPS_RAW_INT"]:
            return pt.gps_raw_int(e.gps) if e.gps is not None else None
        if mid == STREAMS["HOME_POSITION"]:
            return pt.home_position(e.home, t) if e.home is not None else None
        if mid == STREAMS["BATTERY_STATUS"]:
            return pt.battery_status(self.battery.status)
        if mid == STREAMS["VFR_HUD"]:
            gpos = e.global_position
            return pt.vfr_hud(e.local, gpos, thrust) if gpos is not None else None
        if mid == STREAMS["ALTITUDE"]:
            return pt.altitude(t, e.local, e.air_data, e.global_position, e.home)
        return None
