"""Every handler of the autopilot, driven by a plain pymavlink script over real
UDP against the real pair of processes (real time, lockstep)."""

from __future__ import annotations

import math
import struct
import time

import pytest
from pymavlink import mavutil

from ppc_mav.autopilot import modes

from .pair import answer, command, drain, wait_for

M = mavutil.mavlink
pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def gcs(ground):
    return ground


def heartbeat(gcs, cond=lambda m: True, timeout=3.0):
    return wait_for(gcs, "HEARTBEAT", timeout, lambda m: m.get_srcComponent() == 1 and cond(m))


def test_identity_is_a_px4_quadrotor(pair, gcs):
    hb = heartbeat(gcs)
    assert hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.get_srcSystem() == pair.sysid and hb.get_srcComponent() == 1
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == modes.MODES["STABILIZED"]
    # pymavlink's own PX4 decoding names the mode
    assert gcs.flightmode == "STABILIZED"


def test_heartbeat_rate_is_one_hz(gcs):
    heartbeat(gcs)
    t0 = time.monotonic()
    n = 0
    while time.monotonic() - t0 < 3.05:
        if heartbeat(gcs, timeout=1.5) is not None:
            n += 1
    assert 2 <= n <= 4


def test_sys_status_and_extended_state(gcs):
    s = wait_for(gcs, "SYS_STATUS")
    assert s.onboard_control_sensors_present & M.MAV_SYS_STATUS_PREARM_CHECK
    assert s.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    assert s.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    e = wait_for(gcs, "EXTENDED_SYS_STATE")
    assert e.landed_state == M.MAV_LANDED_STATE_ON_GROUND


def test_arm_and_disarm_get_exactly_one_ack_each(gcs):
    acks = command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED]
    assert heartbeat(gcs, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) is not None
    acks = command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED]
    assert heartbeat(gcs, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) is not None


def test_set_mode_command_tolerates_nan_and_heartbeat_follows(gcs):
    nan = math.nan
    acks = command(
        gcs,
        M.MAV_CMD_DO_SET_MODE,
        M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        modes.AUTO,
        modes.AUTO_LOITER,
        nan,
        nan,
        nan,
        nan,
    )
    assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED]
    assert heartbeat(gcs, lambda m: m.custom_mode == modes.MODES["AUTO.LOITER"]) is not None
    acks = command(gcs, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.STABILIZED)
    assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED]


def test_set_mode_message_changes_mode(gcs):
    gcs.mav.set_mode_send(gcs.target_system, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.MODES["AUTO.LOITER"])
    assert heartbeat(gcs, lambda m: m.custom_mode == modes.MODES["AUTO.LOITER"]) is not None
    gcs.mav.set_mode_send(gcs.target_system, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.MODES["STABILIZED"])
    assert heartbeat(gcs, lambda m: m.custom_mode == modes.MODES["STABILIZED"]) is not None


def test_unknown_mode_and_unknown_command_are_refused(gcs):
    acks = command(gcs, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.ACRO)
    assert [a.result for a in acks] == [M.MAV_RESULT_DENIED]
    acks = command(gcs, M.MAV_CMD_DO_SET_SERVO, 1, 1500)
    assert [a.result for a in acks] == [M.MAV_RESULT_UNSUPPORTED]


def test_the_rig_refuses_position_modes_and_takeoff_saying_why(gcs):
    """The rig (the paper's attitude model) cannot translate: ALTCTL and a takeoff are DENIED, with the reason."""
    acks, texts = answer(gcs, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.ALTCTL)
    assert acks == [M.MAV_RESULT_DENIED] and "ALTCTL refused: the rig flies attitude only" in texts
    acks, texts = answer(gcs, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    assert acks == [M.MAV_RESULT_DENIED] and "takeoff refused: the rig flies attitude only" in texts


def send_setpoint(gcs, roll=0.0, pitch=0.0, yaw=0.0, mask=0b00000111, thrust=0.5):
    from sitl.frames import euler_to_quat

    gcs.mav.set_attitude_target_send(
        0,
        gcs.target_system,
        gcs.target_component,
        mask,
        [float(v) for v in euler_to_quat(roll, pitch, yaw)],
        0,
        0,
        0,
        thrust,
    )


def test_offboard_needs_a_running_stream_then_follows_it(gcs):
    acks = command(gcs, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.OFFBOARD)
    assert [a.result for a in acks] == [M.MAV_RESULT_DENIED]
    assert command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED
    for _ in range(40):  # 20 Hz for 2 s: OFFBOARD wants 1 s of stream on the sim clock, which may run slow
        send_setpoint(gcs, roll=0.1)
        time.sleep(0.05)
        drain(gcs)  # read while streaming: a socket buffer left full drops the mode change's ACK
    acks = command(gcs, M.MAV_CMD_DO_SET_MODE, 129, modes.OFFBOARD, timeout=1.0)
    assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED]
    assert heartbeat(gcs, lambda m: m.custom_mode == 393216) is not None
    t_end = time.monotonic() + 2.0
    target = None
    while time.monotonic() < t_end:
        send_setpoint(gcs, roll=0.1)
        target = wait_for(gcs, "ATTITUDE_TARGET", 0.05) or target
    assert target is not None
    roll_target = math.atan2(
        2 * (target.q[0] * target.q[1] + target.q[2] * target.q[3]), 1 - 2 * (target.q[1] ** 2 + target.q[2] ** 2)
    )
    assert abs(roll_target - 0.1) < 0.01  # the filtered reference has settled on the setpoint
    att = wait_for(gcs, "ATTITUDE")
    assert abs(att.roll - 0.1) < 0.05
    # stop streaming: after COM_OF_LOSS_T (1 s) the vehicle holds
    assert heartbeat(gcs, lambda m: m.custom_mode == modes.MODES["AUTO.LOITER"], timeout=4.0) is not None
    command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    command(gcs, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.STABILIZED)


