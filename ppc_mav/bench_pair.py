"""Lockstep throughput of the SITL pair against the bare floor (printed figures).

The floor: two processes ping-ponging the same two messages the pair
exchanges (ATTITUDE + SYSTEM_TIME one way, HIL_ACTUATOR_CONTROLS back) with
pymavlink over loopback UDP, with no physics and no controller. The pair:
the autopilot and the SITL as fast as possible in lockstep, its steps per
second as the SITL measures them.

Both are measured with each waiting strategy of :data:`WAITS`, floor then
pair, one strategy after the other (on a shared machine the two numbers of a
row are then close in time), and the whole round ``repeats`` times; the report
gives the median of each and every value measured. The floor waits exactly as the pair does: the
responder as the autopilot (busy-poll up to its ``spin_us``), the driver as
the SITL (up to its ``spin_us``), then block in ``select``. One more floor,
labelled as such, uses this project's fast codec instead of pymavlink: what
the link costs with the codec the pair itself uses. :func:`least` runs the
least a lockstep pair could do over that link: the fast codec and the
compiled kernels of one step (measurement, reference, law with its check,
physics with its divergence test) and nothing else, no commander, checks or
telemetry: how near the floor a pair of Python processes can come with
these kernels. Last, :func:`in_process` times each side's compute per step
with no link at all.
"""

from __future__ import annotations

import dataclasses
import os
import re
import select
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import bench_flight as flight
from .mavlink.codec import Codec
from .mavlink.fastcodec import LockstepCodec


@dataclasses.dataclass(frozen=True)
class Wait:
    """How a process waits for the next datagram."""

    name: str
    autopilot_spin_us: float  #: busy-poll this long after each answer, then select (0: select at once)
    sitl_spin_us: float  #: the same for the SITL waiting for the answer
    spin_yield: bool  #: sched_yield after each empty poll


#: the autopilot's and the SITL's defaults (AutopilotConfig.spin_us = 300, SitlConfig.spin_us = -1 -> 1000 as
#: fast as possible) with and without yielding, and blocking alone
WAITS = (
    Wait("select", 0.0, 0.0, False),
    Wait("spin", 300.0, 1000.0, False),
    Wait("spin+yield", 300.0, 1000.0, True),
)
WAIT_BY_NAME = {w.name: w for w in WAITS}

#: How the children below wait for the next datagram on their socket ``s``:
#: busy-poll up to ``spin_s``, yielding the core with ``give_way``, then block
#: in select, as the autopilot does.
CHILD_WAIT = r"""
clock = time.perf_counter
def wait():
    end = clock() + spin_s
    while True:
        try:
            return s.recvfrom(65535)[0]
        except BlockingIOError:
            pass
        if clock() >= end:
            select.select([s], [], [])
        elif give_way:
            os.sched_yield()
"""

RESPONDER = (
    r"""
import os, select, socket, sys, time
from ppc_mav.mavlink.codec import Codec
from ppc_mav.mavlink.fastcodec import LockstepCodec, SYSTEM_TIME
port, peer, spin_s = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]) * 1e-6
give_way, fast = sys.argv[4] == "1", sys.argv[5] == "1"
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", port)); s.setblocking(False)
c = Codec(1, 1)
f = LockstepCodec(c)
controls = [0.0] * 16
"""
    + CHILD_WAIT
    + r"""
while True:
    data = wait()
    if fast:
        frames = f.decode_fast(data)
        if not frames:
            break
        stamp = [m for m in frames if m.msgid == SYSTEM_TIME][0].fields[0]
        s.sendto(f.encode_hil_actuator_controls(stamp, controls, 129, 0), ("127.0.0.1", peer))
        continue
    msgs = c.parse_datagram(data)
    if not msgs:
        break
    stamp = [m for m in msgs if m.get_type() == "SYSTEM_TIME"][0].time_unix_usec
    s.sendto(c.encode(c.mav.hil_actuator_controls_encode(stamp, controls, 129, 0)), ("127.0.0.1", peer))
"""
)


