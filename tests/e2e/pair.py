"""Start the real SITL pair (two processes) for a test and stop it after.

Each test uses its own instance number, so its ports (14550 + i, 18570 + i,
4560 + 10 i, ...) do not collide with another test's or with a pair a
developer left running on instance 0 (:func:`_free_instances`).
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"


#: instances the helper hands out, 0..239: the system id, 1 + instance, must stay within
#: MAVLink's 1..250, also for a test that flies a few vehicles from its instance on
INSTANCES = 240


def _free_instances(start: int):
    """Instances for this test process, from ``start`` on and round again
    from 0 (a whole e2e run takes about a hundred; one that ran past 249
    gave its vehicles system id 251, which the autopilot refuses): only those
    ``i`` with ``i % 20 < 10``, since instance ``i + 10`` streams to 14540 +
    i + 10, the ground port 14550 + i a test's client of instance ``i``
    listens on (two test processes on one machine met that way); and only
    those whose ports, the pair's and its clients', no other program holds
    now (an instance whose pair has stopped is free again)."""
    from ppc_mav.autopilot.config import AutopilotConfig
    from ppc_mav.ports import in_use, pair_ports

    base = AutopilotConfig()
    idle = 0
    for n in itertools.count():
        i = (start + n) % INSTANCES
        ap = base.for_instance(i)
        ports = [p for p, _ in pair_ports(ap)] + [ap.gcs_remote_port, ap.api_remote_port]
        if i % 20 < 10 and not any(in_use(p) for p in ports):
            idle = 0
            yield i
        else:
            idle += 1
            if idle > INSTANCES:
                raise RuntimeError(f"no instance below {INSTANCES} has all its UDP ports free")


_instances = _free_instances(3 + (os.getpid() % 20) * 5)
_log_dirs: list[tempfile.TemporaryDirectory] = []


def log_dir_args() -> list[str]:
    """``["--log-dir", D]`` for an autopilot a test starts by hand: D a temporary folder
    removed when the test process ends, so its onboard ULogs do not go to ./log of whoever
    runs the tests."""
    d = tempfile.TemporaryDirectory(prefix="ppc-mav-e2e-log-")
    _log_dirs.append(d)
    return ["--log-dir", d.name]


class Pair:
    def __init__(
        self,
        config: str = "paper_case1_inverse_law.toml",
        *,
        speed: float = 1.0,
        autostart: str | None = None,
        extra: list[str] | None = None,
    ):
        self.instance = next(_instances)
        self.config = str(CONFIGS / config)
        cmd = [
            sys.executable,
            "-m",
            "ppc_mav.cli",
            "sitl",
            self.config,
            "--instance",
            str(self.instance),
            "--speed",
            str(speed),
        ]
        if autostart:
            cmd += ["--autostart", autostart]
        cmd += extra or []
        # its onboard ULogs in a folder of its own, removed with the pair (not ./log of whoever runs the tests)
        self.log_dir = None
        if "--log-dir" not in cmd:
            self.log_dir = tempfile.TemporaryDirectory(prefix=f"ppc-mav-pair{self.instance}-")
            cmd += ["--log-dir", self.log_dir.name]
        self.cmd = cmd
        self.proc = None
        self.sysid = 1 + self.instance
        self.gcs_port = 14550 + self.instance
        self.api_port = 14540 + self.instance

    def start(self):
        self.proc = subprocess.Popen(
            self.cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )
        return self

    def connect(self, port: int | None = None, timeout: float = 20.0):
        """A pymavlink connection that listens where the vehicle sends, after its first heartbeat."""
        m = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port or self.gcs_port}", source_system=255, source_component=190, dialect="common"
        )
        hb = m.wait_heartbeat(timeout=timeout)
        if hb is None:
            raise TimeoutError(f"no heartbeat from instance {self.instance} in {timeout} s:\n{self.output()}")
        m.target_system, m.target_component = hb.get_srcSystem(), hb.get_srcComponent()
        return m

    def output(self) -> str:
        if self.proc is None or self.proc.poll() is None:
            return "(still running)"
        return self.proc.stdout.read()

    def stop(self, timeout: float = 10.0) -> int:
        if self.proc is None:
            return 0
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            raise
        finally:
            if self.log_dir is not None and self.proc.poll() is not None:
                self.log_dir.cleanup()
        return self.proc.returncode

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def _stash(conn) -> list:
    if not hasattr(conn, "_stash"):
        conn._stash = []
    return conn._stash


def wait_for(conn, kind: str, timeout: float = 5.0, cond=lambda m: True):
    """The next ``kind`` message satisfying ``cond``, including those that
    :func:`command` read past while it listened for duplicate ACKs."""
    stash = _stash(conn)
    for i, m in enumerate(stash):
        if m.get_type() == kind and cond(m):
            del stash[: i + 1]
            return m
    stash.clear()
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type=kind, blocking=True, timeout=max(0.01, end - time.monotonic()))
        if m is not None and cond(m):
            return m
    return None


def command(conn, cmd: int, *params, timeout: float = 3.0):
    """COMMAND_LONG and its COMMAND_ACK(s) within ``timeout`` (a list)."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(conn.target_system, conn.target_component, cmd, 0, *p)
    acks = []
    end = time.monotonic() + timeout
    stash = _stash(conn)
    stash.clear()
    while time.monotonic() < end:
        m = conn.recv_match(blocking=True, timeout=0.1)
        if m is None:
            continue
        if m.get_type() == "COMMAND_ACK" and m.command == cmd:
            acks.append(m)
            if len(acks) == 1:
                end = min(end, time.monotonic() + 0.5)  # listen on a little for duplicates
        elif acks and m.get_type() not in (
            "ATTITUDE",
            "ATTITUDE_QUATERNION",
            "DEBUG_FLOAT_ARRAY",
            "NAMED_VALUE_FLOAT",
            "HIL_STATE_QUATERNION",
        ):
            stash.append(m)  # a reply that came with the ACK: keep it for wait_for
    return acks


