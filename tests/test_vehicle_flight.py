"""The vehicle's position modes and flight commands, in memory: the vehicle
and the 6-DOF quadrotor SITL (configs/quad_x_ppc.toml) exchange their real
datagrams without sockets, a pymavlink codec is the ground station. Each
command is answered by exactly one COMMAND_ACK; what it started is checked
on the SITL's true state. The rig (paper Case 1) refuses them all, saying why.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot import modes
from ppc_mav.autopilot.vehicle import Vehicle
from ppc_mav.config import load_scenario
from ppc_mav.mavlink.codec import Codec
from sitl.server import Sitl

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
NAN = math.nan
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
POS_ONLY = 0b0000_1101_1111_1000  # SET_POSITION_TARGET type_mask: position only (velocity, accel, yaw, rate ignored)
POS_YAW = 0b0000_1001_1111_1000  # position and yaw
VEL_ONLY = 0b0000_1101_1100_0111  # velocity only


class Flight:
    """A vehicle and its SITL in one process, the datagrams handed over in memory."""

    def __init__(self, config="quad_x_ppc.toml"):
        s = load_scenario(CONFIGS / config)
        self.v = Vehicle(s, s.autopilot)
        self.sim = Sitl(s, s.sitl, 0, 0, s.autopilot.system_id)
        self.gcs = Codec(255, 190)
        self.inbox: list = []
        self.stream = None  # a message sent at 20 Hz of simulation time while running
        self.run(0.2)

    def close(self):
        self.sim.close()

    def _collect(self, out):
        for link, data in out:
            if link == "gcs":
                self.inbox += self.gcs.parse_datagram(data)

    def run(self, seconds: float, until=None) -> bool:
        for k in range(int(round(seconds * 1000))):
            if self.stream is not None and k % 50 == 0:
                self.send(self.stream())
            self.v.on_sim_datagram(self.sim.state_datagram(), 0.0)
            out = self.v.take_outgoing()
            self._collect(out)
            self.sim.advance(self.sim.actuator_in([d for link, d in out if link == "sim"][-1], self.sim.t_us()))
            if until is not None and k % 10 == 0 and until(self):
                return True
        return until is None

    def send(self, msg):
        self.v.on_ground_datagram("gcs", self.gcs.encode(msg), 0.0)
        self._collect(self.v.take_outgoing())

    def command(self, cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.gcs.mav.command_long_encode(self.v.sysid, 1, cmd, 0, *p))
        acks = self.take("COMMAND_ACK")
        assert [a.command for a in acks] == [cmd], acks  # exactly one answer, to this command
        return acks[0].result

    def command_int(self, cmd, frame, params, x, y, z):
        self.send(self.gcs.mav.command_int_encode(self.v.sysid, 1, frame, cmd, 0, 0, *params, x, y, z))
        acks = self.take("COMMAND_ACK")
        assert [a.command for a in acks] == [cmd], acks
        return acks[0].result

    def set_mode(self, name):
        return self.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, *modes.decode(modes.MODES[name]))

    def set_param(self, name, value, param_type=M.MAV_PARAM_TYPE_REAL32):
        self.send(self.gcs.mav.param_set_encode(self.v.sysid, 1, name.encode(), value, param_type))
        (echo,) = self.take("PARAM_VALUE")
        assert echo.param_id == name and echo.param_value == value and not self.take("PARAM_ERROR")

    def position_ok(self) -> bool:
        """What a PX4 user waits for before a takeoff (MAVSDK's health: global
        position and home ok): SYS_STATUS says GPS and position control healthy,
        and HOME_POSITION has come."""
        bits = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        status = [m for m in self.inbox if m.get_type() == "SYS_STATUS"]
        home = any(m.get_type() == "HOME_POSITION" for m in self.inbox)
        return home and bool(status) and status[-1].onboard_control_sensors_health & bits == bits

    def wait_for_position(self, seconds=15.0):
        assert self.run(seconds, until=Flight.position_ok), "no valid position"

    def take(self, kind):
        got = [m for m in self.inbox if m.get_type() == kind]
        self.inbox = [m for m in self.inbox if m.get_type() != kind]
        return got

    def texts(self):
        return [m.text for m in self.take("STATUSTEXT")]

    @property
    def z(self):
        return float(self.v.position[2])

    def ppc_held(self):
        return self.v.active == "ppc" and self.v.counters["controller_fault"] == 0


@pytest.fixture
def quad():
    """The quadrotor, waited on as a PX4 user waits: its position valid and home set.
    EKF2_REQ_GPS_H is set to 1 s first (a PX4 user may shorten the GNSS wait too);
    the refusals before the wait are tested with PX4's 10 s."""
    f = Flight()
    f.set_param("EKF2_REQ_GPS_H", 1.0)
    f.wait_for_position()
    yield f
    f.close()


