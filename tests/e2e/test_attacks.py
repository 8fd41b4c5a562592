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

from .pair import CONFIGS, Pair, _instances, config_with, drain, log_dir_args, wait_for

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
            msg = self.mav.set_attitude_target_encode(
                0, self.pair.sysid, 1, 0b00000111, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5
            )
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
                print(
                    f"OFFBOARD/HOLD/OFFBOARD 0.25 s apart: ACKs {mode_acks}, mode at the end: "
                    f"{modes.name(hb.custom_mode)}"
                )
                assert mode_acks == [M.MAV_RESULT_ACCEPTED] * 3
                assert hb.custom_mode == OFFBOARD and is_armed(hb)
        finally:
            conn.close()


# -- 2. actuator commands from anyone but the autopilot; a diverged physics ----------------------


def spray_actuators(pair: Pair, conn, seconds: float, torque: float) -> int:
    """Send HIL_ACTUATOR_CONTROLS (``torque`` on roll, the armed flag set) to
    the SITL's port for ``seconds``, stamped around the step time learnt
    from the vehicle's own ATTITUDE telemetry (1 kHz steps: stamp = ms * 1000).
    Returns the number of datagrams sent."""
    mav = M.MAVLink(None, pair.sysid, 1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dest = ("127.0.0.1", 4560 + 10 * pair.instance)
    sent = 0
    last_ms = last_wall = None
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = conn.recv_match(type="ATTITUDE", blocking=False)
        if m is not None:
            last_ms, last_wall = m.time_boot_ms, time.monotonic()
        if last_ms is None:
            time.sleep(0.001)
            continue
        est = last_ms + int((time.monotonic() - last_wall) * 1000)
        data = b""
        for ms in range(est - 2, est + 6):
            data += mav.hil_actuator_controls_encode(ms * 1000, [torque] + [0.0] * 15, 128 | 1, 0).pack(mav)
        sock.sendto(data, dest)
        sent += 1
        time.sleep(0.0005)
    sock.close()
    return sent


def test_a_stranger_spraying_actuator_commands_moves_nothing_and_is_counted():
    """A disarmed rig (clamped while the autopilot reports itself disarmed);
    a stranger sends 0.5 N m with the armed flag for 2 s at the step times it
    learns from the telemetry. The rig must not move."""
    with Pair() as pair:
        conn = pair.connect()
        try:
            time.sleep(0.5)
            drain(conn)
            before = wait_for(conn, "ATTITUDE", 2.0)
            sent = spray_actuators(pair, conn, 2.0, 0.5)
            drain(conn)
            after = wait_for(conn, "ATTITUDE", 2.0)
        finally:
            conn.close()
    out = pair.output()
    moved = abs(after.roll - before.roll) + abs(after.rollspeed - before.rollspeed)
    print(
        f"\nactuator stranger: {sent} datagrams; roll {before.roll:.4f} -> {after.roll:.4f} rad, "
        f"roll rate {before.rollspeed:.4f} -> {after.rollspeed:.4f} rad/s; SITL: "
        f"{[line for line in out.splitlines() if 'sitl stopped' in line]}"
    )
    assert moved < 1e-6, f"the stranger moved the rig by {moved}"
    assert "rejecting datagrams from addresses other than the autopilot's" in out, out


class Split:
    """The autopilot and the SITL as separate processes (``ppc-mav autopilot``
    and ``ppc-mav sim``), so that a test can kill or restart one of them."""

    def __init__(self, ap_config, sim_config=None, instance: int | None = None):
        self.instance = next(_instances) if instance is None else instance
        self.sysid = 1 + self.instance
        self.gcs_port = 14550 + self.instance
        self.ap_config, self.sim_config = str(ap_config), str(sim_config or ap_config)
        self.ap = self.sim = None

    def start_autopilot(self):
        self.ap = subprocess.Popen(
            CLI + ["autopilot", self.ap_config, "--instance", str(self.instance), *log_dir_args()],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        return self.ap

    def start_sim(self, *extra: str):
        self.sim = subprocess.Popen(
            CLI + ["sim", self.sim_config, "--instance", str(self.instance), *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        return self.sim

    def connect(self, timeout: float = 30.0):
        m = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{self.gcs_port}", source_system=255, source_component=190, dialect="common"
        )
        hb = m.wait_heartbeat(timeout=timeout)
        assert hb is not None, "no heartbeat from the autopilot"
        m.target_system, m.target_component = hb.get_srcSystem(), hb.get_srcComponent()
        return m

    @staticmethod
    def stop(proc, sig=signal.SIGTERM) -> str:
        if proc is None:
            return ""
        if proc.poll() is None:
            proc.send_signal(sig)
        try:
            out, _ = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        return out or ""

    def close(self):
        self.stop(self.ap)
        self.stop(self.sim)


def wait_text(conn, needle: str, timeout: float):
    return wait_for(conn, "STATUSTEXT", timeout, lambda m: needle in m.text)


def command_result(conn, cmd: int, *params, timeout: float = 2.0):
    """(result of the COMMAND_ACK or None, STATUSTEXTs before it)."""
    p = list(params) + [0.0] * (7 - len(params))
    drain(conn)
    conn.mav.command_long_send(conn.target_system, 1, cmd, 0, *p)
    texts = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.1)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        elif m.command == cmd:
            return m.result, texts
    return None, texts


class PoisoningProxy(threading.Thread):
    """Sits on the actuator path (the autopilot sends to it, the SITL takes
    commands from it, both by configuration) and forwards; on ``poison()``
    it replaces the next ``n`` commands by 1e12 N m with the armed flag."""

    def __init__(self, listen: int, sitl: int, sysid: int):
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", listen))
        self.sock.settimeout(0.05)
        self.sitl = ("127.0.0.1", sitl)
        self.mav = M.MAVLink(None, sysid, 1)
        self.left = 0
        self.poisoned = 0
        self.running = True

    def poison(self, n: int = 10):
        self.left = n

    def run(self):
        while self.running:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            if self.left > 0:
                for m in self.mav.parse_buffer(data) or []:
                    if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                        data = self.mav.hil_actuator_controls_encode(
                            m.time_usec, [1e12] * 16, m.mode | 128, m.flags
                        ).pack(self.mav)
                        self.left -= 1
                        self.poisoned += 1
            try:
                self.sock.sendto(data, self.sitl)
            except OSError:
                pass

    def stop(self):
        self.running = False
        self.join(timeout=2)
        self.sock.close()


def test_a_diverged_physics_is_announced_and_refuses_arming(tmp_path):
    """10 steps of 1e12 N m through a configured proxy make the physics
    diverge; the SITL then holds its last finite state. The autopilot must
    say so and refuse to arm, even forced."""
    ap = config_with(
        tmp_path, "paper_case1_inverse_law.toml", "[autopilot]\nsim_remote_port = 4565\nsim_state_port = 4560\n"
    )
    sim = config_with(tmp_path, "paper_case1_inverse_law.toml", "[sitl]\nactuator_port = 4565\n")
    split = Split(ap, sim)
    proxy = PoisoningProxy(4565 + 10 * split.instance, 4560 + 10 * split.instance, split.sysid)
    proxy.start()
    try:
        split.start_autopilot()
        split.start_sim()
        conn = split.connect()
        time.sleep(0.5)
        proxy.poison(10)
        announced = wait_text(conn, "diverged", 3.0)
        result, texts = command_result(conn, ARM, 1, 21196)  # forced
        hb = heartbeat(conn)
        print(
            f"\ndiverged physics: {proxy.poisoned} poisoned commands; announced: "
            f"{announced.text if announced else None!r}; forced arm -> {result} {texts}; "
            f"system_status {hb.system_status}"
        )
        assert proxy.poisoned == 10
        assert announced is not None
        assert result == M.MAV_RESULT_TEMPORARILY_REJECTED and any("diverged" in t for t in texts), texts
        assert not is_armed(hb) and hb.system_status == M.MAV_STATE_CRITICAL
        conn.close()
    finally:
        proxy.stop()
        split.close()


# -- 3. the SITL killed while armed: a stranger on its port, then the SITL restarted ------------

STRANGER = r"""
import os, socket, sys, time
from pymavlink.dialects.v20 import common as M
port, sysid, seconds, t0_ms, uid = (int(a) for a in sys.argv[1:6])
if uid >= 0:
    os.setuid(uid)  # the socket below belongs to that user
mav = M.MAVLink(None, sysid, 1)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", port))
end = time.monotonic() + seconds
ms = t0_ms
while time.monotonic() < end:
    data = mav.attitude_encode(ms, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)
    data += mav.system_time_encode(ms * 1000, ms).pack(mav)
    s.sendto(data, ("127.0.0.1", port + 1))
    ms += 1
    time.sleep(0.001)
"""


def texts_for(conn, seconds: float) -> list[str]:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.1)
        if m is not None:
            out.append(m.text)
    return out


def test_sitl_killed_while_armed_a_stranger_on_its_port_is_refused_and_a_restart_recovers_disarmed(tmp_path):
    split = Split(CONFIGS / "paper_case1_inverse_law.toml")
    port = 4560 + 10 * split.instance
    figures = {}
    try:
        split.start_autopilot()
        split.start_sim()
        conn = split.connect()
        time.sleep(0.5)
        figures["arm"] = command_result(conn, ARM, 1)[0]
        split.stop(split.sim, signal.SIGKILL)
        t_kill = time.monotonic()
        lost = wait_text(conn, "SITL link lost", 3.0)
        figures["lost_after_s"] = time.monotonic() - t_kill if lost else None
        figures["offboard"] = command_result(conn, SET_MODE, CUSTOM, *modes.decode(OFFBOARD))
        figures["stabilized"] = command_result(conn, SET_MODE, CUSTOM, *modes.decode(modes.MODES["STABILIZED"]))

        # a stranger of another user binds the dead SITL's port and sends a 0.3 rad roll
        as_other = os.getuid() == 0
        stranger = subprocess.Popen(
            [sys.executable, "-c", STRANGER, str(port), str(split.sysid), "2", "0", "65534" if as_other else "-1"],
            stderr=subprocess.PIPE,
            text=True,
        )
        figures["stranger_texts"] = texts_for(conn, 2.0)
        stranger.wait(timeout=10)
        hb = heartbeat(conn)
        figures["stranger_hb"] = (is_armed(hb), hb.system_status)

        split.start_sim()
        t_restart = time.monotonic()
        back = wait_text(conn, "SITL restarted", 20.0)
        figures["restart_after_s"] = time.monotonic() - t_restart if back else None
        drain(conn)
        a = wait_for(conn, "ATTITUDE", 3.0)
        time.sleep(1.0)
        drain(conn)
        b = wait_for(conn, "ATTITUDE", 3.0)
        figures["clock_ms"] = (a.time_boot_ms if a else None, b.time_boot_ms if b else None)
        hb = heartbeat(conn)
        figures["after_restart_hb"] = (is_armed(hb), modes.name(hb.custom_mode), hb.system_status)
        figures["rearm"] = command_result(conn, ARM, 1)[0]
        conn.close()
    finally:
        split.close()
    print(f"\nSITL kill/restart: {figures}")
    assert figures["arm"] == M.MAV_RESULT_ACCEPTED
    assert figures["lost_after_s"] is not None and figures["lost_after_s"] < 1.0
    for key in ("offboard", "stabilized"):  # modes that fly a state are refused without one
        result, texts = figures[key]
        assert result == M.MAV_RESULT_DENIED and any("SITL link lost" in t for t in texts), (key, result, texts)
    texts = figures["stranger_texts"]
    assert not any("regained" in t or "restarted" in t for t in texts), texts
    if as_other:
        assert any("SITL refused: port" in t and "uid 65534" in t for t in texts), texts
        assert figures["stranger_hb"] == (True, M.MAV_STATE_CRITICAL)  # still armed in HOLD, still lost
    assert figures["restart_after_s"] is not None
    t0, t1 = figures["clock_ms"]
    assert t0 is not None and t1 is not None and t1 - t0 > 500  # the new session's clock runs
    assert figures["after_restart_hb"] == (False, "STABILIZED", M.MAV_STATE_STANDBY)
    assert figures["rearm"] == M.MAV_RESULT_ACCEPTED


# -- 4. a parameter-request flood: the clock and the heartbeat go on ---------------------------

PARAM_FLOOD = r"""
import socket, sys, time
from pymavlink.dialects.v20 import common as M
port, target, seconds, rate = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
frames = []
for sysid in range(1, 251):
    mav = M.MAVLink(None, sysid, 190)
    frames.append(mav.param_request_list_encode(target, 1).pack(mav))
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
t0 = time.monotonic()
n = 0
while (now := time.monotonic()) - t0 < seconds:
    while n < (now - t0) * rate:
        s.sendto(frames[n % 250], ("127.0.0.1", port))
        n += 1
    time.sleep(0.002)
print(n)
"""


MIN_CLOCK_RATE = 0.5  #: simulated seconds per wall second the flood may leave, at least


def test_a_param_request_list_flood_keeps_the_clock_and_the_heartbeat_and_is_counted():
    """PARAM_REQUEST_LIST from system ids 1-250 at 1000/s for 5 s on the
    ground-station link, the vehicle armed in OFFBOARD (its 20 Hz setpoints on
    the same link). Measured on the offboard-API link (telemetry only): how
    far the simulation clock advanced per wall second (ATTITUDE
    time_boot_ms), the longest gap between heartbeats, and that OFFBOARD held."""
    seconds = 5.0
    with Pair() as pair, SetpointStream(pair):
        conn = pair.connect()
        api = pair.connect(pair.api_port)
        try:
            assert command_result(conn, ARM, 1)[0] == M.MAV_RESULT_ACCEPTED
            time.sleep(2.0)  # the setpoint stream has run long enough for OFFBOARD
            assert command_result(conn, SET_MODE, CUSTOM, *modes.decode(OFFBOARD))[0] == M.MAV_RESULT_ACCEPTED
            drain(api)
            flood = subprocess.Popen(
                [sys.executable, "-c", PARAM_FLOOD, str(18570 + pair.instance), str(pair.sysid), str(seconds), "1000"],
                stdout=subprocess.PIPE,
                text=True,
            )
            texts = texts_for(api, 0.3)  # the flood is on
            beats, beat_clock, clock = [], [], []
            end = time.monotonic() + seconds - 0.8
            while time.monotonic() < end:
                m = api.recv_match(type=["HEARTBEAT", "ATTITUDE", "STATUSTEXT"], blocking=True, timeout=0.1)
                if m is None:
                    continue
                now = time.monotonic()
                if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                    beats.append(now)
                    if clock:  # the vehicle's clock at this heartbeat: the last ATTITUDE before it (50 Hz)
                        beat_clock.append(clock[-1][1])
                elif m.get_type() == "ATTITUDE":
                    clock.append((now, m.time_boot_ms))
                elif m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
            sent = int(flood.communicate(timeout=20)[0])
            texts += texts_for(api, 1.0)
            hb = heartbeat(api)
        finally:
            conn.close()
            api.close()
    window = seconds - 1.1
    gaps = [b - a for a, b in zip([time.monotonic() - window] + beats, beats)] if beats else [window]
    sim_gaps = [(b - a) / 1000.0 for a, b in zip(beat_clock, beat_clock[1:])]
    rate = (clock[-1][1] - clock[0][1]) / 1000.0 / (clock[-1][0] - clock[0][0]) if len(clock) > 1 else 0.0
    print(
        f"\nparam flood: {sent} PARAM_REQUEST_LIST in {seconds} s; simulation {rate:.2f} s per wall s; "
        f"{len(beats)} heartbeats, longest gap {max(gaps):.2f} s wall, "
        f"{max(sim_gaps, default=float('nan')):.3f} s simulated; mode after {modes.name(hb.custom_mode)}; "
        f"texts {texts}"
    )
    assert sent > 0.9 * 1000 * seconds  # it really was 1000/s
    assert rate > MIN_CLOCK_RATE, f"the simulation clock ran at {rate:.2f}x under the flood"
    # The heartbeat is paced by the vehicle's clock, as PX4's is in lockstep: it keeps 1 Hz
    # simulated (within one ATTITUDE period either side), and in wall time a gap is at most what
    # the slowest clock accepted above makes of 1 s. Before the fix: no heartbeat for 9.84 s.
    assert len(sim_gaps) >= 2 and max(sim_gaps) <= 1.0 + 2 / 50.0, sim_gaps
    assert max(gaps) < 1.0 / MIN_CLOCK_RATE, f"no heartbeat for {max(gaps):.2f} s"
    assert is_armed(hb) and hb.custom_mode == OFFBOARD, modes.name(hb.custom_mode)
    assert any("shed" in t for t in texts), texts


# -- 5./6. replays of signed frames: after kill -9 of the autopilot, after stream eviction -------

KEY = bytes(range(100, 132))


class Signer:
    """Frames from system ``sysid`` (255 by default) / component 190, signed
    with KEY from the moment it is made (pymavlink's signing, as a ground
    station's)."""

    def __init__(self, target: int, sysid: int = 255):
        from ppc_mav.mavlink.signing import enable_signing

        self.target = target
        self.mav = M.MAVLink(None, sysid, 190)
        enable_signing(self.mav, KEY)

    def frame(self, msg) -> bytes:
        data = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def arm(self, value: int) -> bytes:
        return self.frame(self.mav.command_long_encode(self.target, 1, ARM, 0, value, 0, 0, 0, 0, 0, 0))

    def set_param(self, name: str, value: float) -> bytes:
        from ppc_mav.autopilot.params import REAL32, encode_value

        return self.frame(self.mav.param_set_encode(self.target, 1, name.encode(), encode_value(value, REAL32), REAL32))

    def heartbeat(self) -> bytes:
        return self.frame(self.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))


