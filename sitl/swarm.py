"""One SITL process for a swarm: K airframes behind K UDP links, in lockstep.

Each vehicle is a whole ``sitl.server.Sitl`` -- its own airframe, link,
codecs, sensor noise, record and divergence guard -- so it flies exactly as
it would alone; this module only replaces the one-vehicle wait loop with one
that waits on all the links at once. Every vehicle keeps its own lockstep:
vehicle ``i`` integrates step ``k_i`` when its autopilot's answer stamped
``t_{k_i}`` arrives, whatever the others do, so a quiet or slow autopilot
holds back its own vehicle only. Pacing at ``speed`` sends state ``k`` of a
vehicle no earlier than ``(k - 1) dt / speed`` after its autopilot's first
answer, rounded up to the swarm's common tick grid so that all K states of a
tick go out together (the one-vehicle SITL paces from its own start instead, and so runs
fast for a while after a slow autopilot start; a swarm's autopilots start
one after the other, and each keeps real time from its first answer on).

A tick's states for one autopilot host go out in one datagram, on the link of
the host's first vehicle (:class:`SwarmSitl`), and a host answers several
vehicles to a datagram (at most ``ppc_mav.autopilot.swarm.ANSWER_CHUNK``):
about one send each way per host and tick instead of one per vehicle. The
frames in a datagram are told apart by system id.

The wait is ``selectors`` (epoll) rather than busy-polling: with many
vehicles per core there is always another answer to read, and a spinning
process would take the core the autopilots need.
"""

from __future__ import annotations

import heapq
import math
import selectors
import signal
import sys
import time

import numpy as np

from ppc_mav.mavlink.fastcodec import by_system
from ppc_mav.mavlink.udp import packed

from .server import Sitl

RESEND_S = 0.02  # repair a lost datagram after this long without an answer (as Sitl.run)
#: the largest datagram of states on one route: the link is loopback only, and
#: 16 quadrotors' states with their GNSS and barometer samples fit in about 4 kB
DATAGRAM_BYTES = 16384
#: steps in a row whose state only its repair got answered before a vehicle's
#: states leave its host's link for its own (a host layout the SITL was not told)
MISSES = 3


