"""One autopilot process for a swarm: K vehicle state machines, 3K UDP links.

Each vehicle is a whole ``process.Autopilot`` -- its own ``Vehicle`` (system
id, parameters, failsafes, counters, mission), its own ground-station, offboard
API and SITL sockets on its instance's ports, its own flush into datagrams --
so a ground station or MAVSDK that connects to one vehicle of the swarm meets
exactly what it meets with a vehicle flown alone. Only the wait is shared: one
``selectors`` (epoll) wait over every link. A ground datagram goes to the
vehicle whose socket it came in on; a SITL datagram may carry the states of
several of this host's vehicles, and each vehicle gets its own frames, told
apart by system id (:meth:`SwarmAutopilot._on_sim_datagram`). Nothing passes
between vehicles; they share the process, not any state.

No busy-polling: with K vehicles in one process there is nearly always
another datagram ready, and a spinning host would take the core its SITL
needs (the one-vehicle pair spins because a blocked process takes longer to
wake than its whole step).
"""

from __future__ import annotations

import dataclasses
import selectors
import signal
import sys
import time

from ..mavlink.fastcodec import by_system
from .process import Autopilot

#: Answers per datagram on the SITL link when one datagram brings several
#: vehicles' states. Fewer means the SITL can step the first vehicles sooner,
#: but wakes more often: each wake-up of the SITL takes a core from the hosts.
#: At 32 vehicles on 2 cores (16 per host), 16 to a datagram ran 23852-24890
#: vehicle-steps/s at 64-66 us CPU per vehicle-step against 20344-21993 and
#: 74-81 us with 4 (alternated, three rounds); at 16 vehicles the two were
#: within the noise.
ANSWER_CHUNK = 16


class SwarmAutopilot:
    def __init__(self, scenario, cfgs, stop_at_s: float | None = None):
        self.aps: list[Autopilot] = []
        try:
            for cfg in cfgs:
                self.aps.append(
                    Autopilot(scenario, dataclasses.replace(cfg, spin_us=0.0), spin_yield=False, stop_at_s=stop_at_s)
                )
        except BaseException:
            self.close()
            raise
        #: each vehicle by its system id: the SITL link carries several vehicles' frames in a datagram
        self.by_system = {ap.vehicle.sysid: ap for ap in self.aps}
        self.running = True

    def describe(self) -> str:
        return "\n".join(ap.describe() for ap in self.aps)

    def run(self) -> None:
        sel = selectors.DefaultSelector()
        for ap in self.aps:
            for name, link in ap.links.items():
                sel.register(link.sock, selectors.EVENT_READ, (ap, name, link))
        wall_every = min(0.1, min(ap.cfg.sim_timeout_s for ap in self.aps) / 2) if self.aps else 0.1
        next_wall = time.monotonic() + wall_every
        try:
            while self.running:
                try:
                    events = sel.select(max(0.0, next_wall - time.monotonic()))
                except InterruptedError:
                    continue
                now = time.monotonic()
                for key, _ in events:
                    ap, name, link = key.data
                    if name == "sim":
                        for data, _ in link.receive():
                            self._on_sim_datagram(ap, link, data, now)
                    else:
                        ap._poll_ground(now)  # the same bounded budget per ground link as a lone vehicle
                if not any(ap.running for ap in self.aps):
                    break
                if now >= next_wall:
                    for ap in self.aps:
                        ap.vehicle.on_wall_tick(now)
                        ap.flush()
                    next_wall = now + wall_every
        finally:
            sel.close()

    def _on_sim_datagram(self, ap, link, data: bytes, now: float) -> None:
        """One datagram on ``ap``'s SITL link. It may carry the states of
        several of this host's vehicles (the swarm SITL sends one datagram
        per host and tick, :mod:`sitl.swarm`): each vehicle gets its own
        frames, in order, and the answers go back on the link the states came
        in on, at most :data:`ANSWER_CHUNK` vehicles to a datagram. A
        vehicle's state is handled exactly as when it comes alone; frames of
        a system this host does not fly are dropped and counted
        (``sim_rejected:other_system``) on the receiving vehicle."""
        runs = by_system(data)
        if runs is None:  # not clean v2 frames: the link's own vehicle judges it, as alone
            runs = ((ap.vehicle.sysid, data),)
        answers: list[bytes] = []
        last = len(runs) - 1
        for n, (system, frames) in enumerate(runs):
            target = self.by_system.get(system)
            if target is None:
                ap.vehicle.counters["sim_rejected:other_system"] += 1
            else:
                target.vehicle.on_sim_datagram(frames, now, answers.append)
            if answers and (n == last or len(answers) >= ANSWER_CHUNK):
                link.send(b"".join(answers))  # the answers before the step's telemetry, as alone
                answers.clear()
            if target is not None:
                target.flush()
                target._check_end()  # --duration: each vehicle ends its own run

    def close(self) -> None:
        for ap in self.aps:
            ap.close()


def main(scenario, cfgs, stop_at_s: float | None = None) -> int:
    from ..firstrun import compiling
    from .process import controller_kernels

    try:
        with compiling("autopilot", "controller", controller_kernels()):
            swarm = SwarmAutopilot(scenario, cfgs, stop_at_s=stop_at_s)
    except OSError as exc:  # a port another program holds: say which, in one line
        print(f"ppc-mav autopilot: {exc}", file=sys.stderr, flush=True)
        return 1

    def stop(signum, frame):
        swarm.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(swarm.describe(), flush=True)
    try:
        swarm.run()
    finally:
        swarm.close()
        print(f"autopilot swarm of {len(cfgs)} stopped", file=sys.stderr, flush=True)
    return 0