def _wait(sock, spin_s: float, give_way: bool) -> bytes:
    end = time.perf_counter() + spin_s
    while True:
        try:
            return sock.recvfrom(65535)[0]
        except BlockingIOError:
            pass
        if time.perf_counter() >= end:
            ready, _, _ = select.select([sock], [], [], 1.0)
            if not ready:
                raise TimeoutError("the floor responder did not answer")
        elif give_way:
            os.sched_yield()


def _send_first_again(sock, frame, peer, k, started, patience_s) -> None:
    """No answer to step ``k``'s ``frame`` within :func:`_wait`'s timeout.
    The first can go out before a child still starting (a loaded machine)
    has bound its port: it is sent again, for ``patience_s`` from
    ``started``; past that, or at a later step, the TimeoutError goes on."""
    if k > 0 or time.perf_counter() - started > patience_s:
        raise
    sock.sendto(frame, ("127.0.0.1", peer))


LEAST = (
    r"""
import dataclasses, os, select, socket, sys, time
import numpy as np
from ppc_mav.autopilot.vehicle import Vehicle
from ppc_mav.config import load_scenario
from ppc_mav.kernels.controller import measured_state
from ppc_mav.kernels.layout import OUT
from ppc_mav.mavlink.wire import sim_time_s
config, port, peer, spin_s, give_way = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]) * 1e-6, sys.argv[5] == "1"
scenario = load_scenario(config)
ap = dataclasses.replace(scenario.autopilot, autostart="mission", sdlog_mode=-1)
v = Vehicle(dataclasses.replace(scenario, autopilot=ap), ap)  # the first state arms it in AUTO.MISSION: the law engaged, the reference running
fast, att, mission = v.sim_link, v.attitude, v.reference.mission
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", port)); s.setblocking(False)
"""
    + CHILD_WAIT
    + r"""
first = True
while True:
    data = wait()
    frames = fast.decode_fast(data)
    if not frames:
        break
    attitude, stamp = frames[0].fields, frames[1].fields[0]  # ATTITUDE, SYSTEM_TIME
    u = [0.0, 0.0, 0.0]
    if first:
        v.on_sim_datagram(data, 0.0, lambda frame: None)
        prev, t0, first = v.euler, v.reference.mission_t0, False
    else:
        t = sim_time_s(stamp)
        m = np.empty(9)
        if measured_state(prev, False, *attitude[1:7], m) == 0:
            prev = m[:3]
            if att.ctrl.step_checked(att.ctrl_state, t, m[:6], mission.derivatives2(t - t0)) == 0:
                u = att.ctrl.out[OUT.u].tolist()
    s.sendto(fast.encode_hil_actuator_controls(stamp, u + [0.0] * 13, 129, 0), ("127.0.0.1", peer))
"""
)


