"""MAVLink 2 signing end to end: the real pair with signing required (a key
file), clients over real UDP. Signed frames act; unsigned, wrongly signed,
replayed and MAVLink 1 frames do nothing and are counted (SYS_STATUS
errors_count1, STATUSTEXT by kind); a forged far-future frame does not lock
the ground station out; ``ppc-mav gcs --signing-key`` works against it."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot import modes
from ppc_mav.autopilot.params import REAL32, decode_value, encode_value
from ppc_mav.mavlink.signing import enable_signing, now_stamp, signature

from .pair import Pair, config_with, drain, wait_for

pytestmark = pytest.mark.timeout(120)
KEY = bytes(range(7, 39))
OTHER = bytes(range(8, 40))
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
LOITER = modes.MODES["AUTO.LOITER"]


@pytest.fixture(scope="module")
def signed(tmp_path_factory):
    """(pair, listener, key file): the pair requires signing; the listener is
    a plain pymavlink connection on the ground link (it reads the vehicle's
    signed frames without checking them)."""
    d = tmp_path_factory.mktemp("signing")
    keyfile = d / "key"
    keyfile.write_bytes(KEY)
    config = config_with(d, "paper_case1_inverse_law.toml", f'[autopilot]\nsigning_key_file = "{keyfile}"\n')
    pair = Pair(str(config)).start()
    try:
        conn = pair.connect()
        yield pair, conn, keyfile
        conn.close()
    finally:
        pair.stop()


class Sender:
    """Frames from system 255 / component 190, signed with ``key`` (or
    unsigned, or MAVLink 1), sent from the listener's socket."""

    def __init__(self, conn, sysid: int, key: bytes | None = None, v1: bool = False):
        self.conn, self.sysid, self.v1 = conn, sysid, v1
        self.mav = M.MAVLink(None, 255, 190)
        if key is not None:
            enable_signing(self.mav, key)

    def frame(self, msg) -> bytes:
        data = bytes(msg.pack(self.mav, force_mavlink1=self.v1))
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def send(self, *frames: bytes) -> None:
        self.conn.write(b"".join(frames))

    def arm(self, arm: int = 1, confirmation: int = 0) -> bytes:
        return self.frame(self.mav.command_long_encode(self.sysid, 1, ARM, confirmation, arm, 0, 0, 0, 0, 0, 0))

    def set_param(self, name: str, value: float) -> bytes:
        return self.frame(self.mav.param_set_encode(self.sysid, 1, name.encode(), encode_value(value, REAL32), REAL32))

    def read_param(self, name: str) -> bytes:
        return self.frame(self.mav.param_request_read_encode(self.sysid, 1, name.encode(), -1))

    def setpoint(self, roll: float = 0.0) -> bytes:
        return self.frame(
            self.mav.set_attitude_target_encode(0, self.sysid, 1, 0b01000111, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0)
        )

    def mode(self, main: int, sub: int = 0, confirmation: int = 0) -> bytes:
        return self.frame(
            self.mav.command_long_encode(
                self.sysid,
                1,
                M.MAV_CMD_DO_SET_MODE,
                confirmation,
                M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                main,
                sub,
                0,
                0,
                0,
                0,
            )
        )


def reply_value(conn, name: str) -> float:
    m = wait_for(conn, "PARAM_VALUE", 3.0, lambda m: m.param_id == name)
    assert m is not None, f"no PARAM_VALUE for {name}"
    return decode_value(m.param_value, REAL32)


def param_value(conn, good: Sender, name: str) -> float:
    """The value of ``name``, read with a signed request (no other PARAM_VALUE may be on its way)."""
    drain(conn)
    good.send(good.read_param(name))
    return reply_value(conn, name)


def set_param(conn, good: Sender, name: str, value: float) -> float:
    """The value the vehicle answers a signed PARAM_SET with."""
    drain(conn)
    good.send(good.set_param(name, value))
    return reply_value(conn, name)


def ack_for(conn, cmd: int, timeout: float = 2.0):
    return wait_for(conn, "COMMAND_ACK", timeout, lambda m: m.command == cmd)


def armed(conn) -> bool:
    hb = wait_for(conn, "HEARTBEAT", 3.0, lambda m: m.get_srcComponent() == 1)
    return bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


def test_a_client_signing_with_the_key_arms_and_sets_parameters(signed):
    pair, conn, _ = signed
    good = Sender(conn, pair.sysid, KEY)
    assert set_param(conn, good, "PPC_K1_R", 55.0) == 55.0
    good.send(good.arm(1))
    assert ack_for(conn, ARM).result == M.MAV_RESULT_ACCEPTED and armed(conn)
    good.send(good.arm(0))
    assert ack_for(conn, ARM).result == M.MAV_RESULT_ACCEPTED and not armed(conn)
    assert set_param(conn, good, "PPC_K1_R", 60.0) == 60.0