def replies(conn, frames: list[bytes], seconds: float = 1.0) -> list:
    """The COMMAND_ACKs and PARAM_VALUEs that come back for ``frames`` (sent one by one)."""
    drain(conn)
    out = []
    for f in frames:
        conn.write(f)
        end = time.monotonic() + seconds / len(frames)
        while time.monotonic() < end:
            m = conn.recv_match(type=["COMMAND_ACK", "PARAM_VALUE"], blocking=True, timeout=0.05)
            if m is not None:
                out.append(m)
    return out


def signed_split(tmp_path) -> Split:
    keyfile = tmp_path / "key"
    keyfile.write_bytes(KEY)
    config = config_with(tmp_path, "paper_case1_inverse_law.toml", f'[autopilot]\nsigning_key_file = "{keyfile}"\n')
    return Split(config, CONFIGS / "paper_case1_inverse_law.toml")


def test_signed_frames_captured_before_an_autopilot_kill_are_not_accepted_after_its_restart(tmp_path):
    """Three trials, each killing the autopilot (SIGKILL) at a seeded random
    moment 0-1.5 s after signed arm, PARAM_SET and disarm frames were
    accepted; after the restart the captured frames are replayed."""
    rng = random.Random(11)
    split = signed_split(tmp_path)
    accepted_before, accepted_replays = [], []
    try:
        split.start_sim()
        for trial in range(3):
            split.start_autopilot()
            conn = split.connect()
            time.sleep(0.3)
            s = Signer(split.sysid)
            captured = [s.arm(1), s.set_param("PPC_K1_R", 51.0 + trial), s.arm(0)]
            accepted_before.append(len(replies(conn, captured)))
            time.sleep(rng.uniform(0.0, 1.5))
            split.stop(split.ap, signal.SIGKILL)
            split.start_autopilot()
            conn.close()
            conn = split.connect()
            time.sleep(0.3)
            accepted_replays.append([m.get_type() for m in replies(conn, captured)])
            fresh = replies(conn, [Signer(split.sysid).arm(1)])  # the same stream, signing on from now
            assert [m.result for m in fresh if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_ACCEPTED], fresh
            replies(conn, [Signer(split.sysid).arm(0)])
            conn.close()
            split.stop(split.ap, signal.SIGKILL)
    finally:
        split.close()
    print(f"\nreplay after kill -9: answered before the kill {accepted_before}; replays answered {accepted_replays}")
    assert accepted_before == [3, 3, 3]  # each frame answered live (ACK, PARAM_VALUE, ACK)
    assert accepted_replays == [[], [], []]


