"""The SITL process: physics behind a UDP link to the autopilot.

Each physics step ``k`` (at the scenario's control rate) the SITL sends one
datagram with ATTITUDE (Euler angles, body rates) and SYSTEM_TIME, whose
``time_unix_usec`` carries the step's simulation time in microseconds
(ATTITUDE's milliseconds are too coarse above 1 kHz). The autopilot answers
with HIL_ACTUATOR_CONTROLS stamped with that time.

Lockstep (default): step ``k`` is integrated only once the actuator message
stamped ``t_k`` has arrived; the simulation clock is the autopilot's clock.
A lost datagram is repaired by repeating the state (the autopilot answers a
repeat without stepping twice). Pacing is separate: ``speed`` simulated
seconds per wall second, or 0 for as fast as possible. With lockstep off the
physics runs on the wall clock and applies whatever command arrived last;
its clock too starts at the autopilot's first answer (step 0 is held and
repeated until then), and from there it never waits.

If the autopilot goes quiet the SITL says so on stderr and keeps its state;
it never invents a command. Ground truth (the true state and the true lumped
disturbance the observer estimates) goes out at ``truth_rate_hz`` as
HIL_STATE_QUATERNION and DEBUG_FLOAT_ARRAY 'TRUTH' from component 200; the
autopilot forwards it to the ground-station link. TRUTH.data is laid out by
:data:`ppc_mav.mavlink.wire.TRUTH` (true Delta2, Euler angles and rates, NED
position and velocity). The quadrotor also sends
LOCAL_POSITION_NED in each state datagram (the true state: the autopilot's
estimate, as PX4 SITL's ground-truth-fed estimator would have it), and, as
PX4's simulator interface receives them, its sensors: HIL_GPS from the GNSS
(``[sitl.gnss]``, at ``gnss.rate_hz``) and HIL_SENSOR with the barometer
group only (``[sitl.baro]``, at ``baro_rate_hz``), each in the state
datagram of the step it samples, its noise addressed by the sample's index
(step ``k`` carries GNSS sample ``k // every``): lockstep runs stay
reproducible, a repeated state repeats its samples. Field scalings are in
:mod:`ppc_mav.mavlink.wire`. The battery is not here: as PX4 SITL's
``battery_simulator``, it runs in the autopilot, from the motor commands it
sends. The rig (a vehicle on a test stand that cannot translate) sends no
position, no GNSS and no barometer: the autopilot then reports no position
estimate, and the ground tools see exactly that.

The rig (the paper's attitude model) sends its Euler angles unwrapped: the
model (72) has no wrapping and the paper starts at 4.5 rad. While the
autopilot reports itself disarmed (HIL_ACTUATOR_CONTROLS.mode without
MAV_MODE_FLAG_SAFETY_ARMED) the rig is clamped at its state, as a vehicle
sits on the ground: the disturbances of (74) would otherwise spin an
unpowered rig up before anyone armed it. The clock runs on.
"""

from __future__ import annotations

import dataclasses
import math
import select
import signal
import sys
import time

import numpy as np
from pymavlink.dialects.v20 import common as M

from ppc_mav.kernels import rig_step, rig_step_within
from ppc_mav.mavlink.codec import Codec
from ppc_mav.mavlink.fastcodec import HIL_ACTUATOR_CONTROLS, LockstepCodec
from ppc_mav.mavlink.udp import UdpEndpoint
from ppc_mav.mavlink.wire import (
    TRUTH,
    TRUTH_COMPONENT,
    hil_gps_args,
    hil_sensor_baro_args,
    pack_floats,
    sim_time_us,
    time_boot_ms,
)

from .airframes import Quadrotor, Rig
from .gnss import Barometer, Gnss
from .sensors import RateNoise, TransportDelay

SAFETY_ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED
DIVERGED = 1e6  # a state component beyond this is a diverged simulation, not a flight


def compiled_rig_kernel():
    """paper_attitude.rk4_zoh_kernel compiled by numba (the ``fast`` extra,
    :func:`ppc_mav.kernels.rig_step`), or None without numba: the rig then
    steps with numpy. Compiled by the kernels package, outside the physics
    ring, because the physics modules import only numpy."""
    return rig_step()


