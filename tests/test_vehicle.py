"""The vehicle state machine in memory (sans-I/O): bad input, failsafes,
parameter refusals. The same behaviour over real sockets is in tests/e2e."""

from __future__ import annotations

import dataclasses
import math

import pytest
from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot import modes
from ppc_mav.autopilot.vehicle import Vehicle
from ppc_mav.config import load_scenario
from ppc_mav.mavlink.codec import Codec
from sitl.dynamics.frames import euler_to_quat

from pathlib import Path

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
        self.send(self.gcs.mav.set_attitude_target_encode(0, self.v.sysid if target is None else target, 1, mask,
                                                          q, 0.0, 0.0, 0.0, thrust))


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


@pytest.mark.parametrize("kind,kwargs", [
    ("not_finite", {"q": [math.nan, 0.0, 0.0, 0.0]}),
    ("quaternion", {"q": [0.0, 0.0, 0.0, 0.0]}),
    ("quaternion", {"q": [1.1, 0.0, 0.0, 0.0]}),
    ("thrust", {"thrust": 1.5}),
    ("thrust", {"thrust": -0.1}),
    ("target", {"target": 99}),
])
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
    for _ in range(10):
        h.setpoint()
        h.states(0.05)
    h.send(h.gcs.mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 129, modes.OFFBOARD, 0, 0, 0, 0, 0))
    assert h.v.mode == modes.MODES["OFFBOARD"]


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
    h.v.on_ground_datagram("gcs", codec.encode(codec.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                                          0, 0, 0)), 0.0)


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
    h.v.on_ground_datagram("gcs", codec.encode(codec.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                                                          0, 0, 0)), 0.0)
    assert h.v.gcs_seen == {}


def test_a_duplicated_command_acts_once_and_is_acked_again():
    h = Harness()
    h.states(0.01)
    arm = h.gcs.encode(h.gcs.mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                     1, 0, 0, 0, 0, 0, 0))
    h.v.on_ground_datagram("gcs", arm, 0.0)
    h.v.on_ground_datagram("gcs", arm, 0.0)  # the network delivered it twice
    h._collect()
    acks = h.take("COMMAND_ACK")
    assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED] * 2
    assert h.v.counters["command_duplicate"] == 1
    assert sum(1 for t in h.texts() if t == "Armed") == 1  # acted once
    # a retransmission (new confirmation number) is a new request
    retry = h.gcs.mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, 0, 0, 0, 0, 0, 0)
    h.send(retry)
    assert not h.v.armed