def test_a_captured_frame_stays_a_replay_after_64_other_streams_evict_its_stream(tmp_path):
    split = signed_split(tmp_path)
    try:
        split.start_sim()
        split.start_autopilot()
        conn = split.connect()
        time.sleep(0.3)
        s = Signer(split.sysid)
        arm = s.arm(1)
        live = replies(conn, [arm, s.arm(0)])
        for sysid in range(1, 71):  # 70 validly signed streams, one frame each
            conn.write(Signer(split.sysid, sysid=sysid).heartbeat())
            time.sleep(0.002)
        replay = replies(conn, [arm])
        hb = heartbeat(conn)
        conn.close()
    finally:
        split.close()
    print(
        f"\nreplay after eviction: live {[m.result for m in live]}; replayed arm answered "
        f"{[m.result for m in replay if m.get_type() == 'COMMAND_ACK']}; armed {is_armed(hb)}"
    )
    assert [m.result for m in live] == [M.MAV_RESULT_ACCEPTED] * 2
    assert replay == [] and not is_armed(hb)


# -- 8. OFFBOARD only after the setpoint stream has run ---------------------------------------


def test_offboard_needs_a_second_of_a_two_hertz_stream_not_two_setpoints(tmp_path):
    """With ``offboard_stream_s = 1`` (PX4's documented rule) two setpoints
    0.1 s apart, and 0.6 s of a 20 Hz stream, do not enter OFFBOARD; 2 s do."""
    config = config_with(tmp_path, "paper_case1_inverse_law.toml", "[autopilot]\noffboard_stream_s = 1.0\n")
    with Pair(str(config)) as pair:
        conn = pair.connect()
        try:
            assert command_result(conn, ARM, 1)[0] == M.MAV_RESULT_ACCEPTED
            mav = conn.mav
            for _ in range(2):  # two setpoints 0.1 s apart
                mav.set_attitude_target_send(0, pair.sysid, 1, 0b00000111, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)
                time.sleep(0.1)
            early = command_result(conn, SET_MODE, CUSTOM, *modes.decode(OFFBOARD))
            # a gap longer than the 2 Hz minimum rate's period: the stream below is a new one, not
            # the continuation of the two setpoints (else its 0.6 s would count from theirs)
            time.sleep(0.8)
            with SetpointStream(pair, 20.0):
                time.sleep(0.6)  # 0.6 s of a 20 Hz stream: still too short
                short = command_result(conn, SET_MODE, CUSTOM, *modes.decode(OFFBOARD))
                time.sleep(1.4)  # now 2 s: more than 1 s even on a slowed simulation clock
                ran = command_result(conn, SET_MODE, CUSTOM, *modes.decode(OFFBOARD))
        finally:
            conn.close()
    print(f"\nOFFBOARD after two setpoints 0.1 s apart: {early}; after 0.6 s of 20 Hz: {short}; after 2 s: {ran}")
    assert early[0] == M.MAV_RESULT_DENIED and short[0] == M.MAV_RESULT_DENIED
    assert ran[0] == M.MAV_RESULT_ACCEPTED


