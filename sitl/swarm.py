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

from .server import Sitl

RESEND_S = 0.02  # repair a lost datagram after this long without an answer (as Sitl.run)


class SwarmSitl:
    """``links``: one ``(local_port, autopilot_port, system_id)`` per vehicle."""

    def __init__(self, scenario, sitl_cfg, links):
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
            s.send_state()
            live += 1
        next_repair = wall0 + RESEND_S
        try:
            while self.running and live:
                now = time.monotonic()
                timeout = next_repair - now
                if due:
                    timeout = min(timeout, due[0][0] - now)
                for key, _ in sel.select(max(0.0, timeout)):
                    i = key.data
                    s = sims[i]
                    u = s.actuator_for(s.t_us())
                    if u is None:
                        continue
                    first = s.first_step_wall is None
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
                        sel.unregister(s.link.sock)
                        live -= 1
                        continue
                    if speed > 0:  # paced from this vehicle's first answer: no burst to catch up its start-up
                        heapq.heappush(due, (phase[i] + (s.k - 1) * s.dt / speed, i))
                    else:
                        s.send_state()
                        waited[i] = sent[i] = time.monotonic()
                now = time.monotonic()
                while due and due[0][0] <= now:
                    _, i = heapq.heappop(due)
                    sims[i].send_state()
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
                sent[i] = s._unanswered(now, sent[i], waited[i], RESEND_S)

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
        lines.append(
            f"sitl swarm: {len(self.sims)} vehicles, {rate:.0f} vehicle-steps/s in all, slowest vehicle "
            f"{worst if worst is not None else 0.0:.2f}x real time"
        )
        return lines


def record_path(template: str, system_id: int) -> str:
    """The record of one vehicle of a swarm: ``out.npz`` -> ``out.sys2.npz``."""
    stem = template.removesuffix(".npz")
    return f"{stem}.sys{system_id}.npz"


def main(scenario, sitl_cfg, links, duration_s: float | None = None, record: str | None = None) -> int:
    try:
        swarm = SwarmSitl(scenario, sitl_cfg, links)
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
