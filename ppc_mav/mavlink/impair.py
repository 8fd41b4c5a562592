"""A seeded UDP impairment proxy for tests: drop, delay, reorder, duplicate.

It stands between a ground tool and the vehicle on loopback. The vehicle
sends telemetry to ``listen_vehicle`` (put the proxy where the vehicle's
ground link points); the proxy forwards it to ``tool``, the address the tool
listens on. Whatever the tool sends back to the proxy goes on to ``vehicle``
(the vehicle's local ground-link port). Every datagram, in either direction,
is dropped with ``loss``, duplicated with ``duplicate``, and held for
``delay_s`` plus a uniform ``jitter_s`` (which reorders them). Decisions come
from one ``random.Random(seed)``, so a run's impairments are reproducible.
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

    def start(self) -> "Proxy":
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
