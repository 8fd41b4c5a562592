"""Takeoff, hold, land and auto-disarm through the real pair (two processes,
UDP), pymavlink as the ground station, on the 6-DOF quadrotor
(configs/quad_x_ppc.toml): NAV_TAKEOFF climbs to MIS_TAKEOFF_ALT and holds
there in AUTO.LOITER, NAV_LAND lands, and COM_DISARM_LAND disarms, with the
paper's PPC law flying the attitude throughout. Altitudes are the vehicle's
own LOCAL_POSITION_NED. Before the position estimate is valid the takeoff is
refused, as PX4 refuses it."""

import math
import time

import pytest
from pymavlink import mavutil

from ppc_mav.autopilot import modes

from .pair import Pair, command

M = mavutil.mavlink
pytestmark = pytest.mark.timeout(120)
HOLD = modes.MODES["AUTO.LOITER"]


class Watch:
    """Everything the vehicle says, folded into the few facts the test judges."""

    def __init__(self, conn):
        self.conn = conn
        self.z = None
        self.t = None  #: simulation time of the last LOCAL_POSITION_NED, s
        self.armed = None
        self.mode = None
        self.texts: list[str] = []
        self.ppc_active: list[float] = []
        self.acks: list = []

    def pump(self, seconds: float, until=None) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "LOCAL_POSITION_NED":
                self.z, self.t = m.z, m.time_boot_ms * 1e-3
            elif kind == "HEARTBEAT" and m.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1:
                self.armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
                self.mode = m.custom_mode
            elif kind == "STATUSTEXT":
                self.texts.append(m.text)
            elif kind == "COMMAND_ACK":
                self.acks.append(m)
            elif kind == "NAMED_VALUE_FLOAT" and m.name == "PPC_ACTIVE" and self.armed:
                self.ppc_active.append(m.value)
            if until is not None and until(self):
                return True
        return until is None


def one_ack(conn, cmd, *params):
    acks = command(conn, cmd, *params, timeout=1.5)
    assert len(acks) == 1, acks  # exactly one answer
    return acks[0].result


def test_takeoff_to_mis_takeoff_alt_hold_land_and_auto_disarm():
    # twice real time (lockstep keeps the simulation exact): the flight is about 17 s of simulation
    with Pair("quad_x_ppc.toml", speed=2.0) as pair:
        gcs = pair.connect()
        w = Watch(gcs)
        # before the estimate is valid, PX4's commander refuses the takeoff of an armed vehicle, saying why
        assert one_ack(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED  # STABILIZED
        # (sent here, not through one_ack: the STATUSTEXTs come before the ACK, as PX4 sends them)
        gcs.mav.command_long_send(gcs.target_system, gcs.target_component, M.MAV_CMD_NAV_TAKEOFF, 0, *[math.nan] * 7)
        assert w.pump(5.0, until=lambda w: w.acks), w.texts
        w.pump(0.5)  # listen on for a second answer
        assert [(a.command, a.result) for a in w.acks] == [(M.MAV_CMD_NAV_TAKEOFF, M.MAV_RESULT_TEMPORARILY_REJECTED)]
        said = ["No valid local position estimate", "Switching to Takeoff is currently not available"]
        assert w.texts[-2:] == said and w.z is None  # no position streamed yet
        assert one_ack(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
        assert w.pump(5.0, until=lambda w: w.armed is False)
        w.ppc_active.clear()  # what the law did on the ground before: not the flight judged below
        # so a PX4 user waits: LOCAL_POSITION_NED streams once the estimate is valid, after PX4's GNSS
        # check (EKF2_REQ_GPS_H, 10 s of simulated time, 5 s here; more wall time under load)
        assert w.pump(30.0, until=lambda w: w.z is not None) and abs(w.z) < 0.05  # on the ground
        assert one_ack(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert one_ack(gcs, M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == M.MAV_RESULT_ACCEPTED
        assert w.pump(30.0, until=lambda w: w.mode == HOLD), (w.z, w.texts)  # the takeoff done: HOLD
        t_hold = w.t
        # the last of the climb (the takeoff ends within NAV_MC_ALT_RAD of its altitude): 1.5 s of
        # simulation; then the hold, 2 s of simulation at MIS_TAKEOFF_ALT (2.5 m, PX4's default)
        assert w.pump(10.0, until=lambda w: w.t >= t_hold + 1.5)
        heights = []
        assert w.pump(10.0, until=lambda w: heights.append(-w.z) or w.t >= t_hold + 3.5)
        print(f"\nhold after takeoff: height {min(heights):.3f} .. {max(heights):.3f} m (MIS_TAKEOFF_ALT 2.5)")
        assert all(abs(h - 2.5) < 0.15 for h in heights), w.texts
        assert one_ack(gcs, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
        # landed about 4 s of simulation after the land, disarmed 1 s (land detector) + 2 s (COM_DISARM_LAND) later
        assert w.pump(60.0, until=lambda w: w.armed is False), (w.z, w.texts)
        print(f"disarmed at height {-w.z:.3f} m; said: {[t for t in w.texts if 'Mode' in t or 'disarm' in t]}")
        assert abs(w.z) < 0.05
        assert "Landing detected, disarming" in w.texts
        assert not any(t.startswith("PPC fault") for t in w.texts)
        assert w.ppc_active and all(v == 1.0 for v in w.ppc_active)  # the paper's law flew the whole flight