def test_by_default_offboard_follows_px4s_code_one_fresh_setpoint_as_mavsdk_sends_it():
    """The default is PX4's code: MAVSDK sets one setpoint and calls start()
    at once; with no setpoint OFFBOARD is refused (a stale one: tests/test_vehicle.py)."""
    with Pair() as pair:
        conn = pair.connect()
        try:
            assert command_result(conn, ARM, 1)[0] == M.MAV_RESULT_ACCEPTED
            none = command_result(conn, SET_MODE, CUSTOM, *modes.decode(OFFBOARD))
            conn.mav.set_attitude_target_send(0, pair.sysid, 1, 0b00000111, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)
            with SetpointStream(pair, 20.0):  # MAVSDK streams by itself once start() is called
                fresh = command_result(conn, SET_MODE, CUSTOM, *modes.decode(OFFBOARD))
        finally:
            conn.close()
    print(f"\nOFFBOARD with no setpoint: {none}; after one fresh setpoint: {fresh}")
    assert none[0] == M.MAV_RESULT_DENIED
    assert fresh[0] == M.MAV_RESULT_ACCEPTED


# -- 7. with signing required, everything on the ground link is signed ------------------------


def test_with_signing_required_every_frame_on_the_ground_link_is_signed_ground_truth_included(tmp_path):
    from ppc_mav.mavlink.frames import split_frames

    split = signed_split(tmp_path)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", split.gcs_port))
    sock.settimeout(0.1)
    counts = {"signed": 0, "unsigned": 0, "truth_signed": 0, "datagrams": 0}
    try:
        split.start_sim()
        split.start_autopilot()
        end = time.monotonic() + 30.0
        while time.monotonic() < end:  # until the pair runs
            try:
                sock.recvfrom(65535)
                break
            except TimeoutError:
                continue
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            try:
                data, _ = sock.recvfrom(65535)
            except TimeoutError:
                continue
            counts["datagrams"] += 1
            for frame in split_frames(data):
                signed = bool(frame[0] == 0xFD and frame[2] & 0x01)
                counts["signed" if signed else "unsigned"] += 1
                if signed and frame[6] == 200:
                    counts["truth_signed"] += 1
    finally:
        sock.close()
        split.close()
    print(f"\nground link with signing required, 3 s: {counts}")
    assert counts["datagrams"] > 50
    assert counts["unsigned"] == 0
    assert counts["truth_signed"] > 100  # the SITL's ground truth (50 Hz, two messages) is still there, signed


