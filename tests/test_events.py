"""The account of a flight from its log: modes flown, failsafes, fallbacks (ppc_mav.analysis.events)."""

from __future__ import annotations

from pymavlink import mavutil

from ppc_mav.analysis.events import Event, FlightEvents, check_flew, classify, read_events
from ppc_mav.autopilot import modes
from ppc_mav.gcs.tlog import TlogWriter, stamp_us
from ppc_mav.mavlink.codec import Codec

M = mavutil.mavlink


def test_classify_the_vehicles_statustexts():
    assert classify("Failsafe: SITL link lost, HOLD", M.MAV_SEVERITY_CRITICAL) == "failsafe"
    assert classify("SITL link lost: no new state", M.MAV_SEVERITY_CRITICAL) == "failsafe"
    assert classify("Connection to ground station lost", M.MAV_SEVERITY_WARNING) == "failsafe"
    assert classify("PPC fault: non-finite command; baseline engaged", M.MAV_SEVERITY_CRITICAL) == "fallback"
    assert classify("autostart: arming refused", M.MAV_SEVERITY_CRITICAL) == "error"
    assert classify("Mode STABILIZED -> OFFBOARD", M.MAV_SEVERITY_INFO) is None


def test_check_flew_fails_a_flight_that_went_to_hold():
    """An account like the one a cold numba cache used to produce."""
    ev = FlightEvents(
        modes=[(None, True, "STABILIZED"), (None, True, "AUTO.MISSION"), (0.2, True, "AUTO.LOITER")],
        failsafes=[Event(0.2, "SITL link lost: no new state"), Event(0.2, "Failsafe: SITL link lost, HOLD")],
    )
    problem = check_flew(ev, "AUTO.MISSION")
    assert problem.startswith("flew AUTO.MISSION -> AUTO.LOITER instead of AUTO.MISSION throughout")
    assert "failsafe at t = 0.20 s: Failsafe: SITL link lost, HOLD" in problem
    good = FlightEvents(modes=[(None, False, "STABILIZED"), (None, True, "STABILIZED"), (None, True, "AUTO.MISSION")])
    assert good.modes_flown() == ["AUTO.MISSION"]  # armed and switched in one step: STABILIZED never flew
    assert check_flew(good, "AUTO.MISSION") is None
    assert check_flew(FlightEvents(), "AUTO.MISSION").startswith("flew nothing (never armed)")


def test_read_events_from_a_tlog(tmp_path):
    codec = Codec(1, 1)
    mav = codec.mav
    armed = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

    def hb(base, mode):
        return mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base, modes.MODES[mode], 4)

    msgs = [
        hb(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, "STABILIZED"),
        hb(armed, "OFFBOARD"),
        mav.attitude_encode(1500, 0, 0, 0, 0, 0, 0),
        hb(armed, "OFFBOARD"),
        mav.statustext_encode(M.MAV_SEVERITY_CRITICAL, b"Failsafe: offboard setpoints lost, HOLD"),
        hb(armed, "AUTO.LOITER"),
        mav.attitude_encode(2500, 0, 0, 0, 0, 0, 0),
        mav.statustext_encode(M.MAV_SEVERITY_CRITICAL, b"PPC fault: non-finite command; baseline engaged"),
    ]
    path = tmp_path / "f.tlog"
    with TlogWriter(path) as w:
        for i, m in enumerate(msgs):
            w.write(stamp_us(1.7e9 + i), codec.encode(m))
    ev = read_events(path)
    assert ev.modes_flown() == ["OFFBOARD", "AUTO.LOITER"]
    assert [str(e) for e in ev.failsafes] == ["t = 1.50 s: Failsafe: offboard setpoints lost, HOLD"]
    assert [str(e) for e in ev.fallbacks] == ["t = 2.50 s: PPC fault: non-finite command; baseline engaged"]
    assert ev.lines()[0] == "modes flown (armed): OFFBOARD -> AUTO.LOITER"
