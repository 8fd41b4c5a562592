"""The multicopter's position side in its onboard log: GNSS, barometer, local and global
position, battery, land detector and home as PX4's topics (names and fields of PX4's
``msg/*.msg``), at PX4's logger intervals, read back with pyulog. The vehicle and the 6-DOF
quadrotor SITL take off, hold and land in memory (tests/test_vehicle_flight.py's harness)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from pyulog import ULog
from pyulog.px4 import PX4ULog
from test_vehicle_flight import CONFIGS, Flight

from ppc_mav.autopilot import modes
from ppc_mav.autopilot.logger import POSITION_FORMATS, POSITION_INTERVAL_S
from ppc_mav.autopilot.vehicle import Vehicle
from ppc_mav.config import load_scenario
from ppc_mav.mavlink.codec import Codec
from sitl.server import Sitl

#: what Flight Review plots from these topics (PX4/flight_review app/plot_app: the map, the
#: altitude, the GPS uncertainty, the power and the position plots and tables)
FLIGHT_REVIEW_FIELDS = {
    "vehicle_gps_position": ["latitude_deg", "longitude_deg", "altitude_msl_m", "fix_type", "eph", "epv", "hdop",
                             "vdop", "s_variance_m_s", "satellites_used", "vel_m_s"],
    "vehicle_global_position": ["lat", "lon", "alt"],
    "vehicle_local_position": ["x", "y", "z", "vx", "vy", "vz", "xy_valid", "z_valid", "v_xy_valid", "v_z_valid"],
    "vehicle_air_data": ["baro_alt_meter"],
    "battery_status": ["voltage_v", "current_a", "discharged_mah", "remaining"],
    "vehicle_land_detected": ["landed"],
    "vehicle_attitude": ["roll", "pitch", "yaw"],
    "vehicle_attitude_setpoint": ["roll_d", "pitch_d", "yaw_d"],
    "vehicle_status": ["nav_state"],
}  # fmt: skip


class LoggedFlight(Flight):
    """Flight, with the vehicle's onboard log in ``log_dir``."""

    def __init__(self, log_dir: Path, config="quad_x_ppc.toml"):
        s = load_scenario(CONFIGS / config)
        cfg = dataclasses.replace(s.autopilot, log_dir=str(log_dir))
        self.v = Vehicle(s, cfg)
        self.sim = Sitl(s, s.sitl, 0, 0, cfg.system_id)
        self.gcs = Codec(255, 190)
        self.inbox: list = []
        self.stream = None
        self.run(0.2)


@pytest.fixture(scope="module")
def mission_log(tmp_path_factory):
    root = tmp_path_factory.mktemp("poslog")
    f = LoggedFlight(root)
    try:
        f.run(10.5)  # PX4's EKF2_REQ_GPS_H: 10 s of good fixes before the global position is valid
        assert f.v.position_state.estimator.global_position is not None
        assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED  # the file opens
        assert f.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == M.MAV_RESULT_ACCEPTED
        assert f.run(8.0, until=lambda f: f.v.mode == modes.MODES["AUTO.LOITER"])  # at MIS_TAKEOFF_ALT
        f.run(1.0)
        assert f.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
        assert f.run(15.0, until=lambda f: not f.v.armed)  # lands, auto-disarms: the file closes
        truth = f.v.position.copy()
        e = f.v.position_state.estimator
        home, origin = e.home, e.origin
    finally:
        f.close()
    [path] = root.glob("*/*.ulg")
    return ULog(str(path)), truth, home, origin


def _data(ulog, topic):
    return ulog.get_dataset(topic).data


def test_the_position_topics_are_pxs_with_the_fields_flight_review_reads(mission_log):
    ulog, _, _, _ = mission_log
    assert not ulog.file_corruption and ulog.dropouts == []
    assert ulog.msg_info_dict["ver_data_format"] == 2  # Flight Review: GNSS in degrees (latitude_deg, ...)
    names = {d.name for d in ulog.data_list}
    assert {f.name for f in POSITION_FORMATS} <= names
    PX4ULog(ulog).add_roll_pitch_yaw()  # what Flight Review does first: Euler angles from q and q_d
    for topic, fields in FLIGHT_REVIEW_FIELDS.items():
        data = _data(ulog, topic)
        missing = [name for name in fields if name not in data]
        assert not missing, (topic, missing)


def test_each_topic_at_its_px4_interval_and_in_time_order(mission_log):
    ulog, _, _, _ = mission_log
    for topic, interval in POSITION_INTERVAL_S.items():
        ts = _data(ulog, topic)["timestamp"].astype(np.int64)
        assert np.all(np.diff(ts) > 0), topic
        if interval > 0:
            gaps = np.diff(ts) * 1e-6
            # at least the interval; never more than a sample of the source later (GNSS, battery: 10 Hz)
            assert gaps.min() >= interval - 1e-6 and gaps.max() <= interval + 0.1 + 1e-6, (
                topic,
                gaps.min(),
                gaps.max(),
            )
    local = _data(ulog, "vehicle_local_position")["timestamp"]
    duration = (local[-1] - local[0]) * 1e-6
    assert abs(len(local) - (duration / 0.1 + 1)) <= 0.02 * len(local)  # 10 Hz, as PX4 logs it


def test_the_logged_flight_is_the_mission_flown(mission_log):
    ulog, truth, home, origin = mission_log
    lpos = _data(ulog, "vehicle_local_position")
    assert -lpos["z"].min() > 2.0  # it took off (to MIS_TAKEOFF_ALT, 2.5 m)
    assert math.hypot(lpos["x"][-1] - truth[0], lpos["y"][-1] - truth[1]) < 1e-3  # float32 of where it landed
    assert abs(lpos["z"][-1] - truth[2]) < 0.05  # the last sample is at most 0.1 s before the end, on the ground
    assert lpos["xy_global"][-1] and lpos["ref_lat"][-1] == origin.lat0_deg and lpos["ref_lon"][-1] == origin.lon0_deg
    gps = _data(ulog, "vehicle_gps_position")
    assert set(gps["fix_type"]) == {3} and gps["satellites_used"].min() >= 6 and np.all(gps["vel_ned_valid"])
    assert np.all(np.abs(gps["latitude_deg"] - home.lat_deg) < 1e-3)  # within ~100 m of home
    gpos = _data(ulog, "vehicle_global_position")
    assert gpos["alt"].max() - gpos["alt"].min() > 1.0
    bat = _data(ulog, "battery_status")
    assert np.all(np.diff(bat["discharged_mah"]) >= 0) and bat["discharged_mah"][-1] > 0
    assert bat["voltage_v"][-1] < bat["voltage_v"][0] and np.all(bat["connected"])
    landed = list(_data(ulog, "vehicle_land_detected")["landed"])
    assert landed[0] == 1 and landed[-1] == 1 and 0 in landed  # on the ground, in the air, landed again
    h = _data(ulog, "home_position")
    assert h["lat"][-1] == home.lat_deg and h["lon"][-1] == home.lon_deg and h["valid_hpos"][-1]


def test_the_rig_logs_none_of_them(tmp_path):
    f = LoggedFlight(tmp_path, "paper_case1_inverse_law.toml")
    try:
        assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        f.run(0.3)
        assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
    finally:
        f.close()
    [path] = tmp_path.glob("*/*.ulg")
    names = {d.name for d in ULog(str(path)).data_list}
    assert "ppc_internals" in names and not names & {f.name for f in POSITION_FORMATS}
