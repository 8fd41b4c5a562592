"""Attacks on the running pair, each over real sockets against real
processes: repeated commands that must each be carried out, a stranger's
actuator commands, a SITL killed and restarted while armed, a parameter
request flood (lockstep rate and heartbeat gap measured), replay of signed
frames after the autopilot is killed and restarted or after stream eviction,
unsigned frames on a signed link, a too-short setpoint stream before
OFFBOARD, and broken configuration files. Each flight is seconds long; the
figures are printed."""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot import modes

from .pair import CONFIGS, Pair, _instances, config_with, drain, wait_for

pytestmark = pytest.mark.timeout(120)
CLI = [sys.executable, "-m", "ppc_mav.cli"]
ARM, SET_MODE = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
OFFBOARD, HOLD = modes.MODES["OFFBOARD"], modes.MODES["AUTO.LOITER"]


def heartbeat(conn, timeout: float = 3.0):
    """The vehicle's next heartbeat (component 1)."""
    drain(conn)
    hb = wait_for(conn, "HEARTBEAT", timeout, lambda m: m.get_srcComponent() == 1)
    assert hb is not None, "no heartbeat from the vehicle"
    return hb


def is_armed(hb) -> bool:
    return bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


def acks_until(conn, seconds: float) -> list:
    """Every COMMAND_ACK that arrives within ``seconds``."""
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.05)
        if m is not None:
            out.append(m)
    return out


class SetpointStream:
    """SET_ATTITUDE_TARGET at ``rate_hz`` from a socket of its own (level
    attitude, thrust 0.5), until stopped."""

    def __init__(self, pair: Pair, rate_hz: float = 20.0):
        self.pair, self.period = pair, 1.0 / rate_hz
        self.mav = M.MAVLink(None, 255, 191)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.stop_flag = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        dest = ("127.0.0.1", 18570 + self.pair.instance)
        while not self.stop_flag.is_set():
            msg = self.mav.set_attitude_target_encode(0, self.pair.sysid, 1, 0b00000111, [1.0, 0.0, 0.0, 0.0],
                                                      0.0, 0.0, 0.0, 0.5)
            self.sock.sendto(msg.pack(self.mav), dest)
            self.mav.seq = (self.mav.seq + 1) % 256
            time.sleep(self.period)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop_flag.set()
        self.thread.join(timeout=2)
        self.sock.close()


# -- 1. a repeated request is carried out, never answered from a cache -------------------------

def test_disarm_arm_disarm_and_offboard_hold_offboard_quarter_second_apart_end_where_they_say():
    """pymavlink's arducopter_arm/disarm send confirmation 0 every time: three
    requests 0.25 s apart, each a copy of one sent 0.5 s before or after.
    Every ACK is ACCEPTED, so the vehicle must end disarmed; likewise
    OFFBOARD -> HOLD -> OFFBOARD must end in OFFBOARD."""
    with Pair() as pair:
        conn = pair.connect()
        try:
            with SetpointStream(pair):
                time.sleep(1.5)  # the stream has run for more than a second
                drain(conn)
                conn.mav.command_long_send(pair.sysid, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
                assert [a.result for a in acks_until(conn, 0.5)] == [M.MAV_RESULT_ACCEPTED]
                time.sleep(1.2)  # more than a second of simulated time since that arm
                drain(conn)
                for arm in (0, 1, 0):
                    conn.mav.command_long_send(pair.sysid, 1, ARM, 0, arm, 0, 0, 0, 0, 0, 0)
                    time.sleep(0.25)
                arm_acks = [a.result for a in acks_until(conn, 0.5) if a.command == ARM]
                hb = heartbeat(conn)
                print(f"\ndisarm/arm/disarm 0.25 s apart: ACKs {arm_acks}, armed at the end: {is_armed(hb)}")
                assert arm_acks == [M.MAV_RESULT_ACCEPTED] * 3
                assert not is_armed(hb)

                drain(conn)
                conn.mav.command_long_send(pair.sysid, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
                assert [a.result for a in acks_until(conn, 0.5)] == [M.MAV_RESULT_ACCEPTED]
                for mode in (OFFBOARD, HOLD, OFFBOARD):
                    main, sub = modes.decode(mode)
                    conn.mav.command_long_send(pair.sysid, 1, SET_MODE, 0, CUSTOM, main, sub, 0, 0, 0, 0)
                    time.sleep(0.25)
                mode_acks = [a.result for a in acks_until(conn, 0.5) if a.command == SET_MODE]
                hb = heartbeat(conn)
                print(f"OFFBOARD/HOLD/OFFBOARD 0.25 s apart: ACKs {mode_acks}, mode at the end: "
                      f"{modes.name(hb.custom_mode)}")
                assert mode_acks == [M.MAV_RESULT_ACCEPTED] * 3
                assert hb.custom_mode == OFFBOARD and is_armed(hb)
        finally:
            conn.close()