class Sitl:
    """``spin_yield``: give the core away after each empty poll while
    busy-polling for the answer (see ``ppc_mav.autopilot.process.Autopilot``)."""

    def __init__(
        self,
        scenario,
        sitl_cfg,
        local_port: int,
        autopilot_port: int,
        system_id: int,
        spin_yield: bool = True,
        actuator_port: int | None = None,
    ):
        self.spin_yield = spin_yield
        if scenario.vehicle_model != "paper_attitude":
            raise ValueError(f"the SITL flies attitude models ('paper_attitude'); got {scenario.vehicle_model!r}")
        self.scenario = scenario
        self.cfg = sitl_cfg
        self.model = scenario.make_model()
        self.dt = 1.0 / scenario.run.control_rate_hz
        self.substeps = scenario.run.physics_substeps
        if sitl_cfg.airframe == "quadrotor":
            self.air = Quadrotor(
                sitl_cfg.quadrotor,
                self.model,
                tuple(scenario.initial_state[:3]),
                sitl_cfg.initial_position_ned_m,
                scenario.wind,
            )
        else:
            kernels = dict(step_kernel=compiled_rig_kernel(), within_kernel=rig_step_within())
            self.air = Rig(scenario.make_plant(), self.model, scenario.initial_state, **kernels)
            if self.air.within_kernel is not None:  # compile (or load the cache) now, not at the first step
                from ppc_mav.firstrun import compiling

                # the step with its divergence test is the one advance() runs here: only it is compiled
                with compiling("sitl", "rig physics", (self.air.within_kernel,)):
                    warm = Rig(scenario.make_plant(), self.model, scenario.initial_state, **kernels)
                    warm.advance_within(0.0, np.zeros(3), self.dt, 1, True, DIVERGED)
        self.gnss = self.baro = None  # the quadrotor's sensors; the rig has none
        if sitl_cfg.airframe == "quadrotor":
            rate = scenario.run.control_rate_hz
            self.home = sitl_cfg.home
            self.gnss = Gnss(dataclasses.replace(sitl_cfg.gnss, home=sitl_cfg.home))
            self.baro = Barometer(dataclasses.replace(sitl_cfg.baro, home_alt_m=sitl_cfg.home.alt0_m))
            self.gnss_every = max(1, int(round(rate / sitl_cfg.gnss.rate_hz)))
            self.baro_every = max(1, int(round(rate / sitl_cfg.baro_rate_hz)))
        self.k = 0
        self.u = np.zeros(self.air.inputs)
        # actuator commands from the configured autopilot address only (or the
        # proxy configured in its place): any other process on the machine
        # could otherwise fly, arm or break the physics; the rest are counted
        self.link = UdpEndpoint(
            ("127.0.0.1", local_port),
            ("127.0.0.1", autopilot_port),
            name="sitl",
            accept_from=("127.0.0.1", actuator_port or autopilot_port),
        )
        self.foreign_reported = False
        self.codec = Codec(system_id, 1)
        self.fast = LockstepCodec(self.codec)  # the state and actuator messages; the rest through self.codec
        self.truth_codec = Codec(system_id, TRUTH_COMPONENT)
        self.truth_fast = LockstepCodec(self.truth_codec)
        self.noise = (
            RateNoise(sitl_cfg.rate_noise_std_rad_s, sitl_cfg.noise_seed) if sitl_cfg.rate_noise_std_rad_s > 0 else None
        )
        self.delay = TransportDelay(sitl_cfg.transport_delay_steps) if sitl_cfg.transport_delay_steps > 0 else None
        self.truth_every = max(1, int(round(scenario.run.control_rate_hz / sitl_cfg.truth_rate_hz)))
        self.running = True
        self.repeats = 0
        self.quiet_reported = False
        self.label = "sitl"  #: how this vehicle's lines on the terminal begin (a swarm's name their system id)
        # the applied commands and states, kept only when a record is asked for:
        # an open-ended real-time session must not grow without bound
        self.keep_log = False
        self.actuator_log = []
        self.state_log = []
        self.diverged_at = None
        self.armed = False  # from the autopilot's actuator messages
        self.first_step_wall = None  # wall time of the first step, after the autopilot first answered

    @property
    def t(self) -> float:
        return self.k * self.dt

    def t_us(self, k: int | None = None) -> int:
        return sim_time_us((self.k if k is None else k) * self.dt)

    # ------------------------------------------------------------------
    def state_datagram(self) -> bytes:
        if self.noise is None and self.delay is None:
            measured = self.air.attitude_values()
        else:
            measured = np.concatenate(self.air.attitude())
            if self.noise is not None:
                measured[3:] += self.noise.sample(self.k)
            if self.delay is not None:
                measured = self.delay.push(measured)
        ms = time_boot_ms(self.t)
        frames = self.fast.encode_attitude(ms, *measured) + self.fast.encode_system_time(self.t_us(), ms)
        pos = self.air.position()
        if pos is not None:
            frames += self.fast.encode_local_position_ned(ms, *pos[0], *pos[1])
            if self.gnss is not None and (self.k % self.gnss_every == 0 or self.k % self.baro_every == 0):
                frames += self.sensor_frames(pos)
        if self.diverged_at is not None:
            frames += self.diverged_frame  # in every state: the autopilot must not fly a frozen physics
        return frames

    def sensor_frames(self, pos) -> bytes:
        """HIL_GPS and HIL_SENSOR (baro) when step k samples them, else b""."""
        out = b""
        k = self.k
        if k % self.gnss_every == 0:
            fix = self.gnss.sample(k // self.gnss_every, self.t, pos[0], pos[1])
            out += self.fast.encode_hil_gps(
                *hil_gps_args(
                    self.t_us(),
                    fix.fix_type,
                    fix.satellites_visible,
                    fix.lat_deg,
                    fix.lon_deg,
                    fix.alt_m,
                    fix.velocity_ned_m_s,
                    fix.eph_m,
                    fix.epv_m,
                )
            )
        if k % self.baro_every == 0:
            try:
                b = self.baro.sample(k // self.baro_every, pos[0][2])
            except ValueError:  # outside the ISA troposphere (a diverged flight): no sample
                return out
            out += self.fast.encode_hil_sensor(
                *hil_sensor_baro_args(self.t_us(), b.pressure_pa, b.altitude_m, b.temperature_k)
            )
        return out

    def truth_datagram(self) -> bytes:
        tr = self.air.truth(self.t, self.u)
        data = pack_floats(TRUTH, tr)
        vel_cm = [int(max(-32767, min(32767, round(100 * v)))) for v in tr["velocity"]]
        if self.gnss is not None:  # where the quadrotor truly is on the Earth (degE7, mm AMSL)
            lat, lon, alt = self.home.to_global(tr["position"])
            geo = (int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000.0)))
        else:  # the rig has no place on the Earth: lat/lon 0, altitude relative (mm)
            geo = (0, 0, int(round(-1000 * tr["position"][2])))
        t_us = self.t_us()
        fast = self.truth_fast
        return fast.encode_carried(
            M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
            t_us,
            [float(v) for v in tr["q"]],
            *tr["body_rates"],
            *geo,
            *vel_cm,
            0,
            0,
            0,
            0,
            0,
        ) + fast.encode_carried(M.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY, t_us, b"TRUTH", 1, data)

    def send_state(self) -> None:
        self.link.send(self.state_datagram())
        self.send_truth()

    def send_truth(self) -> None:
        """Ground truth, in datagrams of its own on this vehicle's link, at the steps it is due."""
        if self.k % self.truth_every == 0:
            self.link.send(self.truth_datagram())

    def actuator_in(self, data: bytes, stamp: int | None) -> np.ndarray | None:
        """The last finite HIL_ACTUATOR_CONTROLS command in one datagram
        (stamped ``stamp`` when given), or None; its armed flag is taken over."""
        found = None
        n = self.air.inputs
        for f in self.fast.parse_datagram(data)[0]:
            if f.msgid != HIL_ACTUATOR_CONTROLS:
                continue
            time_usec, controls, mode, _ = f.fields
            if stamp is not None and time_usec != stamp:
                continue
            c = controls[:n]
            # float32 fields: their sum cannot overflow, so it is finite exactly when all are
            if math.isfinite(sum(c)):
                found = np.array(c, dtype=float)
                self.armed = bool(mode & SAFETY_ARMED)
        return found

    def actuator_for(self, stamp: int | None) -> np.ndarray | None:
        """The newest actuator command in the socket (stamped ``stamp`` when given)."""
        found = None
        for data, _ in self.link.receive():
            u = self.actuator_in(data, stamp)
            if u is not None:
                found = u
        self._report_foreign()
        return found

    def _report_foreign(self) -> None:
        if self.link.foreign and not self.foreign_reported:
            self.foreign_reported = True
            print(
                f"sitl: rejecting datagrams from addresses other than the autopilot's {self.link.accept_from} "
                "(counted; see the summary at exit)",
                file=sys.stderr,
                flush=True,
            )

    def _spin_for(self, stamp: int, spin_s: float):
        """Busy-poll for the answer up to ``spin_s`` (see AutopilotConfig.spin_us).

        Returns at the first datagram that holds the answer: the autopilot
        answers each state once (a repeated state with the same bytes), and
        what is still queued is read, and skipped as old, at the next step."""
        clock = time.perf_counter
        end = clock() + spin_s
        while (left := end - clock()) > 0:
            data = self.link.spin_receive(left, self.spin_yield)
            if data is None:
                return None
            u = self.actuator_in(data, stamp)
            if u is not None:
                return u
        return None

    def answered(self) -> None:
        """The autopilot answered the state sent: say it is back if it was
        reported quiet (not at its first answer, which ends a start-up wait),
        and note the wall time of the first answer."""
        if self.quiet_reported:
            self.quiet_reported = False
            if self.first_step_wall is not None:
                print(f"{self.label}: autopilot back at t = {self.t:.3f} s", file=sys.stderr, flush=True)
        if self.first_step_wall is None:
            self.first_step_wall = time.monotonic()

    def advance(self, u: np.ndarray) -> None:
        self.u = u
        if self.keep_log:
            self.actuator_log.append(u.copy())
            self.state_log.append(self.air.state())
        # a step past DIVERGED is not taken: the last sane state is kept rather than send garbage or crash
        if self.diverged_at is None and not self.air.advance_within(
            self.t, u, self.dt, self.substeps, self.armed, DIVERGED
        ):
            self.diverged_at = self.t
            self.diverged_frame = self.codec.encode(
                self.codec.mav.heartbeat_encode(
                    M.MAV_TYPE_GENERIC, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_EMERGENCY
                )
            )
            print(
                f"sitl: the physics diverged at t = {self.t:.3f} s (|state| > {DIVERGED:g}); "
                "holding the last finite state",
                file=sys.stderr,
                flush=True,
            )
        self.k += 1

    # ------------------------------------------------------------------
    def _unanswered(self, now: float, last_send: float, waited_since: float, resend_every: float) -> float:
        """No answer yet to the state sent: repeat it every ``resend_every`` (a lost
        datagram is repaired), say once when the wait is long (before the first step
        that is the autopilot's start-up, not a lost link); returns the last send time."""
        if now - last_send >= resend_every:
            self.link.send(self.state_datagram())
            self.repeats += 1
            last_send = now
        if now - waited_since > self.cfg.quiet_timeout_s and not self.quiet_reported:
            self.quiet_reported = True
            if self.first_step_wall is None:  # start-up (a first run compiles): not a lost link
                text = f"{self.label}: waiting for the autopilot's first answer before the first step"
            else:
                text = f"{self.label}: autopilot quiet for {now - waited_since:.1f} s; holding at t = {self.t:.3f} s"
            print(text, file=sys.stderr, flush=True)
        return last_send

    def run(self, max_steps: int | None = None) -> None:
        wall0 = self.wall0 = time.monotonic()
        self.send_state()
        waited_since = time.monotonic()
        resend_every = 0.02
        last_send = waited_since
        spin_s = self.cfg.spin_us * 1e-6 if self.cfg.spin_us >= 0 else (1e-3 if self.cfg.speed == 0 else 0.0)
        while self.running and (max_steps is None or self.k < max_steps):
            if self.cfg.lockstep:
                u = self._spin_for(self.t_us(), spin_s) if spin_s > 0 else None
                if u is None:
                    ready, _, _ = select.select([self.link.sock], [], [], resend_every)
                    u = self.actuator_for(self.t_us()) if ready else None
                now = time.monotonic()
                if u is None:
                    last_send = self._unanswered(now, last_send, waited_since, resend_every)
                    continue
                self.answered()
                self.advance(u)
            else:
                u = self.actuator_for(None)
                if self.first_step_wall is None:
                    # free-running too, the clock starts at the autopilot's first answer: before it
                    # (its start-up, a first run's compile, its first arming) no command exists, and
                    # a scenario that starts near its funnel's edge would fly its start on none
                    if u is None:
                        last_send = self._unanswered(time.monotonic(), last_send, waited_since, resend_every)
                        select.select([self.link.sock], [], [], resend_every)
                        continue
                    self.first_step_wall = wall0 = self.wall0 = time.monotonic()
                    self.quiet_reported = False
                self.advance(self.u if u is None else u)
            if self.cfg.speed > 0:
                lag = wall0 + self.t / self.cfg.speed - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
            self.send_state()
            waited_since = last_send = time.monotonic()

    def close(self) -> None:
        self.link.close()

    def record(self, path) -> str:
        """Write the applied commands and the states they were applied to;
        returns the SHA-256 of the command sequence (float64 bytes)."""
        import hashlib

        u = np.array(self.actuator_log, dtype=float).reshape(-1, self.air.inputs)
        x = np.array(self.state_log, dtype=float).reshape(len(u), -1)
        digest = hashlib.sha256(u.tobytes()).hexdigest()
        np.savez_compressed(path, t=np.arange(len(u)) * self.dt, u=u, x=x, actuator_sha256=np.array(digest))
        return digest


