"""The vehicle's modules on their own, without the facade: the commander
decides on records, the attitude controller reports a fault instead of
sending it, the receiver answers every command once, the reference stays
continuous across a mode change."""

from __future__ import annotations

import dataclasses
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot import handlers, modes
from ppc_mav.autopilot.attitude import AttitudeControl
from ppc_mav.autopilot.commander import Commander
from ppc_mav.autopilot.params import INT32, REAL32, ParamSpec, ParamTable
from ppc_mav.autopilot.reference import AttitudeReference
from ppc_mav.autopilot.telemetry import Schedule
from ppc_mav.autopilot.topics import ArmingChange, MavlinkLog, ModeChange, PreflightState
from ppc_mav.config import load_scenario
from ppc_mav.mavlink.codec import Codec

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
HOLD, OFFBOARD, MISSION = (modes.MODES[k] for k in ("AUTO.LOITER", "OFFBOARD", "AUTO.MISSION"))
READY = PreflightState(
    timestamp_s=1.0,
    sim_link_lost=False,
    sim_fault=None,
    attitude_finite=True,
    pitch_rad=0.0,
    config_problem=None,
    sitl_has_position=False,
    sim_rate_hz=1000.0,
)


def params():
    return ParamTable(
        [
            ParamSpec("PPC_RATE_HZ", REAL32, 1000.0, 1.0, 1e4, ""),
            ParamSpec("COM_OF_LOSS_T", REAL32, 0.5, 0.05, 60.0, ""),
            ParamSpec("COM_DL_LOSS_T", REAL32, 1.0, 0.5, 300.0, ""),
            ParamSpec("NAV_DLL_ACT", INT32, 1, 0, 1, ""),
            ParamSpec("SIM_LOSS_ACT", INT32, 2, 0, 2, ""),
        ]
    )


def commander():
    return Commander(params(), "rig", setpoint_min_rate_hz=2.0, offboard_stream_s=0.0)


def test_arming_is_decided_on_the_preflight_record():
    c = commander()
    ok, why, events = c.arm(True, pf=dataclasses.replace(READY, sim_rate_hz=300.0))
    assert not ok and why == "PreArm: PPC_RATE_HZ 1000 > SITL rate 300 Hz" and events == [] and not c.armed
    ok, why, events = c.arm(True, force=True, pf=dataclasses.replace(READY, sim_rate_hz=300.0))
    assert ok and why == "Armed (forced)" and events == [ArmingChange(True)] and c.armed  # a check force skips
    assert c.arm(False) == (True, "Disarmed", [ArmingChange(False)])
    ok, why, _ = c.arm(True, force=True, pf=dataclasses.replace(READY, sim_fault="SITL physics diverged"))
    assert not ok and why == "PreArm: SITL physics diverged"  # a blocker even force does not skip
    ok, why, _ = c.arm(True, pf=dataclasses.replace(READY, sitl_has_position=True))
    assert why == "PreArm: SITL is a quadrotor, not a rig"


def test_a_mode_change_comes_back_as_a_record_for_the_facade():
    c = commander()
    result, why, events = c.set_mode(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MISSION, READY)
    assert (result, why) == ("ACCEPTED", "")
    assert events == [ModeChange(modes.MODES["STABILIZED"], MISSION), MavlinkLog(6, "Mode STABILIZED -> AUTO.MISSION")]
    assert c.set_mode(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD, READY)[:2] == (
        "DENIED",
        "OFFBOARD needs a running setpoint stream",
    )
    nothing = dataclasses.replace(READY, timestamp_s=None)
    assert c.set_mode(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, HOLD, nothing)[0] == "ACCEPTED"  # HOLD always
    assert c.set_mode(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MISSION, nothing)[0] == "DENIED"
    assert c.set_mode(0, MISSION, READY)[0] == "DENIED"  # no custom-mode flag


def test_offboard_loss_is_exactly_com_of_loss_t_in_whole_microseconds():
    c = commander()
    for k in range(5):
        c.setpoint_received(1.0 + 0.05 * k)
    assert c.set_mode(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD, dataclasses.replace(READY, timestamp_s=1.2))[
        0
    ] == ("ACCEPTED")
    last = 1.2
    assert c.check_offboard(last + 0.5, last) == ()  # exactly COM_OF_LOSS_T: not yet
    events = c.check_offboard(last + 0.501, last)
    assert events[0] == ModeChange(OFFBOARD, HOLD) and events[-1].text == "Failsafe: offboard setpoints lost, HOLD"
    assert c.mode == HOLD


def test_ground_station_loss_holds_and_its_return_is_said():
    c = commander()
    c.arm(True, pf=READY)
    assert c.ground_station_heartbeat(255, 1.0) == []
    assert c.check_ground_station(2.0) == ()
    events = c.check_ground_station(2.001)
    assert [type(e) for e in events] == [MavlinkLog, ModeChange, MavlinkLog] and c.mode == HOLD
    assert c.counters["failsafe:gcs_lost"] == 1 and c.check_ground_station(3.0) == ()  # said once
    assert c.ground_station_heartbeat(255, 3.0)[0].text == "Ground station regained"


def test_sitl_loss_with_sim_loss_act_2_disarms():
    c = commander()
    c.arm(True, pf=READY)
    events = c.sim_loss_action()
    assert events[0].severity == M.MAV_SEVERITY_EMERGENCY and events[1:] == [ArmingChange(False)] and not c.armed