def test_takeoff_hold_land_and_disarm_on_the_quadrotor(quad):
    f = quad
    assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert f.command(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == M.MAV_RESULT_ACCEPTED
    assert f.v.mode == modes.MODES["AUTO.TAKEOFF"]
    # PX4: the takeoff climbs to MIS_TAKEOFF_ALT (2.5 m), then holds there in AUTO.LOITER
    assert f.run(8.0, until=lambda f: f.v.mode == modes.MODES["AUTO.LOITER"])
    f.run(3.0)
    assert abs(-f.z - f.v.params["MIS_TAKEOFF_ALT"]) < 0.1 and abs(f.v.velocity[2]) < 0.1
    assert math.hypot(*f.v.position[:2]) < 0.1  # straight up
    assert "Mode AUTO.TAKEOFF -> AUTO.LOITER" in f.texts()
    assert f.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    assert f.run(15.0, until=lambda f: not f.v.armed)  # lands, then COM_DISARM_LAND (2 s) disarms
    assert f.z > -0.05 and "Landing detected, disarming" in f.texts()
    assert f.v.counters["auto_disarm:landed"] == 1 and f.v.counters["controller_fault"] == 0


def test_a_takeoff_altitude_below_mis_takeoff_alt_is_raised_to_it_as_px4_does(quad):
    # MAVProxy's ``takeoff 5`` sends param7 = 5, an altitude AMSL far below home (488 m): PX4
    # takes off to MIS_TAKEOFF_ALT above home and says so, instead of refusing
    f = quad
    f.run(12.0, until=lambda f: f.v.position_state.estimator.local.xy_valid)  # PX4's GNSS check
    assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert f.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == M.MAV_RESULT_ACCEPTED
    assert "Using minimum takeoff altitude: 2.50 m" in f.texts()
    assert f.run(8.0, until=lambda f: f.v.mode == modes.MODES["AUTO.LOITER"])
    f.run(2.0)
    assert abs(-f.z - 2.5) < 0.1 and f.ppc_held()


def test_an_arming_on_the_ground_is_not_ended_by_the_land_detector_before_a_takeoff(quad):
    # PX4 disarms on "landed" (COM_DISARM_LAND) only after a takeoff since the arming: a person who
    # arms in MAVProxy and then types the takeoff needs more than 2 s
    f = quad
    f.run(12.0, until=lambda f: f.v.position_state.estimator.local.xy_valid)  # PX4's GNSS check
    assert f.set_mode("AUTO.LOITER") == M.MAV_RESULT_ACCEPTED
    assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    f.run(5.0)
    assert f.v.armed and f.v.position_loop.detected.landed and f.z > -0.05
    assert f.v.counters["auto_disarm:landed"] == 0
    assert f.command(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == M.MAV_RESULT_ACCEPTED
    assert f.run(8.0, until=lambda f: f.v.mode == modes.MODES["AUTO.LOITER"])
    assert f.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    assert f.run(15.0, until=lambda f: not f.v.armed)  # after the takeoff, landing disarms as before
    assert f.v.counters["auto_disarm:landed"] == 1


def test_offboard_position_targets_fly_and_their_loss_holds_position(quad):
    f = quad
    target = (1.0, -0.5, -1.5)
    f.stream = lambda: f.gcs.mav.set_position_target_local_ned_encode(
        0, f.v.sysid, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY, *target, 0, 0, 0, 0, 0, 0, 0.0, 0.0
    )
    f.run(0.3)
    sp = f.v.ground.trajectory_setpoint
    assert sp.position_ned_m == target and all(math.isnan(v) for v in sp.velocity_ned_m_s + sp.acceleration_ned_m_s2)
    assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert f.set_mode("OFFBOARD") == M.MAV_RESULT_ACCEPTED
    f.run(6.0)
    assert math.dist(f.v.position, target) < 0.15, f.v.position
    assert f.ppc_held()
    f.stream = None  # the setpoints stop: COM_OF_LOSS_T later, HOLD holds where the vehicle is
    f.run(f.v.params["COM_OF_LOSS_T"] + 0.1)
    assert f.v.mode == modes.MODES["AUTO.LOITER"]
    assert "Failsafe: offboard setpoints lost, HOLD" in f.texts()
    held = f.v.position.copy()
    f.run(3.0)
    assert math.dist(f.v.position, held) < 0.3 and math.dist(f.v.position, target) < 0.3
    assert f.ppc_held()


def test_an_offboard_yaw_step_turns_at_mpc_yawrauto_max_inside_the_funnel(quad):
    """MAVSDK's offboard_position_ned.py turns 90 deg in one setpoint. Asked in one
    step, the paper's yaw error left its funnel at once (PPC fault, then the baseline
    lost the vehicle); slewed at MPC_YAWRAUTO_MAX the PPC law turns it."""
    f = quad
    target = [(0.0, 0.0, -1.5), 0.0]
    f.stream = lambda: f.gcs.mav.set_position_target_local_ned_encode(
        0, f.v.sysid, 1, M.MAV_FRAME_LOCAL_NED, POS_YAW, *target[0], 0, 0, 0, 0, 0, 0, target[1], 0.0
    )
    f.run(0.3)
    assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert f.set_mode("OFFBOARD") == M.MAV_RESULT_ACCEPTED
    f.run(4.0)
    target[1] = math.pi / 2
    yaws = []
    f.run(3.0, until=lambda f: yaws.append(float(f.v.euler[2])) and False)
    rate = math.radians(f.v.params["MPC_YAWRAUTO_MAX"])
    assert max(abs(b - a) for a, b in zip(yaws, yaws[1:])) <= 1.2 * rate * 0.01  # sampled every 10 steps
    assert abs(yaws[-1] - math.pi / 2) < math.radians(1.0) and math.dist(f.v.position, target[0]) < 0.1
    assert f.ppc_held(), f.texts()


def test_position_targets_honour_type_mask_and_frames(quad):
    f = quad
    mav = f.gcs.mav
    f.send(
        mav.set_position_target_local_ned_encode(
            0, f.v.sysid, 1, M.MAV_FRAME_BODY_NED, VEL_ONLY, 9, 9, 9, 1.0, 0.0, -0.5, 0, 0, 0, 0.0, 0.0
        )
    )
    sp = f.v.ground.trajectory_setpoint
    yaw = f.v.local_position.heading_rad
    assert all(math.isnan(v) for v in sp.position_ned_m)
    assert sp.velocity_ned_m_s == pytest.approx((math.cos(yaw), math.sin(yaw), -0.5), abs=1e-6)  # body: rotated by yaw
    here = f.v.local_position.position_ned_m
    f.send(
        mav.set_position_target_local_ned_encode(
            0, f.v.sysid, 1, M.MAV_FRAME_LOCAL_OFFSET_NED, POS_YAW, 1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0.5, 0.0
        )
    )
    sp = f.v.ground.trajectory_setpoint
    assert sp.position_ned_m == pytest.approx((here[0] + 1.0, here[1] + 2.0, here[2] - 3.0)) and sp.yaw_rad == 0.5
    nav = f.v.position_loop.nav
    lat, lon = nav.projection.reproject(3.0, 4.0)
    f.send(
        mav.set_position_target_global_int_encode(
            0,
            f.v.sysid,
            1,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            POS_ONLY,
            round(lat * 1e7),
            round(lon * 1e7),
            2.0,
            0,
            0,
            0,
            0,
            0,
            0,
            0.0,
            0.0,
        )
    )
    sp = f.v.ground.trajectory_setpoint
    assert sp.position_ned_m == pytest.approx((3.0, 4.0, -2.0), abs=0.02)
    before = f.v.counters["setpoint_rejected:empty"]
    f.send(
        mav.set_position_target_local_ned_encode(
            0, f.v.sysid, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_1101_1111_1111, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0.0, 0.0
        )
    )
    assert f.v.counters["setpoint_rejected:empty"] == before + 1  # all ignored: controls nothing, refused
    f.send(
        mav.set_position_target_local_ned_encode(
            0, f.v.sysid, 1, M.MAV_FRAME_GLOBAL, POS_ONLY, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0.0, 0.0
        )
    )
    assert f.v.counters["setpoint_rejected:frame"] == 1
    f.send(
        mav.set_position_target_local_ned_encode(0, f.v.sysid, 1, 1, POS_ONLY, math.inf, 0, -1, 0, 0, 0, 0, 0, 0, 0, 0)
    )
    assert (
        f.v.counters["setpoint_rejected:not_finite"] == 1
        and f.v.ground.trajectory_setpoint.position_ned_m[0] != math.inf
    )


def test_the_commands_each_answer_once_and_correctly(quad):
    f = quad
    assert f.command(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_DENIED  # no mission uploaded
    assert "mission start refused: no mission uploaded" in f.texts()
    assert f.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0, -1) == M.MAV_RESULT_ACCEPTED
    assert f.v.position_loop.nav.cruise_m_s == 3.0
    assert f.command(M.MAV_CMD_DO_CHANGE_SPEED, 2, 1.0, -1) == M.MAV_RESULT_DENIED  # climb speed: not ours to change
    assert f.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, -2.0, -1) == M.MAV_RESULT_ACCEPTED
    assert f.v.position_loop.nav.cruise_m_s == f.v.params["MPC_XY_CRUISE"]
    nav = f.v.position_loop.nav
    lat, lon = nav.projection.reproject(5.0, -2.0)
    # COMMAND_INT carries degE7 (COMMAND_LONG's float32 degrees are good to about 0.5 m only)
    home = (0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), nav.projection.alt0_m + 1.0)
    assert f.command_int(M.MAV_CMD_DO_SET_HOME, M.MAV_FRAME_GLOBAL, home[:4], *home[4:]) == M.MAV_RESULT_ACCEPTED
    assert f.v.commander.home.position_ned_m == pytest.approx((5.0, -2.0, -1.0), abs=0.02)
    assert nav.home is f.v.commander.home
    assert f.command(M.MAV_CMD_DO_SET_HOME, 1) == M.MAV_RESULT_ACCEPTED  # here
    assert f.v.commander.home.position_ned_m == pytest.approx(f.v.local_position.position_ned_m)
    # a reposition without the change-mode flag outside HOLD is refused; with it, HOLD flies there
    assert f.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, lat, lon, NAN) == M.MAV_RESULT_DENIED
    assert f.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, lat, lon, NAN) == M.MAV_RESULT_ACCEPTED
    assert f.v.mode == modes.MODES["AUTO.LOITER"]
    assert f.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    assert f.v.mode == modes.MODES["AUTO.RTL"]
    for name in ("POSCTL", "ALTCTL", "AUTO.LAND", "AUTO.TAKEOFF"):
        assert f.set_mode(name) == M.MAV_RESULT_ACCEPTED and f.v.mode == modes.MODES[name]
    # PX4's encoding: main mode in byte 2, sub mode in byte 3
    assert modes.MODES["POSCTL"] == 3 << 16 and modes.MODES["AUTO.RTL"] == (4 << 16 | 5 << 24)