def least(config: str, steps: int = 5000, wait: str = "spin+yield") -> dict:
    """Steps per second of the least lockstep pair (see the module
    docstring), waiting as ``wait`` says: this process as the SITL (the
    scenario's rig, stepped by the compiled RK4 with the divergence test,
    its ATTITUDE and SYSTEM_TIME encoded by the fast codec), a child as the
    autopilot (the compiled measurement, mission reference and PPC step with
    its funnel check; the answer encoded by the fast codec). No ground
    truth, commander, datagram checks or telemetry. The rig only: ValueError
    for a scenario with another airframe."""
    from sitl.server import DIVERGED, Sitl

    from .config import load_scenario
    from .mavlink.wire import sim_time_us, time_boot_ms

    s = load_scenario(config)
    if s.sitl.airframe != "rig":
        raise ValueError(f"least: {config} flies the {s.sitl.airframe}; the least pair is the rig's")
    w = WAIT_BY_NAME[wait]
    sim = Sitl(s, s.sitl, 0, 0, s.autopilot.system_id)  # its airframe and codec; its own socket is not used
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    port, peer = sock.getsockname()[1], _free_udp_port()
    child = subprocess.Popen(
        [sys.executable, "-c", LEAST, str(config), str(peer), str(port), str(w.autopilot_spin_us),
         "1" if w.spin_yield else "0"]
    )  # fmt: skip
    air, fast, dt, spin_s = sim.air, sim.fast, sim.dt, w.sitl_spin_us * 1e-6
    started = time.perf_counter()
    try:
        u = np.zeros(air.inputs)
        idle = 0
        t0 = None
        for k in range(steps + 200):
            if k == 200:
                t0 = time.perf_counter()  # after a warm-up
            t_us, ms = sim_time_us(k * dt), time_boot_ms(k * dt)
            frame = fast.encode_attitude(ms, *air.attitude_values()) + fast.encode_system_time(t_us, ms)
            sock.sendto(frame, ("127.0.0.1", peer))
            while True:
                try:
                    data = _wait(sock, spin_s, w.spin_yield)
                except TimeoutError:  # the child loads a vehicle and its kernels before it binds
                    _send_first_again(sock, frame, peer, k, started, 120.0)
                    continue
                frames = fast.decode_fast(data)
                if frames and frames[0].fields[0] == t_us:
                    u = np.array(frames[0].fields[1][: air.inputs])
                    idle += not u.any()  # zeros: the law did not step (its first state, or a fault)
                    break
            if not air.advance_within(k * dt, u, dt, sim.substeps, True, DIVERGED):
                raise RuntimeError(f"least: the rig diverged at t = {k * dt:.3f} s")
        wall = time.perf_counter() - t0
    finally:
        sock.sendto(b"x", ("127.0.0.1", peer))  # garbage: the child stops
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
        sock.close()
        sim.close()
    if idle > 1:  # what is measured must be a law flying the rig, not a child answering zeros
        raise RuntimeError(f"least: the law answered zeros at {idle} of {steps + 200} steps")
    return {"wait": wait, "steps": steps, "steps_per_s": steps / wall}


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def floor(round_trips: int = 5000, port: int = 4700, wait: str = "select", fast_codec: bool = False) -> dict:
    """Round trips per second of the bare ping-pong with waiting strategy
    ``wait`` (a name in :data:`WAITS`); ``fast_codec`` swaps pymavlink for
    :class:`~ppc_mav.mavlink.fastcodec.LockstepCodec` on both sides."""
    w = WAIT_BY_NAME[wait]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", port))
        peer = port + 1
    except OSError:  # another benchmark on this machine holds the default ports: take free ones
        sock.bind(("127.0.0.1", 0))
        port, peer = sock.getsockname()[1], _free_udp_port()
    sock.setblocking(False)
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            RESPONDER,
            str(peer),
            str(port),
            str(w.autopilot_spin_us),
            "1" if w.spin_yield else "0",
            "1" if fast_codec else "0",
        ]
    )
    codec = Codec(1, 1)
    fast = LockstepCodec(codec)
    spin_s = w.sitl_spin_us * 1e-6
    time.sleep(0.5)
    started = time.perf_counter()
    try:
        t0 = None
        for k in range(round_trips + 200):
            if k == 200:
                t0 = time.perf_counter()  # after a warm-up
            t_us = k * 1000
            if fast_codec:
                frame = fast.encode_attitude(k, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03) + fast.encode_system_time(t_us, k)
            else:
                frame = codec.encode(codec.mav.attitude_encode(k, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03)) + codec.encode(
                    codec.mav.system_time_encode(t_us, k)
                )
            sock.sendto(frame, ("127.0.0.1", peer))
            while True:
                try:
                    data = _wait(sock, spin_s, w.spin_yield)
                except TimeoutError:
                    _send_first_again(sock, frame, peer, k, started, 60.0)
                    continue
                if fast_codec:
                    frames = fast.decode_fast(data)
                    if frames and frames[0].fields[0] == t_us:
                        break
                else:
                    msgs = codec.parse_datagram(data)
                    if msgs and msgs[0].time_usec == t_us:
                        break
        wall = time.perf_counter() - t0
    finally:
        sock.sendto(b"x", ("127.0.0.1", peer))  # garbage: the responder stops
        child.wait(timeout=5)
        sock.close()
    return {
        "wait": wait,
        "codec": "fast" if fast_codec else "pymavlink",
        "round_trips_per_s": round_trips / wall,
        "us_per_round_trip": 1e6 * wall / round_trips,
    }


