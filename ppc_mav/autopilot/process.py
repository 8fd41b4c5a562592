"""The autopilot process: the vehicle state machine behind three UDP links.

``gcs``  local 18570+i, telemetry to 14550+i (ground stations)
``api``  local 14580+i, telemetry to 14540+i (MAVSDK and other offboard APIs)
``sim``  local 4561+10i, to the SITL at 4560+10i

The loop sleeps in ``select`` until a datagram arrives or the wall-clock duty
(noticing that the SITL went quiet) is due; each SITL state is answered
before anything else is read, which is what keeps lockstep fast.
"""

from __future__ import annotations

import os
import select
import signal
import sys
import time

from ..mavlink.udp import UdpEndpoint, packed, port_owner_uid
from .config import AutopilotConfig
from .vehicle import Vehicle

MTU = 1400  # bytes per datagram: under the Ethernet MTU, as PX4's UDP link
GROUND_DATAGRAMS_PER_S = 2000.0  # what one ground link may make the vehicle handle; the rest is shed
GROUND_BATCH = 64  # datagrams read from a ground link before the SITL link gets its turn again
FAST_STREAM_S = 0.0005  # SITL states closer than this: the pair runs faster than 2x real time at 1 kHz


class Autopilot:
    """``spin_yield``: while busy-polling, give the core away (``sched_yield``)
    after each empty poll. On an idle core that costs a system call per poll;
    on a busy one it lets the other runnable process -- often the SITL -- run
    instead of spinning out a whole time slice (``ppc-mav bench``
    measures both)."""

    def __init__(self, scenario, cfg: AutopilotConfig, spin_yield: bool = True, stop_at_s: float | None = None):
        self.cfg = cfg
        #: a run of known length (``--duration``) ends once the state of that time is answered, as the
        #: SITL ends there: the SITL link going quiet afterwards is the end of the run, not a failsafe
        self.stop_at_s = stop_at_s
        self.spin_yield = spin_yield
        self.vehicle = Vehicle(scenario, cfg)
        host = cfg.remote_host
        self.links = {
            "gcs": UdpEndpoint(("127.0.0.1", cfg.gcs_local_port), (host, cfg.gcs_remote_port), name="gcs"),
            "api": UdpEndpoint(("127.0.0.1", cfg.api_local_port), (host, cfg.api_remote_port), name="api"),
            # states are taken from the configured SITL only: anyone else on
            # the machine could otherwise fly the vehicle by sending it attitudes
            "sim": UdpEndpoint(
                ("127.0.0.1", cfg.sim_local_port),
                ("127.0.0.1", cfg.sim_remote_port),
                name="sim",
                accept_from=("127.0.0.1", cfg.sim_state_port or cfg.sim_remote_port),
            ),
        }
        self.vehicle.check_sim_peer = self._check_sim_peer
        self._ground_budget = {name: [GROUND_DATAGRAMS_PER_S / 10, None] for name in ("gcs", "api")}
        self._peer_checked = (-1.0, None)
        self.running = True

    def _check_sim_peer(self) -> str | None:
        """Whether the process now sending states may be the SITL: on Linux
        its port must belong to our own user. Anyone else could bind the port
        of a SITL that died and show the vehicle a made-up attitude; a
        process of the same user cannot be told from a restarted SITL on
        loopback without a shared secret, so it is announced as a new
        session instead (and the vehicle is disarmed). Asked only while the
        link is down, at most every 0.5 s."""
        now = time.monotonic()
        if now - self._peer_checked[0] < 0.5:
            return self._peer_checked[1]
        port = self.cfg.sim_state_port or self.cfg.sim_remote_port
        uid = port_owner_uid(port)
        why = None if uid is None or uid == os.getuid() else f"port {port} owned by uid {uid}"
        self._peer_checked = (now, why)
        return why

    def describe(self) -> str:
        c = self.cfg
        return (
            f"autopilot sysid {c.system_id}: ground station udp:{c.remote_host}:{c.gcs_remote_port} "
            f"(local {c.gcs_local_port}), offboard API udp:{c.remote_host}:{c.api_remote_port} "
            f"(local {c.api_local_port}), SITL link {c.sim_local_port} <-> {c.sim_remote_port}"
        )

    def flush(self) -> None:
        """Send what the vehicle produced, frames packed into datagrams of at
        most MTU bytes per link, as PX4 does: a ground tool that reads slowly
        then loses nothing to a full socket buffer, which counts datagrams
        more than bytes. (The lockstep answer is not among them: the vehicle
        hands it to the SITL link's ``send`` as soon as it is made.)"""
        out = self.vehicle.take_outgoing()
        if not out:  # a lockstep step with no telemetry due
            return
        if len(out) == 1:  # one frame, one datagram
            link, data = out[0]
            self.links[link].send(data)
            return
        frames: dict[str, list[bytes]] = {}
        for link, data in out:
            frames.setdefault(link, []).append(data)
        for link, each in frames.items():
            for data in packed(each, MTU):
                self.links[link].send(data)

    def run(self) -> None:
        """Wait in ``select``; but while the SITL runs faster than real time
        (states closer than ``FAST_STREAM_S`` apart), busy-poll the SITL socket
        for up to ``spin_us`` after each answer before blocking again: on 2
        cores a blocked process takes tens of microseconds to wake, longer
        than the whole step. Each empty poll yields the core (``spin_yield``):
        on an idle machine that costs little, and when a third process wants
        the core it keeps the pair from spinning it away
        (``ppc-mav bench`` measures all three ways)."""
        sim, gcs, api = self.links["sim"], self.links["gcs"], self.links["api"]
        socks = [sim.sock, gcs.sock, api.sock]
        next_wall = time.monotonic() + 0.1
        last_sim = -1.0
        fast = False
        spin_s = self.cfg.spin_us * 1e-6
        while self.running:
            if fast and spin_s > 0:
                got = self._spin(sim, spin_s)
                if got:
                    now = time.monotonic()
                    fast = now - last_sim < FAST_STREAM_S
                    last_sim = now
                    if now >= next_wall:  # the ground links and the wall clock still get their turn
                        self._poll_ground(now)
                        self.vehicle.on_wall_tick(now)
                        self.flush()
                        next_wall = now + min(0.01, self.cfg.sim_timeout_s / 2)
                    continue
            timeout = max(0.0, next_wall - time.monotonic())
            try:
                ready, _, _ = select.select(socks, [], [], timeout)
            except InterruptedError:
                continue
            now = time.monotonic()
            if sim.sock in ready:
                for data, _ in sim.receive():
                    self.vehicle.on_sim_datagram(data, now, sim.send)
                    self.flush()
                self._check_end()
                fast = now - last_sim < FAST_STREAM_S
                last_sim = now
            if gcs.sock in ready or api.sock in ready:
                self._poll_ground(now)
            if now >= next_wall:
                self.vehicle.on_wall_tick(now)
                self.flush()
                next_wall = now + min(0.1, self.cfg.sim_timeout_s / 2)
            # a parameter list or a log is being streamed: come back for it soon
            if self.vehicle.param_lists or self.vehicle.flight_log.busy:
                next_wall = min(next_wall, now + 0.01)

    def _spin(self, sim, spin_s: float) -> bool:
        data = sim.spin_receive(spin_s, self.spin_yield)
        if data is None:
            return False
        self.vehicle.on_sim_datagram(data, time.monotonic(), sim.send)  # the answer goes at once
        self.flush()
        self._check_end()
        return True

    def _check_end(self) -> None:
        t = self.vehicle.t
        if self.stop_at_s is not None and t is not None and t >= self.stop_at_s - 1e-9:
            self.running = False

    def _poll_ground(self, now: float) -> None:
        """At most GROUND_BATCH datagrams per link per call, and at most
        GROUND_DATAGRAMS_PER_S per link (a token bucket, 0.1 s deep): the
        work one ground link can cause is bounded, and the lockstep answer
        and the heartbeat, which come from the SITL link, go first. Datagrams
        over the budget are read, dropped and counted (``shed``)."""
        for name in ("gcs", "api"):
            budget = self._ground_budget[name]
            tokens, last = budget
            if last is not None:
                tokens = min(GROUND_DATAGRAMS_PER_S / 10, tokens + (now - last) * GROUND_DATAGRAMS_PER_S)
            got = self.links[name].receive(limit=GROUND_BATCH)
            take = min(len(got), int(tokens))
            for data, _ in got[:take]:
                self.vehicle.on_ground_datagram(name, data, now)
            if len(got) > take:
                self.vehicle.shed("datagrams", len(got) - take)
            budget[:] = [tokens - take, now]
        self.flush()

    def close(self) -> None:
        self.vehicle.close()
        for link in self.links.values():
            link.close()