def params(gcs, timeout=5.0):
    gcs.mav.param_request_list_send(gcs.target_system, gcs.target_component)
    got = {}
    count = None
    end = time.monotonic() + timeout
    while time.monotonic() < end and (count is None or len(got) < count):
        m = wait_for(gcs, "PARAM_VALUE", 0.5)
        if m is not None:
            got[m.param_id] = m
            count = m.param_count
    return got, count


def test_parameter_list_read_and_set(gcs):
    got, count = params(gcs)
    assert count == len(got) and count > 50
    assert {"PPC_K1_R", "PPC_K2_Y", "PPC_RHO0_P", "PPC_OBS_GAM_Y", "PPC_SAT_UB", "COM_OF_LOSS_T"} <= set(got)
    assert all(len(name) <= 16 for name in got)
    # read by name and by index
    gcs.mav.param_request_read_send(gcs.target_system, gcs.target_component, b"PPC_K1_R", -1)
    m = wait_for(gcs, "PARAM_VALUE", 2.0, lambda m: m.param_id == "PPC_K1_R")
    assert m is not None and abs(m.param_value - 60.0) < 1e-4
    gcs.mav.param_request_read_send(gcs.target_system, gcs.target_component, b"", m.param_index)
    assert wait_for(gcs, "PARAM_VALUE", 2.0, lambda x: x.param_index == m.param_index).param_id == "PPC_K1_R"
    # set: answered with PARAM_VALUE holding the new value
    gcs.mav.param_set_send(gcs.target_system, gcs.target_component, b"PPC_K1_R", 55.0, M.MAV_PARAM_TYPE_REAL32)
    m = wait_for(gcs, "PARAM_VALUE", 2.0, lambda m: m.param_id == "PPC_K1_R")
    assert abs(m.param_value - 55.0) < 1e-4
    # a refused set (negative gain) is answered with the unchanged value
    gcs.mav.param_set_send(gcs.target_system, gcs.target_component, b"PPC_K1_R", -1.0, M.MAV_PARAM_TYPE_REAL32)
    m = wait_for(gcs, "PARAM_VALUE", 2.0, lambda m: m.param_id == "PPC_K1_R")
    assert abs(m.param_value - 55.0) < 1e-4
    gcs.mav.param_set_send(gcs.target_system, gcs.target_component, b"PPC_K1_R", 60.0, M.MAV_PARAM_TYPE_REAL32)


def test_int_parameters_use_px4_bytewise_encoding(gcs):
    gcs.mav.param_request_read_send(gcs.target_system, gcs.target_component, b"PPC_OBS_A", -1)
    m = wait_for(gcs, "PARAM_VALUE", 2.0, lambda m: m.param_id == "PPC_OBS_A")
    assert m.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 9


def test_message_interval_and_requests(gcs):
    acks = command(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 100000)  # 10 Hz
    assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED]
    time.sleep(0.3)
    t0 = time.monotonic()
    n = 0
    while time.monotonic() - t0 < 2.0:
        if wait_for(gcs, "ATTITUDE", 0.2) is not None:
            n += 1
    assert 14 <= n <= 26
    command(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0)  # back to default
    acks = command(gcs, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED]
    v = wait_for(gcs, "AUTOPILOT_VERSION", 2.0)
    assert v.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert v.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert not v.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP  # not offered, so not claimed
    assert command(gcs, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)[0].result == M.MAV_RESULT_ACCEPTED
    # the rig has no GNSS, so no home with coordinates: not ACCEPTED, and no HOME_POSITION
    assert command(gcs, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)[0].result == M.MAV_RESULT_FAILED
    assert command(gcs, M.MAV_CMD_GET_HOME_POSITION)[0].result == M.MAV_RESULT_FAILED
    assert wait_for(gcs, "HOME_POSITION", 1.0) is None
    assert command(gcs, M.MAV_CMD_REQUEST_MESSAGE, 9999)[0].result == M.MAV_RESULT_UNSUPPORTED


def test_timesync_and_ftp_nak(gcs):
    gcs.mav.timesync_send(0, 123456789)
    ts = wait_for(gcs, "TIMESYNC", 2.0, lambda m: m.ts1 == 123456789)
    assert ts is not None and ts.tc1 > 0
    payload = [0] * 251
    payload[0], payload[3] = 7, 3  # seq 7, OpenFileRO
    gcs.mav.file_transfer_protocol_send(0, gcs.target_system, gcs.target_component, payload)
    nak = wait_for(gcs, "FILE_TRANSFER_PROTOCOL", 2.0)
    assert nak is not None and nak.payload[3] == 129 and nak.payload[5] == 3
    assert nak.payload[0] | nak.payload[1] << 8 == 8


def test_controller_internals_and_ground_truth_are_streamed(gcs):
    internals = wait_for(gcs, "DEBUG_FLOAT_ARRAY", 2.0, lambda m: m.name == "PPC")
    truth = wait_for(gcs, "DEBUG_FLOAT_ARRAY", 2.0, lambda m: m.name == "TRUTH")
    assert internals is not None and truth is not None
    assert truth.get_srcComponent() == 200
    assert wait_for(gcs, "NAMED_VALUE_FLOAT", 2.0, lambda m: m.name == "PPC_ACTIVE") is not None