CHILD = r"""
import dataclasses, sys
from ppc_mav.config import load_scenario
role, config, instance, seconds, ap_spin, sitl_spin, give_way, log_dir = sys.argv[1:9]
s = load_scenario(config)
# onboard logging (SDLOG_MODE 0, into log_dir) only when a folder is given
logging = dict(log_dir=log_dir, sdlog_mode=0) if log_dir else dict(sdlog_mode=-1)
s = dataclasses.replace(s, autopilot=dataclasses.replace(s.autopilot, autostart="mission", spin_us=float(ap_spin),
                                                         **logging),
                        sitl=dataclasses.replace(s.sitl, speed=0.0, spin_us=float(sitl_spin)))
ap = s.autopilot.for_instance(int(instance))
if role == "autopilot":
    from ppc_mav.autopilot.process import main
    sys.exit(main(s, ap, spin_yield=give_way == "1"))
from sitl.server import main
sys.exit(main(s, s.sitl, ap.sim_remote_port, ap.sim_local_port, ap.system_id, duration_s=float(seconds),
              spin_yield=give_way == "1"))
"""


def pair(config: str, seconds: float = 10.0, instance: int = 60, wait: str = "spin+yield", log_dir: str = "") -> dict:
    """Steps per second of the autopilot and the SITL in lockstep, as fast as
    possible, both waiting as ``wait`` says (a name in :data:`WAITS`); the
    autopilot writes its onboard ULog into ``log_dir`` when one is given
    (SDLOG_MODE 0), and logs nothing otherwise (SDLOG_MODE -1)."""
    w = WAIT_BY_NAME[wait]
    instance = flight.free_instance(str(config), instance)  # another pair or bench may hold these ports
    args = [
        str(Path(config)),
        str(instance),
        str(seconds),
        str(w.autopilot_spin_us),
        str(w.sitl_spin_us),
        "1" if w.spin_yield else "0",
        str(log_dir),
    ]
    sim_text, _ = flight.fly(
        [[sys.executable, "-c", CHILD, "autopilot"] + args],
        [sys.executable, "-c", CHILD, "sim"] + args,
        600.0,
        f"the pair ({wait})",
    )
    m = re.search(r"after (\d+) steps in ([\d.]+) s wall \((\d+) steps/s", sim_text)
    steady = re.search(r"steady (\d+) steps/s after the first answer", sim_text)
    if m is None or steady is None:
        raise flight.FlightError(f"the pair ({wait}) ran but its SITL printed no step count: {sim_text[-1500:]}")
    # steps_per_s counts from the autopilot's first answer: its start-up
    # (imports, loading the compiled law) is not lockstep throughput
    return {
        "wait": wait,
        "logging": bool(log_dir),
        "steps": int(m.group(1)),
        "wall_s": float(m.group(2)),
        "steps_per_s": int(steady.group(1)),
        "steps_per_s_with_startup": int(m.group(3)),
    }