def child_processes(pid: int) -> dict[int, str]:
    """The live child processes of ``pid`` as {pid: command line}, from /proc."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:
            continue  # gone meanwhile
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) ": state, ppid, ...
        if int(fields[1]) == pid and fields[0] != "Z":
            out[int(entry.name)] = cmdline
    return out


def alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


def config_with(tmp_path, base: str, toml: str) -> Path:
    """A copy of ``configs/base`` with the TOML tables ``toml`` appended
    (tables the base file does not have, e.g. ``[autopilot]``)."""
    path = Path(tmp_path) / f"{Path(base).stem}_{abs(hash(toml)) % 10**8}.toml"
    path.write_text((CONFIGS / base).read_text() + "\n" + toml)
    return path


def send_together(conn, *msgs) -> None:
    """``msgs`` (pymavlink messages) packed by ``conn`` into ONE datagram, sent
    where ``conn`` sends (the vehicle's ground link): the vehicle handles them
    at the same simulation time."""
    data = b""
    for msg in msgs:
        data += msg.pack(conn.mav)
        conn.mav.seq = (conn.mav.seq + 1) % 256
    conn.write(data)


_confirmations = itertools.count(1)


def drain(conn) -> None:
    """Read and drop what is queued on ``conn``. Before a request whose reply
    matters: a socket buffer left full while the test did something else
    would drop the reply, which comes within a millisecond."""
    while conn.recv_match(blocking=False) is not None:
        pass
    _stash(conn).clear()


def answer(conn, cmd: int, *params, timeout: float = 3.0) -> tuple[list[int], list[str]]:
    """(results of the COMMAND_ACKs, STATUSTEXTs) for one COMMAND_LONG. Each
    call is a new request with its own confirmation number, so the vehicle
    does not take it for a network duplicate of the last one. The vehicle's
    STATUSTEXT about a command comes before its ACK; texts are collected
    from the send until 0.3 s after the ACK."""
    p = list(params) + [0.0] * (7 - len(params))
    drain(conn)
    conn.mav.command_long_send(conn.target_system, conn.target_component, cmd, next(_confirmations) % 256, *p)
    acks, texts = [], []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.1)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        elif m.command == cmd:
            acks.append(m.result)
            end = min(end, time.monotonic() + 0.3)
    return acks, texts


def read_with_pymavlink(path) -> list:
    """Every message of a tlog, read by pymavlink's own log reader."""
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    msgs = []
    while (m := conn.recv_match()) is not None:
        msgs.append(m)
    conn.close()
    return msgs