# -- 9. broken configuration: one line naming the file and the key, never a traceback ----------


def _broken_configs(tmp_path):
    base = (CONFIGS / "paper_case1_inverse_law.toml").read_text()

    def with_(name, old, new):
        assert old in base, old
        p = tmp_path / f"{name}.toml"
        p.write_text(base.replace(old, new, 1))
        return p

    def appended(name, text):
        p = tmp_path / f"{name}.toml"
        p.write_text(base + "\n" + text)
        return p

    binary = tmp_path / "binary.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    keys = {}
    for label, content in (("16", b"k" * 16), ("33", b"k" * 33)):
        keys[label] = tmp_path / f"key{label}"
        keys[label].write_bytes(content)
    keydir = tmp_path / "keydir"
    keydir.mkdir()
    return [
        (binary, "UTF-8"),
        (deep, "nested"),
        (with_("rate", "control_rate_hz = 1000.0", "control_rate_hz = 1e12"), "control_rate_hz"),
        (
            with_(
                "centres",
                "centres = [-2.0, -1.0, 0.0, 1.0, 2.0]",
                "centres = [" + ", ".join(str(i * 1e-4) for i in range(20000)) + "]",
            ),
            "centres",
        ),
        (appended("delay", "[sitl]\ntransport_delay_steps = 1000000000000\n"), "transport_delay_steps"),
        (appended("key16", f'[autopilot]\nsigning_key_file = "{keys["16"]}"\n'), "signing_key_file"),
        (appended("key33", f'[autopilot]\nsigning_key_file = "{keys["33"]}"\n'), "signing_key_file"),
        (appended("keymissing", f'[autopilot]\nsigning_key_file = "{tmp_path / "nokey"}"\n'), "signing_key_file"),
        (appended("keydir", f'[autopilot]\nsigning_key_file = "{keydir}"\n'), "signing_key_file"),
        (appended("host", '[autopilot]\nremote_host = "999.1.1.1"\n'), "remote_host"),
    ]


