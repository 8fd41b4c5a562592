"""A seeded UDP impairment proxy for tests: drop, delay, reorder, duplicate.

It stands between a ground tool and the vehicle on loopback. The vehicle
sends telemetry to ``listen_vehicle`` (put the proxy where the vehicle's
ground link points); the proxy forwards it to ``tool``, the address the tool
listens on. Whatever the tool sends back to the proxy goes on to ``vehicle``
(the vehicle's local ground-link port). Every datagram, in either direction,
is dropped with ``loss``, duplicated with ``duplicate``, and held for
``delay_s`` plus a uniform ``jitter_s`` (which reorders them). Decisions come
from one ``random.Random(seed)``, so a run's impairments are reproducible.

Between the autopilot and the SITL: give the autopilot ``[autopilot]
sim_remote_port`` = the proxy's port, ``vehicle`` = the autopilot's SITL-link
address (127.0.0.1:4561 + 10 i) and ``tool`` = the SITL's (127.0.0.1:4560 +
10 i). The actuator messages then pass the proxy; the states go straight to
the autopilot. ``python -m ppc_mav.mavlink.impair`` runs it as a process.
"""

from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time
from dataclasses import dataclass, field


@dataclass
class Impairment:
    loss: float = 0.0
    duplicate: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    seed: int = 0
    counts: dict = field(default_factory=lambda: {"in": 0, "dropped": 0, "duplicated": 0, "out": 0})


class Proxy:
    def __init__(self, listen_vehicle: int, tool: tuple[str, int], vehicle: tuple[str, int], imp: Impairment):
        self.imp = imp
        self.rng = random.Random(imp.seed)
        self.tool, self.vehicle = tool, vehicle
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", listen_vehicle))
        self.sock.setblocking(False)
        self.queue: list[tuple[float, int, bytes, tuple]] = []
        self.n = 0
        self.stop_flag = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> Proxy:
        self.thread.start()
        return self

    def stop(self) -> None:
        self.stop_flag.set()
        self.thread.join(timeout=5)
        self.sock.close()

    def _schedule(self, data: bytes, dest) -> None:
        c = self.imp.counts
        c["in"] += 1
        if self.rng.random() < self.imp.loss:
            c["dropped"] += 1
            return
        copies = 2 if self.rng.random() < self.imp.duplicate else 1
        c["duplicated"] += copies - 1
        for _ in range(copies):
            release = time.monotonic() + self.imp.delay_s + self.rng.uniform(0.0, self.imp.jitter_s)
            self.n += 1
            heapq.heappush(self.queue, (release, self.n, data, dest))

    def _run(self) -> None:
        while not self.stop_flag.is_set():
            timeout = 0.01 if not self.queue else max(0.0, min(0.01, self.queue[0][0] - time.monotonic()))
            ready, _, _ = select.select([self.sock], [], [], timeout)
            if ready:
                while True:
                    try:
                        data, addr = self.sock.recvfrom(65535)
                    except (BlockingIOError, ConnectionRefusedError):
                        break
                    # from the vehicle's ground link (its local port): to the tool; else from the tool
                    self._schedule(data, self.tool if addr == self.vehicle else self.vehicle)
            now = time.monotonic()
            while self.queue and self.queue[0][0] <= now:
                _, _, data, dest = heapq.heappop(self.queue)
                try:
                    self.sock.sendto(data, dest)
                    self.imp.counts["out"] += 1
                except OSError:
                    pass


def _address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return host or "127.0.0.1", int(port)


def main(argv: list[str] | None = None) -> int:
    """``python -m ppc_mav.mavlink.impair``: the proxy as a process of its own
    (so its forwarding does not share an interpreter with whoever measures).
    Stops on SIGINT or SIGTERM and prints the counts as one JSON line."""
    import argparse
    import json
    import signal
    import sys

    p = argparse.ArgumentParser(prog="python -m ppc_mav.mavlink.impair", description=__doc__.splitlines()[0])
    p.add_argument("--listen", type=int, required=True, metavar="PORT", help="the proxy's UDP port on 127.0.0.1")
    p.add_argument(
        "--vehicle",
        type=_address,
        required=True,
        metavar="HOST:PORT",
        help="datagrams from this address go to --tool; all others go here",
    )
    p.add_argument("--tool", type=_address, required=True, metavar="HOST:PORT")
    p.add_argument("--loss", type=float, default=0.0)
    p.add_argument("--duplicate", type=float, default=0.0)
    p.add_argument("--delay", type=float, default=0.0, metavar="S")
    p.add_argument("--jitter", type=float, default=0.0, metavar="S")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    imp = Impairment(args.loss, args.duplicate, args.delay, args.jitter, args.seed)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    proxy = Proxy(args.listen, args.tool, args.vehicle, imp).start()
    print(f"impair: listening on udp 127.0.0.1:{args.listen}, loss {args.loss:g}", file=sys.stderr, flush=True)
    while not stop.wait(0.2):
        pass
    proxy.stop()
    print(json.dumps(imp.counts), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