def test_unsigned_wrongly_signed_replayed_and_v1_frames_do_nothing_and_are_counted(signed):
    pair, conn, _ = signed
    good = Sender(conn, pair.sysid, KEY)
    before = wait_for(conn, "SYS_STATUS", 3.0)
    captured = good.set_param("PPC_K1_R", 43.0)
    good.send(captured)
    assert reply_value(conn, "PPC_K1_R") == 43.0
    assert set_param(conn, good, "PPC_K1_R", 44.0) == 44.0
    bad = {
        "unsigned": Sender(conn, pair.sysid),
        "badsig": Sender(conn, pair.sysid, OTHER),
        "v1": Sender(conn, pair.sysid, v1=True),
    }
    texts = []
    for who in bad.values():
        who.send(who.arm(1), who.set_param("PPC_K1_R", 7.0), who.setpoint(0.3))
    good.send(captured)  # replayed: a signed frame seen before
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        m = conn.recv_match(type=["STATUSTEXT", "COMMAND_ACK", "PARAM_VALUE"], blocking=True, timeout=0.1)
        if m is None:
            continue
        assert m.get_type() == "STATUSTEXT", f"a rejected frame was answered: {m}"
        texts.append(m.text)
    assert not armed(conn)
    assert param_value(conn, good, "PPC_K1_R") == 44.0  # neither the bad sets nor the replay took
    after = wait_for(conn, "SYS_STATUS", 3.0, lambda m: m.errors_count1 >= before.errors_count1 + 10)
    assert after is not None, "SYS_STATUS errors_count1 does not count the rejected frames"
    reports = [t for t in texts if t.startswith("sig rejected:")]
    print(
        f"\nsigning rejections: SYS_STATUS errors_count1 +{after.errors_count1 - before.errors_count1}; "
        f"last STATUSTEXT {reports[-1]!r}"
    )
    assert after.errors_count1 - before.errors_count1 == 10
    # each new kind is reported at once: the last report has them all
    last = dict(zip(reports[-1].split()[2::2], map(int, reports[-1].split()[3::2])))
    assert {k: last.get(k) for k in ("unsigned", "badsig", "v1", "replay")} == {
        "unsigned": 3,
        "badsig": 3,
        "v1": 3,
        "replay": 1,
    }, reports
    assert set_param(conn, good, "PPC_K1_R", 60.0) == 60.0


def test_unsigned_setpoints_are_no_stream(signed):
    pair, conn, _ = signed
    good, plain = Sender(conn, pair.sysid, KEY), Sender(conn, pair.sysid)
    good.send(good.arm(1, confirmation=1))
    assert ack_for(conn, ARM).result == M.MAV_RESULT_ACCEPTED
    try:
        for _ in range(12):
            plain.send(plain.setpoint())
            time.sleep(0.05)
        good.send(good.mode(modes.OFFBOARD))
        assert ack_for(conn, M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_DENIED  # no running stream
        for _ in range(40):  # a signed stream that runs for more than the second OFFBOARD wants
            good.send(good.setpoint())
            time.sleep(0.05)
            drain(conn)  # 2 s of telemetry unread would fill the socket buffer and drop the ACK
        good.send(good.mode(modes.OFFBOARD, confirmation=1))
        assert ack_for(conn, M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_ACCEPTED
        # now only unsigned setpoints: the stream is lost after COM_OF_LOSS_T (1 s)
        t0 = time.monotonic()
        hold = None
        while hold is None and time.monotonic() - t0 < 4.0:
            plain.send(plain.setpoint())
            hold = wait_for(conn, "HEARTBEAT", 0.05, lambda m: m.get_srcComponent() == 1 and m.custom_mode == LOITER)
        assert hold is not None, "unsigned setpoints kept the OFFBOARD stream alive"
        assert time.monotonic() - t0 > 0.9
    finally:
        good.send(good.arm(0, confirmation=2))
        ack_for(conn, ARM)
        good.send(good.mode(modes.STABILIZED, confirmation=2))


def test_a_forged_far_future_frame_does_not_lock_out_the_ground_station(signed):
    pair, conn, _ = signed
    good = Sender(conn, pair.sysid, KEY)
    frame = good.set_param("PPC_K1_R", 9.0)
    body = frame[:-12] + (now_stamp() + 10**12).to_bytes(6, "little")  # same stream, about 4 months ahead
    good.send(body + signature(OTHER, body))
    assert set_param(conn, good, "PPC_K1_R", 58.0) == 58.0  # the real station, on its own clock
    assert set_param(conn, good, "PPC_K1_R", 60.0) == 60.0


def gcs(pair, *args, key=None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "ppc_mav.cli", "gcs", "--url", f"udpin:127.0.0.1:{pair.api_port}", "--timeout", "10"]
    if key is not None:
        cmd += ["--signing-key", str(key)]
    # as from a shell: pymavlink sets MAVLINK20 in the environment of a process
    # that has heard MAVLink 2 (this one), and a child that inherits it starts
    # in MAVLink 2, which hides how a fresh process negotiates
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
    return subprocess.run(cmd + list(args), capture_output=True, text=True, timeout=60, env=env, check=False)


def test_ppc_mav_gcs_signs_with_the_key_and_gets_nowhere_without_it(signed):
    pair, conn, keyfile = signed
    r = gcs(pair, "param", "set", "PPC_K1_R", "52", key=keyfile)
    assert r.returncode == 0, r.stderr
    # a sender made now: the tool signed on the same stream (system 255,
    # component 190, link 0) with later timestamps than an older sender's
    good = Sender(conn, pair.sysid, KEY)
    assert param_value(conn, good, "PPC_K1_R") == 52.0
    r = gcs(pair, "param", "set", "PPC_K1_R", "53")
    assert r.returncode == 1 and "PPC_K1_R" in r.stderr, r
    assert param_value(conn, good, "PPC_K1_R") == 52.0
    assert set_param(conn, good, "PPC_K1_R", 60.0) == 60.0