def main(
    scenario,
    sitl_cfg,
    local_port: int,
    autopilot_port: int,
    system_id: int,
    duration_s: float | None = None,
    record: str | None = None,
    spin_yield: bool = True,
    actuator_port: int | None = None,
) -> int:
    sim = Sitl(
        scenario, sitl_cfg, local_port, autopilot_port, system_id, spin_yield=spin_yield, actuator_port=actuator_port
    )
    sim.keep_log = bool(record)

    def stop(signum, frame):
        sim.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    mode = "lockstep" if sitl_cfg.lockstep else "free-running"
    pace = "as fast as possible" if sitl_cfg.speed == 0 else f"{sitl_cfg.speed:g}x real time"
    sys.stdout.write(
        f"sitl: {sitl_cfg.airframe} at {scenario.run.control_rate_hz:g} Hz, {mode}, {pace}; "
        f"udp {local_port} <-> autopilot {autopilot_port}\n"
    )  # one write: stdout is shared
    sys.stdout.flush()
    steps = None if duration_s is None else int(round(duration_s * scenario.run.control_rate_hz))
    try:
        sim.run(max_steps=steps)
    finally:
        sim.close()
        if record:
            digest = sim.record(record)
            print(f"sitl: wrote {record} (actuator sha256 {digest})", flush=True)
        end = time.monotonic()
        wall = end - getattr(sim, "wall0", end)
        rate = sim.k / wall if wall > 0 else 0.0
        # The whole run includes waiting for the autopilot to start; the
        # steady rate counts from its first answer.
        steady = ""
        if sim.first_step_wall is not None and sim.k > 1 and end > sim.first_step_wall:
            steady = f"; steady {(sim.k - 1) / (end - sim.first_step_wall):.0f} steps/s after the first answer"
        print(
            f"sitl stopped at t = {sim.t:.3f} s after {sim.k} steps in {wall:.3f} s wall "
            f"({rate:.0f} steps/s, {sim.t / wall if wall > 0 else 0:.2f}x real time; {sim.repeats} repeated states"
            f"{steady}; {sim.link.foreign} datagrams from other addresses rejected)",
            file=sys.stderr,
            flush=True,
        )
    return 0