def controller_kernels() -> tuple:
    """The compiled kernels a vehicle flies with. The vehicle compiles (or
    loads) them while it is built, before any socket is bound: a SITL or a
    ground station then meets a vehicle that answers at once, and the SITL
    link's watchdog only starts at the first state (as PX4's simulator link
    waits for the simulator)."""
    from .. import kernels

    if not kernels.available():
        return ()
    from ..kernels import controller

    # what CompiledPPC.step and the hot path's step_checked run, the mission reference and the measurement
    return (controller.ppc_step, controller._step_checked, controller.mission_reference, controller.measured_state)


def main(scenario, cfg: AutopilotConfig, spin_yield: bool = True, stop_at_s: float | None = None) -> int:
    from ..firstrun import compiling

    with compiling("autopilot", "controller", controller_kernels()):
        ap = Autopilot(scenario, cfg, spin_yield=spin_yield, stop_at_s=stop_at_s)

    def stop(signum, frame):
        ap.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    # one write per line: the SITL shares this stdout under `ppc-mav sitl`, and print()'s
    # separate write of the newline let its line run into this one
    sys.stdout.write(ap.describe() + "\n")
    sys.stdout.flush()
    try:
        ap.run()
    finally:
        ap.close()
        print("autopilot stopped", file=sys.stderr, flush=True)
    return 0