def test_the_attitude_controller_returns_a_fault_and_flies_the_baseline():
    s = load_scenario(CONFIGS / "paper_case1_inverse_law.toml")
    from ppc_mav.autopilot.attitude import FALLBACK_BASELINE

    att = AttitudeControl("ppc", s.controller_params, FALLBACK_BASELINE, s.make_model())
    x, ref = np.zeros((2, 3)), np.zeros((3, 3))
    att.engage("ppc", 0.0, x, ref)
    assert att.step(0.0, x, ref, 1000.0) is None and att.active == "ppc" and att.next_control_t == 0.001
    far = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 0.0]])  # the yaw funnel is about 1.1 rad wide at 3 s
    log = att.step(3.0, far, ref, 1000.0)
    assert log.counter == "controller_fault" and log.text.startswith("PPC fault: error left the prescribed")
    assert att.active == "baseline" and att.degraded and np.all(np.isfinite(att.u))


def test_the_reference_continues_from_the_mission_when_it_is_left():
    s = load_scenario(CONFIGS / "paper_case1_inverse_law.toml")
    r = AttitudeReference(s.reference, 20.0)
    r.start(0.0)
    r.mode_changed(modes.MODES["STABILIZED"], MISSION, 1.0, 0.0)
    at = r.derivatives(MISSION, 3.0)[0]
    r.mode_changed(MISSION, HOLD, 3.0, 0.0)
    np.testing.assert_array_equal(r.derivatives(HOLD, 3.0)[0], at)
    assert np.any(at != 0.0)


class _Ground:
    def __init__(self):
        self.codec = Codec(1, 1)
        self.sent = []
        self.g = handlers.Ground(
            sysid=1,
            mav=self.codec.mav,
            commander=commander(),
            params=params(),
            schedule=Schedule({M.MAVLINK_MSG_ID_ATTITUDE: 0.02}),
            counters=Counter(),
            send=lambda link, msg: self.sent.append(msg),
            apply=lambda events: None,
            warn=lambda key, text, every_s=1.0: None,
            now=lambda: 1.0,
            preflight=lambda: READY,
            one_off=lambda mid: None,
        )


@pytest.mark.parametrize("cmd", [*handlers.COMMANDS, M.MAV_CMD_NAV_VTOL_TAKEOFF, 65000])
def test_every_command_is_answered_by_exactly_one_ack(cmd):
    h = _Ground()
    gcs = Codec(255, 190).mav
    msg = gcs.command_long_encode(1, 1, cmd, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    msg._header.srcSystem, msg._header.srcComponent = 255, 190
    handlers.handle(h.g, "gcs", msg)
    acks = [m for m in h.sent if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1 and acks[0].command == cmd and acks[0].target_system == 255
    if cmd not in handlers.COMMANDS:
        assert acks[0].result == M.MAV_RESULT_UNSUPPORTED and h.g.counters[f"unsupported_command:{cmd}"] == 1


def test_px4s_mode_requirements_on_the_quadrotor():
    """PX4's mode requirements (ModeUtil/mode_requirements.cpp) on the preflight record:
    each mode needs what PX4 says, in PX4's words; AUTO.MISSION needs them only with a
    mission (without, it is the paper's attitude flight); OFFBOARD by its setpoints."""
    c = Commander(params(), "quadrotor", setpoint_min_rate_hz=2.0, offboard_stream_s=0.0)
    none = dataclasses.replace(READY, sitl_has_position=True)
    valid = dataclasses.replace(
        none,
        local_position_valid=True,
        local_velocity_valid=True,
        local_alt_valid=True,
        global_position_valid=True,
        home_valid=True,
    )
    local = "No valid local position estimate"
    for name, why in (
        ("STABILIZED", None),
        ("ALTCTL", "No valid altitude estimate"),
        ("POSCTL", local),
        ("AUTO.TAKEOFF", local),
        ("AUTO.LAND", local),
        ("AUTO.LOITER", local),
        ("AUTO.RTL", local),
        ("AUTO.MISSION", None),
        ("OFFBOARD", None),
    ):
        assert c.mode_cannot_run(modes.MODES[name], none) == why, name
        assert c.mode_cannot_run(modes.MODES[name], valid) is None, name
    with_mission = dataclasses.replace(none, mission_available=True, local_position_valid=True)
    assert c.mode_cannot_run(MISSION, with_mission) == "No valid global position estimate"
    no_home = dataclasses.replace(valid, home_valid=False)
    assert c.mode_cannot_run(modes.MODES["AUTO.RTL"], no_home) == "Home position not set"
    assert c.mode_cannot_run(HOLD, no_home) is None
    velocity = dataclasses.replace(none, offboard_velocity=True)
    assert c.mode_cannot_run(OFFBOARD, velocity) == "No valid local velocity estimate"
    # the arming check reads the current mode
    c.mode = modes.MODES["POSCTL"]
    assert c.arm(True, pf=none)[:2] == (False, f"PreArm: {local}")
    assert c.arm(True, force=True, pf=none)[0]  # a forced arm skips it, as on PX4
    # armed, the switch is refused with PX4's words and the reason as a record
    assert c.set_mode(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.MODES["AUTO.TAKEOFF"], none) == (
        "TEMPORARILY_REJECTED",
        "Switching to Takeoff is currently not available",
        [MavlinkLog(M.MAV_SEVERITY_CRITICAL, local)],
    )
    # on the rig no mode needs a position estimate (its position modes are refused as the rig's)
    assert commander().mode_cannot_run(HOLD, READY) is None
