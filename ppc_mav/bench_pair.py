"""Lockstep throughput of the SITL pair against the bare floor (printed figures).

The floor: two processes ping-ponging the same two messages the pair
exchanges (ATTITUDE + SYSTEM_TIME one way, HIL_ACTUATOR_CONTROLS back) with
pymavlink over loopback UDP, waiting in ``select`` as the pair does, with no
physics and no controller. The pair: ``ppc-mav sitl`` as fast as possible in
lockstep, its steps per second as the SITL measures them.
"""

from __future__ import annotations

import re
import select
import socket
import subprocess
import sys
import time

from .mavlink.codec import Codec

RESPONDER = r"""
import select, socket, sys
from ppc_mav.mavlink.codec import Codec
port, peer, spin = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "spin"
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", port))
s.setblocking(not spin)
c = Codec(1, 1)
controls = [0.0] * 16
while True:
    if spin:
        while True:
            try:
                data, _ = s.recvfrom(65535)
                break
            except BlockingIOError:
                pass
    else:
        select.select([s], [], [])
        data, _ = s.recvfrom(65535)
    msgs = c.parse_datagram(data)
    if not msgs:
        break
    stamp = [m for m in msgs if m.get_type() == "SYSTEM_TIME"][0].time_unix_usec
    s.sendto(c.encode(c.mav.hil_actuator_controls_encode(stamp, controls, 129, 0)), ("127.0.0.1", peer))
"""


def _wait(sock, spin: bool):
    if spin:
        while True:
            try:
                return sock.recvfrom(65535)[0]
            except BlockingIOError:
                pass
    ready, _, _ = select.select([sock], [], [], 1.0)
    if not ready:
        raise TimeoutError("the floor responder did not answer")
    return sock.recvfrom(65535)[0]


def floor(round_trips: int = 5000, port: int = 4700, wait: str = "select") -> dict:
    """``wait``: "select" (block) or "spin" (busy-poll), on both sides."""
    spin = wait == "spin"
    child = subprocess.Popen([sys.executable, "-c", RESPONDER, str(port + 1), str(port), wait])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.setblocking(not spin)
    codec = Codec(1, 1)
    time.sleep(0.5)
    try:
        t0 = None
        for k in range(round_trips + 200):
            if k == 200:
                t0 = time.perf_counter()  # after a warm-up
            t_us = k * 1000
            frame = (codec.encode(codec.mav.attitude_encode(k, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03))
                     + codec.encode(codec.mav.system_time_encode(t_us, k)))
            sock.sendto(frame, ("127.0.0.1", port + 1))
            while True:
                msgs = codec.parse_datagram(_wait(sock, spin))
                if msgs and msgs[0].time_usec == t_us:
                    break
        wall = time.perf_counter() - t0
    finally:
        sock.sendto(b"x", ("127.0.0.1", port + 1))  # garbage: the responder stops
        child.wait(timeout=5)
        sock.close()
    return {"wait": wait, "round_trips_per_s": round_trips / wall, "us_per_round_trip": 1e6 * wall / round_trips}


def pair(config: str, seconds: float = 10.0, instance: int = 60, spin: bool = True) -> dict:
    """``spin`` False sets both processes to block in select (spin_us = 0)."""
    cmd = [sys.executable, "-m", "ppc_mav.cli", "sitl", config, "--instance", str(instance), "--speed", "0",
           "--autostart", "mission", "--duration", str(seconds)] + ([] if spin else ["--no-spin"])
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    m = re.search(r"after (\d+) steps in ([\d.]+) s wall \((\d+) steps/s", out.stderr)
    if out.returncode != 0 or m is None:
        raise RuntimeError(f"the pair did not run: {out.stdout}\n{out.stderr}")
    return {"wait": "spin then select" if spin else "select", "steps": int(m.group(1)),
            "wall_s": float(m.group(2)), "steps_per_s": int(m.group(3))}


def run(config: str, seconds: float = 10.0, round_trips: int = 5000) -> dict:
    """Floor and pair with each waiting strategy, measured one after the other."""
    floors = {w: floor(round_trips, wait=w) for w in ("select", "spin")}
    pairs = {"select": pair(config, seconds, spin=False), "spin": pair(config, seconds, spin=True)}
    return {
        "floor": floors, "pair": pairs,
        "pair_over_floor": {w: pairs[w]["steps_per_s"] / floors[w]["round_trips_per_s"] for w in floors},
        "real_time_factor_at_1khz": {w: pairs[w]["steps_per_s"] / 1000.0 for w in pairs},
    }


def format_report(r: dict) -> str:
    lines = [f"{'wait':8s} {'floor rt/s':>11s} {'pair steps/s':>13s} {'pair/floor':>11s} {'x real time':>12s}"]
    for w in ("select", "spin"):
        lines.append(f"{w:8s} {r['floor'][w]['round_trips_per_s']:11.0f} {r['pair'][w]['steps_per_s']:13d} "
                     f"{r['pair_over_floor'][w]:11.2f} {r['real_time_factor_at_1khz'][w]:12.2f}")
    return "\n".join(lines)