class SwarmSitl:
    """``links``: one ``(local_port, autopilot_port, system_id)`` per vehicle;
    ``hosts``: how many consecutive vehicles each autopilot process flies
    (``ppc_mav.launch.host_ranges``), so that a tick's states for one host go
    out in one datagram, on the link of the host's first vehicle (None: each
    vehicle on its own link).

    A host answers on the link its states came in on, and the SITL takes an
    answer on any of its links. The repair of an unanswered state
    (``RESEND_S``) resends it on the vehicle's own link, which always reaches
    its host. So a host layout other than ``hosts`` mends itself: a state sent
    to the wrong host is dropped there, its repair is answered, and after
    :data:`MISSES` steps in a row answered only so (its start-up wait apart)
    the vehicle's states go on its own link."""

    def __init__(self, scenario, sitl_cfg, links, hosts: list[int] | None = None):
        if not sitl_cfg.lockstep:
            raise ValueError("the swarm SITL runs in lockstep only; fly free-running vehicles one pair each")
        self.cfg = sitl_cfg
        self.sims: list[Sitl] = []
        try:
            for local, remote, sysid in links:
                self.sims.append(Sitl(scenario, sitl_cfg, local, remote, sysid, spin_yield=False))
                self.sims[-1].label = f"sitl {sysid}"
        except BaseException:
            self.close()
            raise
        self.running = True
        self.end_wall = [None] * len(self.sims)  # wall time each vehicle ran its last step
        self.index = {system: i for i, (_, _, system) in enumerate(links)}
        self.route = list(range(len(self.sims)))  # the link each vehicle's states go out on
        first = 0
        for size in hosts or ():
            for j in range(first, min(first + size, len(self.sims))):
                self.route[j] = first
            first += size
        self.misses = [0] * len(self.sims)  # steps in a row each vehicle's host answered only a repair
        self.repaired = [False] * len(self.sims)  # each vehicle's current state was resent by the repair
        self.other_system = 0  # answer frames of a system not in this swarm, dropped
        self.state_datagrams = 0  # datagrams of states sent (repairs apart): one per host and tick when routed

    def _answers(self, i: int) -> list[tuple[int, np.ndarray]]:
        """The answers in what vehicle ``i``'s link holds: ``(vehicle, command)``
        for each vehicle whose current state one of them answers."""
        sims, found = self.sims, []
        s = sims[i]
        for data, _ in s.link.receive():
            runs = by_system(data)
            if runs is None:  # not clean v2 frames: the link's own vehicle judges it, as alone
                runs = ((s.codec.mav.srcSystem, data),)
            for system, frames in runs:
                j = self.index.get(system)
                if j is None:
                    self.other_system += 1
                    continue
                u = sims[j].actuator_in(frames, sims[j].t_us())
                if u is not None:
                    found.append((j, u))
        s._report_foreign()
        return found

    def _routed(self, j: int, first: bool) -> None:
        """Vehicle ``j``'s current state is answered: whether only its repair was
        (:data:`MISSES` steps in a row, after its first answer: its states then go on its own link)."""
        if not self.repaired[j]:
            self.misses[j] = 0
            return
        self.repaired[j] = False
        if first or self.route[j] == j:
            return
        self.misses[j] += 1
        if self.misses[j] >= MISSES:
            self.route[j] = j
            print(
                f"{self.sims[j].label}: its autopilot answers only on the vehicle's own link "
                "(not the host --autopilot-hosts implies); its states go there",
                file=sys.stderr,
                flush=True,
            )

    def _send_states(self, vehicles) -> None:
        """The current states of ``vehicles``, each route's in datagrams of
        up to ``DATAGRAM_BYTES``; ground truth on each vehicle's own link, when due."""
        sims, route = self.sims, self.route
        out: dict[int, list[bytes]] = {}
        for j in vehicles:
            s = sims[j]
            out.setdefault(route[j], []).append(s.state_datagram())
            s.send_truth()
        for i, states in out.items():
            for data in packed(states, DATAGRAM_BYTES):
                sims[i].link.send(data)
                self.state_datagrams += 1

    def run(self, max_steps: int | None = None) -> None:
        sims, speed = self.sims, self.cfg.speed
        sel = selectors.DefaultSelector()
        wall0 = self.wall0 = time.monotonic()
        waited = [wall0] * len(sims)  # since when each vehicle waits for its answer
        sent = [wall0] * len(sims)  # when each vehicle's state went last (resent or not)
        phase = [wall0] * len(sims)  # wall time of each vehicle's paced step 1
        due: list[tuple[float, int]] = []  # (wall time, vehicle) of states held back by the pacing
        live = 0
        for i, s in enumerate(sims):
            s.wall0 = wall0
            if max_steps is not None and s.k >= max_steps:
                continue
            sel.register(s.link.sock, selectors.EVENT_READ, i)
            live += 1
        self._send_states([i for i, s in enumerate(sims) if max_steps is None or s.k < max_steps])
        next_repair = wall0 + RESEND_S
        try:
            while self.running and live:
                now = time.monotonic()
                timeout = next_repair - now
                if due:
                    timeout = min(timeout, due[0][0] - now)
                ready = []  # vehicles whose next state goes out now (not paced)
                for key, _ in sel.select(max(0.0, timeout)):
                    for i, u in self._answers(key.data):
                        s = sims[i]
                        if self.end_wall[i] is not None:
                            continue
                        first = s.first_step_wall is None
                        self._routed(i, first)
                        s.answered()  # as the one-vehicle SITL: "back" after a quiet spell, the first answer's time
                        if first and speed > 0:
                            # start on the swarm's common tick grid (at most one step late), so
                            # every vehicle's state falls due at the same instants: one wake-up
                            # a step for all K in each process, not one per vehicle
                            tick = s.dt / speed
                            phase[i] = wall0 + math.ceil((s.first_step_wall - wall0) / tick) * tick
                        s.advance(u)
                        if max_steps is not None and s.k >= max_steps:
                            self.end_wall[i] = time.monotonic()
                            live -= 1  # its link stays open: a chunk on it may still carry others' answers
                            continue
                        if speed > 0:  # paced from this vehicle's first answer: no burst to catch up its start-up
                            heapq.heappush(due, (phase[i] + (s.k - 1) * s.dt / speed, i))
                        else:
                            ready.append(i)
                    if ready:  # as fast as possible: the states a chunk of answers lets go, at once
                        self._send_states(ready)
                        now = time.monotonic()
                        for i in ready:
                            waited[i] = sent[i] = now
                        ready.clear()
                now = time.monotonic()
                while due and due[0][0] <= now:
                    _, i = heapq.heappop(due)
                    ready.append(i)
                if ready:
                    self._send_states(ready)
                    for i in ready:
                        waited[i] = sent[i] = now
                if now >= next_repair:
                    self._repair(waited, sent, due, now)
                    next_repair = now + RESEND_S
        finally:
            sel.close()

    def _repair(self, waited, sent, due, now) -> None:
        """For each vehicle whose answer is overdue, what the one-vehicle SITL
        does (``Sitl._unanswered``): resend its state, say once that its
        autopilot is quiet (or not yet started)."""
        held = {i for _, i in due}
        for i, s in enumerate(self.sims):
            if i not in held and self.end_wall[i] is None:
                last = sent[i]
                sent[i] = s._unanswered(now, last, waited[i], RESEND_S)  # on the vehicle's own link
                self.repaired[i] = self.repaired[i] or sent[i] != last

    def close(self) -> None:
        for s in self.sims:
            s.close()

    def summary(self, end: float) -> list[str]:
        """One line per vehicle and one for the swarm. The steady rate counts
        from each vehicle's first answer (start-up excluded), to its last
        step (or to now for one still running)."""
        lines, steps, first, last, worst = [], 0, None, None, None
        for i, s in enumerate(self.sims):
            stop = self.end_wall[i] or end
            steady = ""
            if s.first_step_wall is not None and s.k > 1 and stop > s.first_step_wall:
                factor = (s.k - 1) * s.dt / (stop - s.first_step_wall)
                worst = factor if worst is None else min(worst, factor)
                steady = f", {factor:.2f}x real time after the first answer"
                first = s.first_step_wall if first is None else min(first, s.first_step_wall)
                last = stop if last is None else max(last, stop)
                steps += s.k - 1
            lines.append(
                f"sitl {s.codec.mav.srcSystem}: stopped at t = {s.t:.3f} s after {s.k} steps "
                f"({s.repeats} repeated states{steady})"
            )
        rate = steps / (last - first) if first is not None and last > first else 0.0
        others = f"; {self.other_system} answers from systems not in the swarm dropped" if self.other_system else ""
        per_step = self.state_datagrams / max(1, sum(s.k for s in self.sims))
        lines.append(
            f"sitl swarm: {len(self.sims)} vehicles, {rate:.0f} vehicle-steps/s in all, slowest vehicle "
            f"{worst if worst is not None else 0.0:.2f}x real time; {per_step:.2f} state datagrams "
            f"per vehicle-step{others}"
        )
        return lines