def test_posctl_holds_position_and_altctl_holds_altitude(quad):
    f = quad
    f.stream = lambda: f.gcs.mav.set_position_target_local_ned_encode(
        0, f.v.sysid, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY, 0.0, 0.0, -2.0, 0, 0, 0, 0, 0, 0, 0.0, 0.0
    )
    f.run(0.2)
    f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert f.set_mode("OFFBOARD") == M.MAV_RESULT_ACCEPTED
    f.run(4.0)
    assert f.set_mode("POSCTL") == M.MAV_RESULT_ACCEPTED
    f.stream = None
    held = f.v.position.copy()
    f.run(2.0)
    assert math.dist(f.v.position, held) < 0.25
    assert f.set_mode("ALTCTL") == M.MAV_RESULT_ACCEPTED
    z = f.z
    f.run(2.0)
    assert abs(f.z - z) < 0.15 and f.ppc_held()


def test_a_mission_uploaded_is_flown_by_mission_start(quad):
    f = quad
    nav = f.v.position_loop.nav
    items = [
        (M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 2.0),
        (M.MAV_CMD_NAV_WAYPOINT, 2.0, 0.0, 2.0),
        (M.MAV_CMD_NAV_LAND, 2.0, 0.0, 0.0),
    ]
    f.send(f.gcs.mav.mission_count_encode(f.v.sysid, 1, len(items), M.MAV_MISSION_TYPE_MISSION))
    for seq, (cmd, north, east, alt) in enumerate(items):
        assert [r.seq for r in f.take("MISSION_REQUEST_INT")] == [seq]
        lat, lon = nav.projection.reproject(north, east)
        radius = 0.3 if cmd == M.MAV_CMD_NAV_WAYPOINT else 0.0
        f.send(
            f.gcs.mav.mission_item_int_encode(
                f.v.sysid,
                1,
                seq,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                cmd,
                0,
                1,
                0,
                radius,
                0,
                NAN,
                round(lat * 1e7),
                round(lon * 1e7),
                alt,
                M.MAV_MISSION_TYPE_MISSION,
            )
        )
    assert [a.type for a in f.take("MISSION_ACK")] == [M.MAV_MISSION_ACCEPTED] and len(nav.mission) == 3
    assert f.command(M.MAV_CMD_MISSION_START, 0, 2) == M.MAV_RESULT_ACCEPTED  # PX4: starts and arms
    assert f.v.armed and f.v.mode == modes.MODES["AUTO.MISSION"]
    assert f.run(25.0, until=lambda f: not f.v.armed)  # takeoff, waypoint, land, auto-disarm
    reached = [m.seq for m in f.take("MISSION_ITEM_REACHED")]
    assert reached[:2] == [0, 1] and math.hypot(f.v.position[0] - 2.0, f.v.position[1]) < 0.5
    assert f.v.counters["controller_fault"] == 0