def in_process(config: str, steps: int = 5000, log_dir: str = "") -> dict:
    """Microseconds per lockstep step of each side's work, both in this one
    process with the datagrams handed over in memory (no sockets, no
    waiting): what the compute costs, apart from the link; the autopilot
    writes its onboard ULog into ``log_dir`` when one is given."""
    from ppc_mav.autopilot.vehicle import Vehicle
    from ppc_mav.config import load_scenario
    from sitl.server import Sitl

    s = load_scenario(config)
    logging = {"log_dir": log_dir, "sdlog_mode": 0} if log_dir else {"sdlog_mode": -1}
    s = dataclasses.replace(s, autopilot=dataclasses.replace(s.autopilot, autostart="mission", **logging))
    vehicle = Vehicle(s, s.autopilot)
    sim = Sitl(s, s.sitl, 0, 0, s.autopilot.system_id)
    clock = time.perf_counter
    parts = dict.fromkeys(("sitl_state", "sitl_truth", "autopilot", "sitl_decode", "sitl_advance"), 0.0)
    try:
        for k in range(steps):
            t0 = clock()
            data = sim.state_datagram()
            t1 = clock()
            truth = sim.truth_datagram() if k % sim.truth_every == 0 else None
            t2 = clock()
            vehicle.on_sim_datagram(data, 0.0)
            if truth is not None:
                vehicle.on_sim_datagram(truth, 0.0)
            answer = [d for link, d in vehicle.take_outgoing() if link == "sim"][-1]
            t3 = clock()
            u = sim.actuator_in(answer, sim.t_us())
            t4 = clock()
            sim.advance(u)
            t5 = clock()
            for key, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)):
                parts[key] += dt
    finally:
        sim.close()
        vehicle.close()
    return {k: 1e6 * v / steps for k, v in parts.items()}


def _median(values: list[float]) -> float:
    v = sorted(values)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def run(
    config: str,
    seconds: float = 10.0,
    round_trips: int = 5000,
    waits: tuple[str, ...] | None = None,
    repeats: int = 3,
    instance: int = 60,
) -> dict:
    """Floor and pair for each waiting strategy, ``repeats`` rounds, and the
    fast-codec floor with the default strategy (the last of :data:`WAITS`).
    ``floor[w]`` and ``pair[w]`` hold the medians and, under ``all``, each
    round's figure. ``instance``: the pair's ports, or the first free instance
    after it (see :func:`pair`)."""
    from .config import load_scenario

    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats!r}")
    names = waits or tuple(w.name for w in WAITS)
    floor_runs: dict[str, list] = {w: [] for w in names}
    pair_runs: dict[str, list] = {w: [] for w in names}
    fast_runs, least_runs = [], []
    least_too = load_scenario(config).sitl.airframe == "rig"  # the least pair is the rig's
    default = WAITS[-1].name
    logged_runs: dict[str, list] = {"off": [], "on": []}  # the default wait without and with the onboard ULog
    for _ in range(repeats):
        for name in names:
            floor_runs[name].append(floor(round_trips, wait=name)["round_trips_per_s"])
            pair_runs[name].append(pair(config, seconds, instance=instance, wait=name)["steps_per_s"])
        # right after the unlogged run of the same round: the two see the same load
        logged_runs["off"].append(
            pair_runs[default][-1] if default in names else pair(config, seconds, instance=instance)["steps_per_s"]
        )
        with tempfile.TemporaryDirectory(prefix="ppc-mav-bench-log-") as log_dir:
            logged_runs["on"].append(
                pair(config, seconds, instance=instance, wait=default, log_dir=log_dir)["steps_per_s"]
            )
        fast_runs.append(floor(round_trips, wait=WAITS[-1].name, fast_codec=True)["round_trips_per_s"])
        if least_too:  # right after the floor it is held against
            least_runs.append(least(config, steps=round_trips, wait=WAITS[-1].name)["steps_per_s"])
    compute = in_process(config, steps=min(5000, max(200, int(seconds * 1000))))
    with tempfile.TemporaryDirectory(prefix="ppc-mav-bench-log-") as log_dir:
        compute_logged = in_process(config, steps=min(5000, max(200, int(seconds * 1000))), log_dir=log_dir)
    floors = {w: {"wait": w, "round_trips_per_s": _median(floor_runs[w]), "all": floor_runs[w]} for w in names}
    pairs = {w: {"wait": w, "steps_per_s": _median(pair_runs[w]), "all": pair_runs[w]} for w in names}
    return {
        "repeats": repeats,
        "seconds": seconds,
        "in_process_us": compute,
        "floor": floors,
        "pair": pairs,
        "floor_fast_codec": {"wait": WAITS[-1].name, "round_trips_per_s": _median(fast_runs), "all": fast_runs},
        "least": {"wait": WAITS[-1].name, "steps_per_s": _median(least_runs), "all": least_runs}
        if least_runs
        else None,
        "pair_onboard_log": {
            "wait": default,
            **{k: {"steps_per_s": _median(v), "all": v} for k, v in logged_runs.items()},
            "in_process_autopilot_us": {"off": compute["autopilot"], "on": compute_logged["autopilot"]},
        },
        "pair_over_floor": {w: pairs[w]["steps_per_s"] / floors[w]["round_trips_per_s"] for w in names},
        "real_time_factor_at_1khz": {w: pairs[w]["steps_per_s"] / 1000.0 for w in names},
    }


