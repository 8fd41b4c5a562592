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
port, peer = int(sys.argv[1]), int(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", port))
c = Codec(1, 1)
controls = [0.0] * 16
while True:
    select.select([s], [], [])
    data, _ = s.recvfrom(65535)
    msgs = c.parse_datagram(data)
    if not msgs:
        break
    stamp = [m for m in msgs if m.get_type() == "SYSTEM_TIME"][0].time_unix_usec
    s.sendto(c.encode(c.mav.hil_actuator_controls_encode(stamp, controls, 129, 0)), ("127.0.0.1", peer))
"""


def floor(round_trips: int = 5000, port: int = 4700) -> dict:
    child = subprocess.Popen([sys.executable, "-c", RESPONDER, str(port + 1), str(port)])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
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
                ready, _, _ = select.select([sock], [], [], 1.0)
                if not ready:
                    raise TimeoutError("the floor responder did not answer")
                data, _ = sock.recvfrom(65535)
                msgs = codec.parse_datagram(data)
                if msgs and msgs[0].time_usec == t_us:
                    break
        wall = time.perf_counter() - t0
    finally:
        sock.sendto(b"x", ("127.0.0.1", port + 1))  # garbage: the responder stops
        child.wait(timeout=5)
        sock.close()
    return {"round_trips_per_s": round_trips / wall, "us_per_round_trip": 1e6 * wall / round_trips}


def pair(config: str, seconds: float = 10.0, instance: int = 60) -> dict:
    cmd = [sys.executable, "-m", "ppc_mav.cli", "sitl", config, "--instance", str(instance), "--speed", "0",
           "--autostart", "mission", "--duration", str(seconds)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    m = re.search(r"after (\d+) steps in ([\d.]+) s wall \((\d+) steps/s", out.stderr)
    if out.returncode != 0 or m is None:
        raise RuntimeError(f"the pair did not run: {out.stdout}\n{out.stderr}")
    return {"steps": int(m.group(1)), "wall_s": float(m.group(2)), "steps_per_s": int(m.group(3))}


def run(config: str, seconds: float = 10.0) -> dict:
    f = floor()
    p = pair(config, seconds)
    return {"floor": f, "pair": p, "pair_over_floor": p["steps_per_s"] / f["round_trips_per_s"],
            "real_time_factor_at_1khz": p["steps_per_s"] / 1000.0}
