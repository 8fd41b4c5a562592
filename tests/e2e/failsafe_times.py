"""How fast the failsafes react, measured over real sockets against the real pair.

Offboard-setpoint loss and ground-station loss are measured on the
simulation clock, from the vehicle's own stamps: the last setpoint (or GCS
heartbeat) goes in one datagram with a TIMESYNC request, so the TIMESYNC
answer carries the simulation time at which the vehicle took it; the reaction
is stamped by the first ACTUATOR_OUTPUT_STATUS after it (streamed at 1 kHz for
the measurement, ``time_usec`` in microseconds), which the vehicle emits in
the same step as the mode change. The SITL-link watchdog runs on the wall
clock: the SITL process is stopped (SIGSTOP) and the time to the "SITL link
lost" STATUSTEXT is taken at the test's end of the socket.

``python -m tests.e2e.failsafe_times`` starts a pair and prints the figures.
"""

from __future__ import annotations

import itertools
import os
import signal
import socket
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot import modes
from ppc_mav.autopilot.params import INT32, REAL32, encode_value

from .pair import Pair, answer, child_processes, command, send_together, wait_for

LOITER = modes.MODES["AUTO.LOITER"]
_markers = itertools.count(1000)


@dataclass(frozen=True)
class Reaction:
    what: str
    setting_s: float
    measured_s: float
    margin_s: float  # allowed beyond the setting, from the loop periods
    clock: str
    early_s: float = 0.0  # how much earlier than the setting the measurement may read, from how it is taken

    @property
    def within(self) -> bool:
        return self.setting_s - self.early_s < self.measured_s <= self.setting_s + self.margin_s

    def line(self) -> str:
        return (
            f"{self.what:<28} setting {self.setting_s * 1e3:7.1f} ms  measured {self.measured_s * 1e3:8.3f} ms  "
            f"(+{(self.measured_s - self.setting_s) * 1e3:.3f} ms; allowed +{self.margin_s * 1e3:.1f} ms, "
            f"{self.clock} clock)"
        )


def set_param(conn, name: str, value, kind=REAL32, timeout: float = 3.0):
    conn.mav.param_set_send(conn.target_system, conn.target_component, name.encode(), encode_value(value, kind), kind)
    m = wait_for(conn, "PARAM_VALUE", timeout, lambda m: m.param_id == name)
    if m is None:
        raise TimeoutError(f"no PARAM_VALUE for {name} in {timeout} s")
    return m


def accepted(conn, cmd: int, *params) -> None:
    acks = command(conn, cmd, *params)
    if [a.result for a in acks] != [M.MAV_RESULT_ACCEPTED]:
        raise AssertionError(f"command {cmd} {params}: acks {[a.result for a in acks]}")


def _timesync(conn):
    marker = next(_markers)
    return marker, conn.mav.timesync_encode(0, marker)


def _sim_time_of(conn, marker: int, timeout: float = 3.0) -> float:
    ts = wait_for(conn, "TIMESYNC", timeout, lambda m: m.ts1 == marker)
    if ts is None:
        raise TimeoutError(f"no TIMESYNC answer to {marker} in {timeout} s")
    return ts.tc1 * 1e-9


def _stamp_after(conn, is_reaction, timeout: float) -> float:
    """Simulation time (s) of the first ACTUATOR_OUTPUT_STATUS after the first
    message for which ``is_reaction(m)`` holds."""
    end = time.monotonic() + timeout
    seen = False
    while time.monotonic() < end:
        m = conn.recv_match(blocking=True, timeout=0.1)
        if m is None:
            continue
        if not seen:
            seen = is_reaction(m)
        elif m.get_type() == "ACTUATOR_OUTPUT_STATUS":
            return m.time_usec * 1e-6
    raise TimeoutError(f"no reaction in {timeout} s")


def _fast_stamps(conn, on: bool) -> None:
    accepted(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 1000 if on else 0)


def _setpoint(conn):
    # level attitude, thrust ignored (the rig has none)
    return conn.mav.set_attitude_target_encode(
        0, conn.target_system, conn.target_component, 0b01000111, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0
    )


def _pump(conn, seconds: float, send=None, period_s: float = 0.05, until=None):
    """Read everything for ``seconds`` (so the socket never backs up), sending
    ``send()`` every ``period_s``; the first message for which ``until(m)``
    holds ends it early and is returned."""
    end = time.monotonic() + seconds
    next_send = time.monotonic()
    while (now := time.monotonic()) < end:
        if send is not None and now >= next_send:
            conn.mav.send(send())
            next_send += period_s
        m = conn.recv_match(blocking=True, timeout=max(0.001, min(next_send, end) - time.monotonic()))
        if m is not None and until is not None and until(m):
            return m
    return None


