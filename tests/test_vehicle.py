"""The vehicle state machine in memory (sans-I/O): bad input, failsafes,
parameter refusals. The same behaviour over real sockets is in tests/e2e."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot import modes
from ppc_mav.autopilot.vehicle import Vehicle
from ppc_mav.config import load_scenario
from ppc_mav.mavlink.codec import Codec
from ppc_mav.mavlink.fastcodec import LockstepCodec
from sitl.dynamics.frames import euler_to_quat

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


class Harness:
    def __init__(self, **autopilot):
        s = load_scenario(CONFIGS / "paper_case1_inverse_law.toml")
        s = dataclasses.replace(s, autopilot=dataclasses.replace(s.autopilot, **autopilot))
        self.v = Vehicle(s, s.autopilot)
        self.gcs = Codec(255, 190)
        self.t = 0.0
        self.inbox = []

    def states(self, seconds):
        for _ in range(int(round(seconds * 1000))):
            self.v.on_sim_state(self.t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
            self.t += 0.001
            self._collect()

    def send(self, msg):
        self.v.on_ground_datagram("gcs", self.gcs.encode(msg), 0.0)
        self._collect()

    def _collect(self):
        for link, data in self.v.take_outgoing():
            if link == "gcs":
                self.inbox += [m for m in self.gcs.parse_datagram(data)]

    def take(self, kind):
        got = [m for m in self.inbox if m.get_type() == kind]
        self.inbox = [m for m in self.inbox if m.get_type() != kind]
        return got

    def texts(self):
        return [m.text for m in self.take("STATUSTEXT")]

    def setpoint(self, q=None, thrust=0.5, mask=7, target=None):
        q = list(euler_to_quat(0.1, 0.0, 0.0)) if q is None else q
        self.send(
            self.gcs.mav.set_attitude_target_encode(
                0, self.v.sysid if target is None else target, 1, mask, q, 0.0, 0.0, 0.0, thrust
            )
        )


def test_param_set_refusals_answer_value_and_error():
    h = Harness()
    h.states(0.01)
    h.send(h.gcs.mav.param_set_encode(h.v.sysid, 1, b"PPC_K1_R", -5.0, M.MAV_PARAM_TYPE_REAL32))
    value = h.take("PARAM_VALUE")
    error = h.take("PARAM_ERROR")
    assert [v.param_value for v in value] == [60.0]  # unchanged, and answered
    assert [e.error for e in error] == [M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE]
    for bad in (math.nan, math.inf):
        h.send(h.gcs.mav.param_set_encode(h.v.sysid, 1, b"PPC_K1_R", bad, M.MAV_PARAM_TYPE_REAL32))
        assert [v.param_value for v in h.take("PARAM_VALUE")] == [60.0]
        assert len(h.take("PARAM_ERROR")) == 1
    h.send(h.gcs.mav.param_set_encode(h.v.sysid, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32))
    assert [e.error for e in h.take("PARAM_ERROR")] == [M.MAV_PARAM_ERROR_DOES_NOT_EXIST]
    assert h.take("PARAM_VALUE") == []
    h.send(h.gcs.mav.param_set_encode(h.v.sysid, 1, b"PPC_K1_R", 1.0, M.MAV_PARAM_TYPE_INT32))  # wrong type
    assert [v.param_value for v in h.take("PARAM_VALUE")] == [60.0]
    assert len(h.take("PARAM_ERROR")) == 1
    h.send(h.gcs.mav.param_set_encode(h.v.sysid, 1, b"MAV_SYS_ID", 7.0, M.MAV_PARAM_TYPE_INT32))
    assert [e.error for e in h.take("PARAM_ERROR")] == [M.MAV_PARAM_ERROR_READ_ONLY]
    assert h.v.params["PPC_K1_R"] == 60.0 and h.v.params["MAV_SYS_ID"] == h.v.sysid


@pytest.mark.parametrize(
    "kind,kwargs",
    [
        ("not_finite", {"q": [math.nan, 0.0, 0.0, 0.0]}),
        ("quaternion", {"q": [0.0, 0.0, 0.0, 0.0]}),
        ("quaternion", {"q": [1.1, 0.0, 0.0, 0.0]}),
        ("thrust", {"thrust": 1.5}),
        ("thrust", {"thrust": -0.1}),
        ("target", {"target": 99}),
    ],
)
def test_bad_setpoints_are_rejected_counted_and_warned_once(kind, kwargs):
    h = Harness()
    h.states(0.01)
    for _ in range(50):
        h.setpoint(**kwargs)
    assert h.v.setpoint is None
    assert h.v.counters[f"setpoint_rejected:{kind}"] == 50
    assert len([t for t in h.texts() if "setpoint" in t]) == 1  # rate-limited


def test_a_nearly_unit_quaternion_is_normalised():
    h = Harness()
    h.states(0.01)
    q = [v * 1.0005 for v in euler_to_quat(0.1, 0.0, 0.0)]
    h.setpoint(q=q)
    assert h.v.setpoint is not None and abs(h.v.setpoint.euler[0] - 0.1) < 1e-6  # float32 on the wire


def enter_offboard(h):
    h.send(h.gcs.mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    for _ in range(21):  # a 20 Hz stream for a second
        h.setpoint()
        h.states(0.05)
    h.send(h.gcs.mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 129, modes.OFFBOARD, 0, 0, 0, 0, 0))
    assert h.v.mode == modes.MODES["OFFBOARD"]


def set_offboard(h):
    h.send(h.gcs.mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 129, modes.OFFBOARD, 0, 0, 0, 0, 0))
    return h.take("COMMAND_ACK")[-1].result


def test_one_fresh_setpoint_enters_offboard_by_default_as_px4s_code_allows():
    h = Harness()
    h.states(0.01)
    h.send(h.gcs.mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert set_offboard(h) == M.MAV_RESULT_DENIED  # no setpoint at all
    h.setpoint()
    h.states(0.6)  # older than one period of the 2 Hz minimum rate
    assert set_offboard(h) == M.MAV_RESULT_DENIED
    h.states(1.5)  # the stale one no longer counts toward the stream's rate
    h.setpoint()
    assert set_offboard(h) == M.MAV_RESULT_ACCEPTED and h.v.mode == modes.MODES["OFFBOARD"]


def test_with_offboard_stream_s_the_stream_must_have_run_that_long():
    h = Harness(offboard_stream_s=1.0)
    h.states(0.01)
    h.send(h.gcs.mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    for _ in range(10):  # 0.5 s of a 20 Hz stream
        h.setpoint()
        h.states(0.05)
    assert set_offboard(h) == M.MAV_RESULT_DENIED
    for _ in range(11):  # now just over 1 s without a gap
        h.setpoint()
        h.states(0.05)
    assert set_offboard(h) == M.MAV_RESULT_ACCEPTED


def test_a_stream_below_two_hz_counts_as_lost():
    h = Harness()
    h.states(0.01)
    enter_offboard(h)
    for _ in range(6):  # 1.5 Hz: each gap (0.67 s) is under COM_OF_LOSS_T, the rate is not
        h.setpoint()
        h.states(0.67)
        if h.v.mode != modes.MODES["OFFBOARD"]:
            break
    assert h.v.mode == modes.MODES["AUTO.LOITER"]
    assert any("offboard setpoints lost" in t for t in h.texts())


def test_setpoint_loss_reacts_within_com_of_loss_t():
    h = Harness()
    h.states(0.01)
    enter_offboard(h)
    stop = h.v.setpoint.t_sim  # the last setpoint
    while h.v.mode == modes.MODES["OFFBOARD"] and h.t - stop < 5.0:
        h.states(0.001)
    elapsed = h.t - stop
    assert elapsed >= 1.0 and elapsed <= 1.002  # COM_OF_LOSS_T = 1 s on the simulation clock


def gcs_heartbeat(h, sysid=255):
    codec = Codec(sysid, 190)
    h.v.on_ground_datagram(
        "gcs", codec.encode(codec.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)), 0.0
    )


@pytest.mark.parametrize("action,expect_mode", [(0, "STABILIZED"), (1, "AUTO.LOITER")])
def test_ground_station_loss(action, expect_mode):
    h = Harness(gcs_loss_action=action)
    h.states(0.01)
    h.states(10.0)  # never heard a ground station: no failsafe
    h.send(h.gcs.mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert h.v.armed and not h.v.gcs_lost
    gcs_heartbeat(h)
    h.states(3.0)
    gcs_heartbeat(h, sysid=42)  # another station's heartbeats keep the link alive too...
    h.states(4.0)
    assert not h.v.gcs_lost
    h.states(2.0)  # ...until none is heard for COM_DL_LOSS_T (5 s)
    assert h.v.gcs_lost and h.v.counters["failsafe:gcs_lost"] == 1
    assert h.v.mode == modes.MODES[expect_mode]
    texts = h.texts()
    assert any("ground station lost" in t for t in texts)
    gcs_heartbeat(h)
    h.states(0.01)
    assert not h.v.gcs_lost and any("regained" in t for t in h.texts())
    assert h.v.mode == modes.MODES[expect_mode]  # recovery does not jump back


def test_autopilot_heartbeats_do_not_count_as_a_ground_station():
    h = Harness(gcs_loss_action=1)
    h.states(0.01)
    codec = Codec(7, 1)
    h.v.on_ground_datagram(
        "gcs", codec.encode(codec.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0)), 0.0
    )
    assert h.v.gcs_seen == {}


def test_every_copy_of_a_command_is_carried_out_and_its_ack_is_true():
    """A network duplicate of an arm arms nothing more (the vehicle is armed
    already) and is ACCEPTED truthfully; a disarm, arm, disarm sequence with
    the same confirmation number ends disarmed, whatever the clock does."""
    h = Harness()
    h.states(0.01)
    mav = h.gcs.mav
    arm = h.gcs.encode(mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    h.v.on_ground_datagram("gcs", arm, 0.0)
    h.v.on_ground_datagram("gcs", arm, 0.0)  # the network delivered it twice
    h._collect()
    assert [a.result for a in h.take("COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED] * 2
    assert h.v.armed and sum(1 for t in h.texts() if t == "Armed") == 1
    for value in (0, 1, 0):  # no simulated time passes between them
        h.send(mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, value, 0, 0, 0, 0, 0, 0))
    assert [a.result for a in h.take("COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED] * 3
    assert not h.v.armed


# -- arming: pre-arm checks, what force bypasses and what it cannot ----------------------------

ARM, FORCE = M.MAV_CMD_COMPONENT_ARM_DISARM, 21196


def arm_result(h, arm=1, force=False):
    """(result of the one COMMAND_ACK, the STATUSTEXTs) of an arm/disarm command.
    Each call is a new request (a new confirmation number), not a network
    duplicate of the one before."""
    h.take("COMMAND_ACK")
    h.texts()
    h.confirmation = getattr(h, "confirmation", -1) + 1
    h.send(
        h.gcs.mav.command_long_encode(
            h.v.sysid, 1, ARM, h.confirmation % 256, arm, FORCE if force else 0, 0, 0, 0, 0, 0
        )
    )
    acks = h.take("COMMAND_ACK")
    assert len(acks) == 1, acks
    return acks[0].result, h.texts()


def param_set(h, name, value, kind=M.MAV_PARAM_TYPE_REAL32):
    """(the value the vehicle answered with, its PARAM_ERRORs) for one PARAM_SET."""
    from ppc_mav.autopilot.params import decode_value, encode_value

    h.send(h.gcs.mav.param_set_encode(h.v.sysid, 1, name.encode(), encode_value(value, kind), kind))
    values = h.take("PARAM_VALUE")
    assert len(values) == 1, values
    return decode_value(values[0].param_value, kind), h.take("PARAM_ERROR")


def test_rules_between_parameters_are_checked_at_arm_time_so_a_file_loads_in_any_order():
    h = Harness()
    h.states(0.01)
    # lowering both bounds in the table's (alphabetical) order passes through rho_inf > rho0
    kept, errors = param_set(h, "PPC_RHO0_R", 0.25)
    assert kept == pytest.approx(0.25) and errors == []
    assert any("PPC_RHOINF_R 0.5 > PPC_RHO0_R 0.25" in t for t in h.texts())
    for force in (False, True):  # a controller its parameters cannot build: not even forced
        result, texts = arm_result(h, force=force)
        assert result == M.MAV_RESULT_TEMPORARILY_REJECTED and not h.v.armed
        assert texts == ["PreArm: PPC_RHOINF_R 0.5 > PPC_RHO0_R 0.25"]
    status = h.v._sys_status()
    assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    kept, errors = param_set(h, "PPC_RHOINF_R", 0.1)
    assert errors == [] and h.v.config_problem is None
    assert h.v.ctrl_params.performance.rho0[0] == pytest.approx(0.25)
    assert h.v.ctrl_params.performance.rho_inf[0] == pytest.approx(0.1)
    # the power a/b: raising both, numerator first
    assert param_set(h, "PPC_OBS_A", 13, M.MAV_PARAM_TYPE_INT32)[1] == []
    assert h.v.config_problem == "PPC_OBS_A 13 >= PPC_OBS_B 11"
    assert param_set(h, "PPC_OBS_B", 15, M.MAV_PARAM_TYPE_INT32)[1] == []
    assert h.v.ctrl_params.observer.alpha == 13 / 15
    assert arm_result(h)[0] == M.MAV_RESULT_ACCEPTED
    # armed, the law in flight must stay valid: the same kind of set is refused
    kept, errors = param_set(h, "PPC_RHOINF_R", 0.4)
    assert kept == pytest.approx(0.1) and [e.error for e in errors] == [M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE]
    assert h.v.armed and h.v.config_problem is None


@pytest.mark.parametrize(
    "name,value,kind",
    [
        ("PPC_OBS_A", 8, M.MAV_PARAM_TYPE_INT32),  # even: the fractional power needs odd a and b
        ("PPC_K2_P", 0.0, M.MAV_PARAM_TYPE_REAL32),  # a zero gain
        ("PPC_SAT_UB", 0.0, M.MAV_PARAM_TYPE_REAL32),  # a saturation bound <= 0
        ("PPC_RHO0_Y", -1.0, M.MAV_PARAM_TYPE_REAL32),
        ("PPC_RATE_HZ", 0.0, M.MAV_PARAM_TYPE_REAL32),
    ],
)
def test_a_value_wrong_by_itself_is_refused_when_set(name, value, kind):
    h = Harness()
    h.states(0.01)
    before = h.v.params[name]
    kept, errors = param_set(h, name, value, kind)
    assert kept == pytest.approx(before) and len(errors) == 1
    assert h.v.params[name] == before and h.v.config_problem is None


def test_a_control_rate_the_sitl_does_not_run_refuses_arming_unless_forced():
    h = Harness()
    h.states(0.05)  # the SITL steps at 1 kHz
    param_set(h, "PPC_RATE_HZ", 1500.0)
    assert arm_result(h) == (M.MAV_RESULT_TEMPORARILY_REJECTED, ["PreArm: PPC_RATE_HZ 1500 > SITL rate 1000 Hz"])
    param_set(h, "PPC_RATE_HZ", 300.0)
    assert arm_result(h) == (M.MAV_RESULT_TEMPORARILY_REJECTED, ["PreArm: PPC_RATE_HZ 300 is not 1000 Hz / n"])
    param_set(h, "PPC_RATE_HZ", 250.0)
    assert arm_result(h) == (M.MAV_RESULT_ACCEPTED, ["Armed"])
    assert arm_result(h, arm=0) == (M.MAV_RESULT_ACCEPTED, ["Disarmed"])
    param_set(h, "PPC_RATE_HZ", 1500.0)
    assert arm_result(h, force=True) == (M.MAV_RESULT_ACCEPTED, ["Armed (forced)"])


def sim_state(codec, t_us, position: bool) -> bytes:
    mav = codec.mav
    data = codec.encode(mav.attitude_encode(t_us // 1000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)) + codec.encode(
        mav.system_time_encode(t_us, t_us // 1000)
    )
    if position:
        data += codec.encode(mav.local_position_ned_encode(t_us // 1000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    return data


@pytest.mark.parametrize(
    "config,position,why",
    [
        ("quad_x_ppc.toml", False, "PreArm: SITL is a rig, not a quadrotor"),
        ("paper_case1_inverse_law.toml", True, "PreArm: SITL is a quadrotor, not a rig"),
    ],
)
def test_an_autopilot_and_a_sitl_of_different_airframes_refuse_to_arm(config, position, why):
    s = load_scenario(CONFIGS / config)
    v = Vehicle(s, s.autopilot)
    sitl = Codec(v.sysid, 1)
    for k in range(20):
        v.on_sim_datagram(sim_state(sitl, 1000 * k, position), 0.0)
    assert v.arm(True) == (False, why)
    assert v.arm(True, force=True) == (True, "Armed (forced)")


def test_force_cannot_arm_without_a_state_or_with_the_sitl_link_lost():
    h = Harness()
    assert arm_result(h, force=True) == (M.MAV_RESULT_TEMPORARILY_REJECTED, ["PreArm: no state from the SITL yet"])
    h.states(0.01)  # the states arrive at wall time 0
    h.v.on_wall_tick(1.0)  # ... and then none for 1 s
    h._collect()
    assert "SITL link lost: no new state" in h.texts()
    assert arm_result(h, force=True) == (M.MAV_RESULT_TEMPORARILY_REJECTED, ["PreArm: SITL link lost"])
    h.states(0.01)
    assert "SITL link regained" in h.texts()
    assert arm_result(h, force=True)[0] == M.MAV_RESULT_ACCEPTED


def test_force_disarm_works_in_flight():
    h = Harness()
    h.states(0.01)
    assert arm_result(h)[0] == M.MAV_RESULT_ACCEPTED
    h.send(
        h.gcs.mav.command_long_encode(
            h.v.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, modes.AUTO, modes.AUTO_MISSION, 0, 0, 0, 0
        )
    )
    h.states(0.2)
    assert h.v.active == "ppc" and abs(h.v.u).max() > 0
    assert arm_result(h, arm=0, force=True) == (M.MAV_RESULT_ACCEPTED, ["Disarmed"])
    h.states(0.01)
    assert not h.v.armed and not h.v.outputs.any()


def test_ground_station_loss_is_detected_in_mission_mode_too():
    h = Harness(gcs_loss_action=1)
    h.states(0.01)
    arm_result(h)
    gcs_heartbeat(h)
    h.send(
        h.gcs.mav.command_long_encode(
            h.v.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, modes.AUTO, modes.AUTO_MISSION, 0, 0, 0, 0
        )
    )
    h.states(5.1)
    assert h.v.gcs_lost and h.v.mode == modes.MODES["AUTO.LOITER"]


def test_sys_status_counts_dropped_frames_by_kind():
    from test_codec import UNKNOWN_ID, reframe

    h = Harness()
    h.states(0.01)
    arm = h.gcs.encode(h.gcs.mav.command_long_encode(h.v.sysid, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))
    crafted = [
        reframe(arm, incompat=0x02),
        reframe(arm, incompat=0x40),
        reframe(arm, msgid=UNKNOWN_ID),
        arm[:-1] + bytes([arm[-1] ^ 0xFF]),
    ]
    for frame in crafted:
        h.v.on_ground_datagram("gcs", frame, 0.0)
    h._collect()
    assert not h.v.armed and h.take("COMMAND_ACK") == []
    s = h.v._sys_status()
    assert (s.errors_comm, s.errors_count1, s.errors_count2, s.errors_count3, s.errors_count4) == (4, 0, 1, 2, 1)


def test_ppc_ctrl_picks_the_law_at_arming():
    h = Harness()
    h.states(0.01)
    assert param_set(h, "PPC_CTRL", 1, M.MAV_PARAM_TYPE_INT32)[0] == 1
    assert arm_result(h)[0] == M.MAV_RESULT_ACCEPTED
    h.states(0.01)
    assert h.v.active == "baseline" and type(h.v.ctrl).__name__ == "BaselineController"
    assert arm_result(h, arm=0)[0] == M.MAV_RESULT_ACCEPTED
    assert param_set(h, "PPC_CTRL", 0, M.MAV_PARAM_TYPE_INT32)[0] == 0
    assert arm_result(h)[0] == M.MAV_RESULT_ACCEPTED
    assert h.v.active == "ppc"


@pytest.mark.parametrize(
    "action,mode,armed",
    [
        (0, "STABILIZED", True),
        (1, "AUTO.LOITER", True),
        (2, "STABILIZED", False),
    ],
)
def test_sitl_link_loss_in_the_air_takes_sim_loss_act(action, mode, armed):
    h = Harness()
    h.states(0.01)
    assert param_set(h, "SIM_LOSS_ACT", action, M.MAV_PARAM_TYPE_INT32)[0] == action
    assert arm_result(h)[0] == M.MAV_RESULT_ACCEPTED
    h.states(0.05)
    assert modes.name(h.v.mode) == "STABILIZED"
    h.v.on_wall_tick(0.1)  # the last state came at wall time 0: within sim_timeout_s (0.2 s)
    assert h.v.armed and not h.v.sim_lost_announced
    h.v.on_wall_tick(0.25)
    h._collect()
    texts = h.texts()
    assert "SITL link lost: no new state" in texts
    assert modes.name(h.v.mode) == mode and h.v.armed is armed
    assert any("Failsafe" in t for t in texts) is (action != 0)
    if not armed:  # once disarmed, the next answer to the SITL commands nothing
        h.states(0.002)
        assert not any(h.v.outputs)


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2, math.pi / 2 + 1e-9, 3 * math.pi / 2])
def test_a_state_at_gimbal_lock_is_flown_through_not_fatal(pitch):
    h = Harness()
    h.states(0.01)
    assert arm_result(h)[0] == M.MAV_RESULT_ACCEPTED
    for _k in range(5):
        out = h.v.on_sim_state(h.t, (0.0, pitch, 0.0), (0.1, 0.2, 0.3), 0.0)
        h.t += 0.001
        assert np.all(np.isfinite(out))
    assert h.v.counters["sim_state:gimbal_lock"] == 5
    assert np.all(np.isfinite(h.v.euler_rates))


# -- bounded ground work; SITL sessions ------------------------------------------------------


def test_a_parameter_list_streams_at_a_bounded_rate_and_repeated_requests_are_dropped():
    from ppc_mav.autopilot.vehicle import PARAM_STREAM_BURST, PARAM_STREAM_HZ

    h = Harness()
    h.states(0.01)
    ask = h.gcs.encode(h.gcs.mav.param_request_list_encode(h.v.sysid, 1))
    for _ in range(100):  # a flood on one link, all at once
        h.v.on_ground_datagram("gcs", ask, 10.0)
    h._collect()
    assert len(h.take("PARAM_VALUE")) == PARAM_STREAM_BURST
    assert h.v.counters["shed:PARAM_REQUEST_LIST"] == 99
    n = len(h.v.params)
    t = 10.0
    got = PARAM_STREAM_BURST
    while h.v.param_lists:
        t += 0.01
        h.v.on_wall_tick(t)
        h._collect()
        got += len(h.take("PARAM_VALUE"))
    assert got == n  # the whole list, once
    assert t - 10.0 >= (n - PARAM_STREAM_BURST) / PARAM_STREAM_HZ - 0.011


def test_a_sitl_whose_clock_restarts_after_the_link_was_lost_is_a_new_session_and_the_vehicle_disarms():
    h = Harness()
    codec = Codec(h.v.sysid, 1)
    fast = LockstepCodec(codec)

    def state(t_s, wall):
        ms = int(t_s * 1000)
        data = fast.encode_attitude(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) + fast.encode_system_time(int(t_s * 1e6), ms)
        h.v.on_sim_datagram(data, wall)
        h._collect()

    for k in range(100):
        state(k * 0.001, 0.0)
    h.send(h.gcs.mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert h.v.armed
    state(0.0, 0.1)  # a late datagram while the link is up: old, ignored
    assert h.v.armed and h.v.counters["sim_rejected:old"] == 1
    h.v.on_wall_tick(1.0)  # the link is lost
    h._collect()
    h.send(h.gcs.mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, modes.STABILIZED, 0, 0, 0, 0, 0))
    assert [a.result for a in h.take("COMMAND_ACK")][-1] == M.MAV_RESULT_DENIED  # no state to fly
    state(0.0, 2.0)  # a restarted SITL
    assert not h.v.armed and h.v.t == 0.0 and h.v.mode == modes.MODES["STABILIZED"]
    assert any("SITL restarted" in t for t in h.texts())


def test_a_timeout_counts_whole_microseconds_so_exactly_the_setting_is_not_yet_lost():
    from ppc_mav.autopilot.commander import timed_out

    # 2.003 - 1.003 is 1.0000000000000002 in floats: a state exactly 1 s on is not a 1 s timeout
    assert 2.003 - 1.003 > 1.0
    assert not timed_out(2.003, 1.003, 1.0)
    assert timed_out(2.004, 1.003, 1.0)
    assert not timed_out(1.503, 1.003, 0.5)
    assert timed_out(1.504, 1.003, 0.5)