def format_report(r: dict) -> str:
    lines = [
        f"medians of {r['repeats']} rounds; each round as floor/pair at the right",
        f"{'wait':11s} {'floor rt/s':>11s} {'pair steps/s':>13s} {'pair/floor':>11s} {'x real time':>12s}",
    ]
    for w in r["pair"]:
        every = ", ".join(f"{f:.0f}/{p:.0f}" for f, p in zip(r["floor"][w]["all"], r["pair"][w]["all"]))
        lines.append(
            f"{w:11s} {r['floor'][w]['round_trips_per_s']:11.0f} {r['pair'][w]['steps_per_s']:13.0f} "
            f"{r['pair_over_floor'][w]:11.2f} {r['real_time_factor_at_1khz'][w]:12.2f}   {every}"
        )
    ff = r["floor_fast_codec"]
    paired = r["pair"][ff["wait"]]["steps_per_s"] if ff["wait"] in r["pair"] else None
    share = f"; the pair ({ff['wait']}) is {paired / ff['round_trips_per_s']:.2f} of it" if paired else ""
    lines.append(
        f"(floor with the fast codec instead of pymavlink, {ff['wait']}: {ff['round_trips_per_s']:.0f} rt/s{share})"
    )
    lp = r.get("least")  # absent for a quadrotor scenario, and from measurements taken before it
    if lp:
        every = ", ".join(f"{f:.0f}/{p:.0f}" for f, p in zip(ff["all"], lp["all"]))
        lines.append(
            f"(the least pair, the fast codec and the compiled kernels of a step alone, no commander, checks or "
            f"telemetry, {lp['wait']}: {lp['steps_per_s']:.0f} steps/s, {lp['steps_per_s'] / ff['round_trips_per_s']:.2f} "
            f"of that floor   {every})"
        )
    lg = r.get("pair_onboard_log")  # absent from measurements taken before the onboard log
    if lg is not None:
        every = ", ".join(f"{a:.0f}/{b:.0f}" for a, b in zip(lg["off"]["all"], lg["on"]["all"]))
        lines.append(
            f"pair steps/s, {lg['wait']}, onboard ULog off / on (SDLOG_MODE -1 / 0): "
            f"{lg['off']['steps_per_s']:.0f} / {lg['on']['steps_per_s']:.0f}   {every}; autopilot compute per "
            f"step in one process {lg['in_process_autopilot_us']['off']:.1f} / "
            f"{lg['in_process_autopilot_us']['on']:.1f} us"
        )
    c = r["in_process_us"]
    # each part also as its share of one lockstep step of the pair, measured in the same run
    step_us = 1e6 / paired if paired else None
    parts = (
        ("autopilot", "autopilot"),
        ("SITL state", "sitl_state"),
        ("truth", "sitl_truth"),
        ("decode", "sitl_decode"),
        ("physics", "sitl_advance"),
    )
    shown = ", ".join(
        f"{label} {c[key]:.1f}" + (f" ({c[key] / step_us:.2f})" if step_us else "") for label, key in parts
    )
    lines.append(
        f"compute per step in one process, us (share of a pair step): {shown}; the autopilot's includes truth forwarding"
    )
    return "\n".join(lines)