def record_path(template: str, system_id: int) -> str:
    """The record of one vehicle of a swarm: ``out.npz`` -> ``out.sys2.npz``."""
    stem = template.removesuffix(".npz")
    return f"{stem}.sys{system_id}.npz"


def main(
    scenario,
    sitl_cfg,
    links,
    duration_s: float | None = None,
    record: str | None = None,
    hosts: list[int] | None = None,
) -> int:
    try:
        swarm = SwarmSitl(scenario, sitl_cfg, links, hosts)
    except (OSError, ValueError) as exc:  # a port another program holds, or free-running asked: one line
        print(f"ppc-mav sim: {exc}", file=sys.stderr, flush=True)
        return 1
    for s in swarm.sims:
        s.keep_log = bool(record)

    def stop(signum, frame):
        swarm.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    pace = "as fast as possible" if sitl_cfg.speed == 0 else f"{sitl_cfg.speed:g}x real time"
    print(
        f"sitl swarm: {len(links)} {sitl_cfg.airframe}s at {scenario.run.control_rate_hz:g} Hz, lockstep, {pace}; "
        f"udp {links[0][0]}..{links[-1][0]} <-> autopilots {links[0][1]}..{links[-1][1]}",
        flush=True,
    )
    steps = None if duration_s is None else round(duration_s * scenario.run.control_rate_hz)
    try:
        swarm.run(max_steps=steps)
    finally:
        swarm.close()
        if record:
            for s in swarm.sims:
                path = record_path(record, s.codec.mav.srcSystem)
                print(f"sitl: wrote {path} (actuator sha256 {s.record(path)})", flush=True)
        print("\n".join(swarm.summary(time.monotonic())), file=sys.stderr, flush=True)
    return 0