def offboard_loss(conn, timeout_s: float = 0.5, step_s: float = 1e-3) -> Reaction:
    """Time from the last setpoint to the switch to HOLD, against COM_OF_LOSS_T.

    The vehicle checks the setpoint's age at every SITL state (``step_s``),
    so it reacts at the first state more than ``timeout_s`` after the last
    setpoint: the margin is one step, plus 2 us for the stamps' rounding."""
    set_param(conn, "COM_OF_LOSS_T", timeout_s)
    try:
        accepted(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        _fast_stamps(conn, True)
        setpoint = lambda: _setpoint(conn)
        _pump(conn, 2.0, setpoint)  # 20 Hz before the switch: OFFBOARD wants 1 s of stream (sim clock)
        conn.mav.command_long_send(
            conn.target_system,
            conn.target_component,
            M.MAV_CMD_DO_SET_MODE,
            0,
            M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            modes.OFFBOARD,
            0,
            0,
            0,
            0,
            0,
        )
        ack = _pump(
            conn, 1.0, setpoint, until=lambda m: m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_DO_SET_MODE
        )
        if ack is None or ack.result != M.MAV_RESULT_ACCEPTED:
            raise AssertionError(f"OFFBOARD refused: {ack}")
        _pump(conn, 0.3, setpoint)
        marker, sync = _timesync(conn)
        send_together(conn, _setpoint(conn), sync)
        last = _sim_time_of(conn, marker)
        react = _stamp_after(
            conn,
            lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and m.custom_mode == LOITER,
            timeout=timeout_s + 3.0,
        )
    finally:
        _fast_stamps(conn, False)
        command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        command(conn, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.STABILIZED)
        set_param(conn, "COM_OF_LOSS_T", 1.0)
    return Reaction("offboard setpoints lost", timeout_s, react - last, step_s + 2e-6, "simulation")


def ground_station_loss(conn, timeout_s: float = 1.0, step_s: float = 1e-3) -> Reaction:
    """Time from the last GCS heartbeat to the ground-station failsafe
    (NAV_DLL_ACT = 1: HOLD), against COM_DL_LOSS_T. Checked at every state:
    the margin is one step, plus 2 us for the stamps' rounding."""
    set_param(conn, "COM_DL_LOSS_T", timeout_s)
    set_param(conn, "NAV_DLL_ACT", 1, INT32)
    _fast_stamps(conn, True)
    beat = conn.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    try:
        accepted(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        _pump(conn, 0.9, lambda: beat, period_s=0.3)
        marker, sync = _timesync(conn)
        send_together(conn, beat, sync)
        last = _sim_time_of(conn, marker)
        react = _stamp_after(
            conn, lambda m: m.get_type() == "STATUSTEXT" and "ground station lost" in m.text, timeout=timeout_s + 3.0
        )
    finally:
        _fast_stamps(conn, False)
        command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        set_param(conn, "NAV_DLL_ACT", 0, INT32)
        conn.mav.send(beat)  # regained
        command(conn, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.STABILIZED)
        set_param(conn, "COM_DL_LOSS_T", 5.0)
    return Reaction("ground station lost", timeout_s, react - last, step_s + 2e-6, "simulation")


def sim_pid(pair: Pair) -> int:
    sims = [pid for pid, cmd in child_processes(pair.proc.pid).items() if " sim " in f" {cmd} "]
    if len(sims) != 1:
        raise AssertionError(f"expected one SITL child of the launcher, found {sims}")
    return sims[0]


def sitl_link_quiet(pair: Pair, conn, timeout_s: float = 0.2, slack_s: float = 0.05):
    """Wall time from stopping the SITL (SIGSTOP) to "SITL link lost", against
    ``sim_timeout_s``. The autopilot looks at the wall clock every
    ``timeout_s / 2`` while no state comes, so it reacts within that tick
    after the timeout; ``slack_s`` is for the 2-core machine's scheduling.
    Returns the Reaction and, while the link was down, the answer to a
    forced arm: (result, STATUSTEXTs)."""
    pid = sim_pid(pair)
    while conn.recv_match(blocking=False) is not None:  # read what is queued: the clock starts now
        pass
    os.kill(pid, signal.SIGSTOP)
    t_stop = time.monotonic()
    try:
        lost = wait_for(conn, "STATUSTEXT", 3.0, lambda m: "SITL link lost" in m.text)
        t_lost = time.monotonic()
        if lost is None:
            raise TimeoutError("no 'SITL link lost' within 3 s of stopping the SITL")
        forced = answer(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196)
    finally:
        os.kill(pid, signal.SIGCONT)
    if wait_for(conn, "STATUSTEXT", 3.0, lambda m: "SITL link regained" in m.text) is None:
        raise TimeoutError("no 'SITL link regained' after the SITL went on")
    # the last state left the SITL at most one step (1 ms) before the stop, so
    # the time from it is up to 1 ms more than the time from the stop
    reaction = Reaction("SITL link quiet", timeout_s, t_lost - t_stop, timeout_s / 2 + slack_s, "wall", early_s=1e-3)
    return reaction, forced


def connect(pair: Pair):
    """The pair's ground link, with a socket buffer that holds a second of
    1 kHz telemetry while the test does something else."""
    conn = pair.connect()
    conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    return conn


def main(argv=None) -> int:
    import argparse
    import json

    ap = argparse.ArgumentParser(prog="python -m tests.e2e.failsafe_times", description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="also write the figures to FILE (read by ppc_mav.docs_bench)")
    args = ap.parse_args(argv)
    with Pair() as pair:
        conn = connect(pair)
        try:
            figures = [
                offboard_loss(conn),
                offboard_loss(conn, 1.0),
                ground_station_loss(conn),
                sitl_link_quiet(pair, conn)[0],
            ]
        finally:
            conn.close()
    for r in figures:
        print(r.line(), "" if r.within else "  OUTSIDE")
    if args.json:
        rows = [dict(vars(r), within=r.within) for r in figures]
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0 if all(r.within for r in figures) else 1


if __name__ == "__main__":
    raise SystemExit(main())