def test_the_rig_refuses_position_modes_and_commands_and_says_why():
    f = Flight("paper_case1_inverse_law.toml")
    try:
        assert f.v.position_loop is None and f.v.local_position is None
        for cmd, params in (
            (M.MAV_CMD_NAV_TAKEOFF, [NAN] * 7),
            (M.MAV_CMD_NAV_LAND, []),
            (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, []),
            (M.MAV_CMD_DO_REPOSITION, [-1, 1, 0, NAN, 47.4, 8.5, 500.0]),
            (M.MAV_CMD_MISSION_START, [0, 0]),
            (M.MAV_CMD_DO_CHANGE_SPEED, [1, 3.0, -1]),
            (M.MAV_CMD_DO_SET_HOME, [1]),
        ):
            assert f.command(cmd, *params) == M.MAV_RESULT_DENIED, cmd
            assert any("rig flies attitude only" in t for t in f.texts()), cmd
        for name in ("POSCTL", "ALTCTL", "AUTO.TAKEOFF", "AUTO.RTL", "AUTO.LAND"):
            assert f.set_mode(name) == M.MAV_RESULT_DENIED
            assert f"{name} refused: the rig flies attitude only" in f.texts()
        f.send(
            f.gcs.mav.set_position_target_local_ned_encode(
                0, f.v.sysid, 1, 1, POS_ONLY, 1, 1, -1, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        assert f.v.counters["setpoint_rejected:no_position"] == 1
        # the paper's reference flight: AUTO.MISSION with no mission uploaded flies the scenario's reference
        assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert f.set_mode("AUTO.MISSION") == M.MAV_RESULT_ACCEPTED
        f.run(1.0)
        t0 = f.v.reference.mission_t0
        assert f.v.ref == pytest.approx(f.v.reference.mission.derivatives2(f.v.t - t0)) and f.ppc_held()
    finally:
        f.close()


def test_no_takeoff_before_a_valid_position_as_px4():
    """PX4's commander before EKF2_REQ_GPS_H (10 s) of good GNSS: armed, the
    position modes and commands are TEMPORARILY_REJECTED with the reason and
    "Switching to X is currently not available"; disarmed, the mode change is
    allowed and the arming refused in it. The paper's reference flight
    (AUTO.MISSION, no mission) needs no position. Once valid, it flies."""
    f = Flight()
    try:
        lpos = f.v.local_position
        assert lpos is not None and lpos.z_valid and not lpos.xy_valid
        assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED  # STABILIZED needs none
        f.texts()
        rejected = M.MAV_RESULT_TEMPORARILY_REJECTED
        assert f.command(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == rejected
        assert f.texts() == ["No valid local position estimate", "Switching to Takeoff is currently not available"]
        for name, spoken, why in (
            ("POSCTL", "Position", "No valid local position estimate"),
            ("AUTO.LAND", "Land", "No valid local position estimate"),
            ("AUTO.LOITER", "Hold", "No valid local position estimate"),
            ("AUTO.RTL", "Return", "No valid local position estimate"),
        ):
            assert f.set_mode(name) == rejected, name
            assert f.texts() == [why, f"Switching to {spoken} is currently not available"]
        assert f.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == rejected and f.v.mode == modes.MODES["STABILIZED"]
        assert f.texts() == ["No valid local position estimate", "Switching to Return is currently not available"]
        assert f.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, 47.3978, 8.5456, NAN) == rejected
        assert f.texts() == ["No valid global position estimate", "Switching to Hold is currently not available"]
        f.stream = lambda: f.gcs.mav.set_position_target_local_ned_encode(
            0, f.v.sysid, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY, 0.0, 0.0, -2.0, 0, 0, 0, 0, 0, 0, 0.0, 0.0
        )
        f.run(0.3)
        assert f.set_mode("OFFBOARD") == rejected
        assert f.texts() == ["No valid local position estimate", "Switching to Offboard is currently not available"]
        f.stream = None
        # the paper's reference flight flies attitudes: it needs no position
        assert f.set_mode("AUTO.MISSION") == M.MAV_RESULT_ACCEPTED
        f.run(0.5)
        assert f.ppc_held() and f.v.ref == pytest.approx(
            f.v.reference.mission.derivatives2(f.v.t - f.v.reference.mission_t0)
        )
        assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
        # disarmed, PX4 allows the mode change; the arming in it is refused
        assert f.command(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == M.MAV_RESULT_ACCEPTED
        assert f.v.mode == modes.MODES["AUTO.TAKEOFF"]
        f.texts()
        assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == rejected and not f.v.armed
        assert f.texts() == ["PreArm: No valid local position estimate"]
        assert abs(f.z) < 0.01 and f.v.t < 10.0
        f.wait_for_position()  # as a PX4 user waits
        assert f.v.t >= f.v.params["EKF2_REQ_GPS_H"]
        assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert f.run(6.0, until=lambda f: -f.z > 1.0) and f.v.mode == modes.MODES["AUTO.TAKEOFF"]
    finally:
        f.close()


def test_the_gnss_checks_are_set_from_the_ground_and_applied():
    f = Flight()
    try:
        f.set_param("EKF2_REQ_GPS_H", 1.0)
        # valid after 1 s of good GNSS (fixes at 10 Hz from the start), not PX4's default 10 s
        assert f.run(3.0, until=lambda f: f.v.local_position.xy_valid) and f.v.t <= 1.2
        f.wait_for_position()  # and the ground is told so
        f.send(f.gcs.mav.param_set_encode(f.v.sysid, 1, b"EKF2_REQ_NSATS", 13, M.MAV_PARAM_TYPE_INT32))
        assert [e.error for e in f.take("PARAM_ERROR")] == [M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE]  # PX4's 4-12
    finally:
        f.close()


def test_the_frd_and_flu_frames_are_refused_as_px4_refuses_them(quad):
    """PX4's mavlink_receiver takes SET_POSITION_TARGET_LOCAL_NED in LOCAL_NED and
    BODY_NED only; BODY_FRD (12), LOCAL_FRD (20) and LOCAL_FLU (21) are dropped with
    "coordinate frame N unsupported". A stream of them is no stream: OFFBOARD is refused."""
    f = quad
    mav = f.gcs.mav
    before = f.v.ground.trajectory_setpoint
    for n, frame in enumerate((M.MAV_FRAME_BODY_FRD, M.MAV_FRAME_LOCAL_FRD, M.MAV_FRAME_LOCAL_FLU), start=1):
        f.send(
            mav.set_position_target_local_ned_encode(0, f.v.sysid, 1, frame, VEL_ONLY, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0)
        )
        assert f.v.counters["setpoint_rejected:frame"] == n
        assert f.v.ground.trajectory_setpoint is before  # nothing of it was taken
        f.run(1.0)  # the warning is said at most once a second per kind
    assert [t for t in f.texts() if "frame" in t] == [
        "SET_POSITION_TARGET_LOCAL_NED frame 12 unsupported",
        "SET_POSITION_TARGET_LOCAL_NED frame 20 unsupported",
        "SET_POSITION_TARGET_LOCAL_NED frame 21 unsupported",
    ]
    f.stream = lambda: mav.set_position_target_local_ned_encode(
        0, f.v.sysid, 1, M.MAV_FRAME_BODY_FRD, VEL_ONLY, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0
    )
    f.run(1.0)
    assert f.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert f.set_mode("OFFBOARD") == M.MAV_RESULT_DENIED and f.v.mode == modes.MODES["STABILIZED"]


def test_mission_start_before_a_valid_position_is_refused_at_its_arming():
    """PX4's MISSION_START switches to AUTO.MISSION and arms; with a mission uploaded and
    no position yet the arming fails: TEMPORARILY_REJECTED, the PreArm reason, then
    "Switching to Mission is currently not available"; nothing armed."""
    f = Flight()
    try:
        item = f.gcs.mav.mission_item_int_encode
        f.send(f.gcs.mav.mission_count_encode(f.v.sysid, 1, 1, M.MAV_MISSION_TYPE_MISSION))
        assert [r.seq for r in f.take("MISSION_REQUEST_INT")] == [0]
        f.send(item(f.v.sysid, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, 0, 1,
                    0, 0, 0, NAN, 0, 0, 2.0, M.MAV_MISSION_TYPE_MISSION))  # fmt: skip
        assert [a.type for a in f.take("MISSION_ACK")] == [M.MAV_MISSION_ACCEPTED]
        f.texts()
        assert f.command(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED
        assert f.texts() == [
            "Mode STABILIZED -> AUTO.MISSION",  # PX4: the mode change is allowed disarmed, the arming is not
            "PreArm: No valid local position estimate",
            "Switching to Mission is currently not available",
        ]
        assert not f.v.armed and abs(f.z) < 0.01
    finally:
        f.close()
