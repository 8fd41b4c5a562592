"""A random-byte flood on every port the autopilot listens on: the 1 Hz
heartbeat and the lockstep control loop carry on. Loopback only, bounded in
count and time; the figures are printed."""

from __future__ import annotations

import random
import re
import socket
import subprocess
import sys
import threading
import time

import pytest
from pymavlink import mavutil

from .pair import CONFIGS, _instances, log_dir_args

pytestmark = pytest.mark.timeout(120)
CLI = [sys.executable, "-m", "ppc_mav.cli"]


def flood(ports, seconds, stop, stats, seed=7, max_datagrams=60000):
    rng = random.Random(seed)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    end = time.monotonic() + seconds
    while time.monotonic() < end and not stop.is_set() and stats["datagrams"] < max_datagrams:
        data = rng.randbytes(rng.randint(1, 280))
        try:
            s.sendto(data, ("127.0.0.1", rng.choice(ports)))
        except OSError:
            pass
        stats["datagrams"] += 1
        stats["bytes"] += len(data)
        if stats["datagrams"] % 50 == 0:
            time.sleep(0.001)  # about 20-40k datagrams/s: hostile, but leaves the machine usable
    s.close()


def test_flood_does_not_stop_heartbeat_or_control_loop():
    instance = next(_instances)
    seconds = 6.0
    pair = subprocess.Popen(
        CLI
        + [
            "sitl",
            str(CONFIGS / "paper_case1_inverse_law.toml"),
            "--instance",
            str(instance),
            "--autostart",
            "mission",
            "--duration",
            str(seconds + 2),
            *log_dir_args(),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14550 + instance}", source_system=255)
    assert conn.wait_heartbeat(timeout=20) is not None
    ports = [18570 + instance, 14580 + instance, 4561 + 10 * instance]
    stats = {"datagrams": 0, "bytes": 0}
    stop = threading.Event()
    flooder = threading.Thread(target=flood, args=(ports, seconds, stop, stats))
    t0 = time.monotonic()
    flooder.start()
    beats = []
    attitudes = []
    while time.monotonic() - t0 < seconds:
        m = conn.recv_match(type=["HEARTBEAT", "ATTITUDE"], blocking=True, timeout=0.5)
        if m is None:
            continue
        (beats if m.get_type() == "HEARTBEAT" else attitudes).append(m)
    stop.set()
    flooder.join()
    out, _ = pair.communicate(timeout=60)
    conn.close()
    assert pair.returncode == 0, out
    m = re.search(r"after (\d+) steps in ([\d.]+) s wall \((\d+) steps/s", out)
    print(
        f"\nflood: {stats['datagrams']} datagrams, {stats['bytes']} bytes in {seconds} s on 3 ports; "
        f"heartbeats seen {len(beats)}; ATTITUDE seen {len(attitudes)}; SITL {m.group(0) if m else '?'}"
    )
    assert len(beats) >= seconds - 2  # 1 Hz, allowing for the edges of the window
    assert len(attitudes) > 25 * seconds  # the 50 Hz stream kept flowing (control loop alive)
    assert stats["datagrams"] > 10000  # it really was a flood
    assert m is not None and int(m.group(1)) == int(round((seconds + 2) * 1000))  # every step ran