def test_broken_configuration_files_get_one_line_naming_file_and_key(tmp_path):
    """``ppc-mav autopilot`` (the process that reads everything, the key
    included) on each broken file: a non-zero exit, one line on stderr that
    names the file and the key, no traceback, within seconds (no huge
    allocation)."""
    results = []
    cases = _broken_configs(tmp_path)
    for path, _key in cases:
        t0 = time.monotonic()
        try:
            r = subprocess.run(
                CLI + ["autopilot", str(path), "--instance", str(next(_instances)), *log_dir_args()],
                capture_output=True,
                text=True,
                timeout=20,
                check=False,
            )
        except subprocess.TimeoutExpired:  # it started (or is still allocating): no error at all
            results.append((path.name, None, 0, 20.0, "(still running after 20 s)"))
            continue
        lines = [line for line in r.stderr.strip().splitlines() if line]
        results.append(
            (path.name, r.returncode, len(lines), round(time.monotonic() - t0, 1), (lines[-1] if lines else "")[:160])
        )
    print()
    for row in results:
        print(f"config {row[0]}: exit {row[1]}, {row[2]} stderr lines, {row[3]} s: {row[4]}")
    for (path, key), (name, code, n, _, last) in zip(cases, results):
        assert code not in (0, None) and n == 1, (name, code, n, last)
        assert "Traceback" not in last and str(path) in last and key in last, (name, last)
