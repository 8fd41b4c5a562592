"""``ppc-mav sitl``: the autopilot and the SITL as separate processes.

Each vehicle is two child processes (``ppc-mav autopilot`` and ``ppc-mav
sim``) started with the same scenario and instance number; a swarm
(``--count`` K > 1) shares one SITL process and a few autopilot processes
(one per core), each vehicle on its own ports. Ctrl-C or SIGTERM
stops them all (SIGTERM, then SIGKILL after a grace period); if one child
dies, the others are stopped too and the exit code says so.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time


def child_commands(
    config: str, instance: int, extra_sim: list[str], extra_ap: list[str] = (), count: int | None = None
) -> list[list[str]]:
    """The two children of one vehicle, or with ``count`` the two hosts of a
    swarm of instances ``instance``..``instance + count - 1``."""
    base = [sys.executable, "-m", "ppc_mav.cli"]
    many = ["--count", str(count)] if count is not None else []
    return [
        base + ["autopilot", config, "--instance", str(instance)] + many + list(extra_ap),
        base + ["sim", config, "--instance", str(instance)] + many + extra_sim,
    ]


def autopilot_hosts(count: int, asked: int | None = None) -> int:
    """How many autopilot processes share a swarm of ``count``: ``asked``, or one per core."""
    return asked or min(os.cpu_count() or 1, count)


def host_ranges(instance: int, count: int, hosts: int) -> list[tuple[int, int]]:
    """``(first instance, vehicles)`` of each of ``hosts`` autopilot processes
    sharing instances ``instance``..``instance + count - 1`` as evenly as they
    can: the autopilots' work is most of a swarm's (about 120 of 185 us per
    vehicle-step, ``bench_pair.in_process``) and one process uses one core,
    while the SITL host of an 8-vehicle swarm waited 70 % of its time in a profile."""
    hosts = max(1, min(hosts, count))
    sizes = [count // hosts + (1 if j < count % hosts else 0) for j in range(hosts)]
    starts = [instance + sum(sizes[:j]) for j in range(hosts)]
    return list(zip(starts, sizes))


def describe(scenario, instance: int) -> str:
    ap = scenario.autopilot.for_instance(instance)
    return (
        f"vehicle {instance}: sysid {ap.system_id}; connect a ground station to udp:{ap.remote_host}:{ap.gcs_remote_port} "
        f"(e.g. mavproxy.py --master=udpin:0.0.0.0:{ap.gcs_remote_port}), MAVSDK to udpin://0.0.0.0:{ap.api_remote_port}; "
        f"SITL link {ap.sim_remote_port} <-> {ap.sim_local_port}\n"
        "  MAVProxy's 'mode NAME' fails for PX4 vehicles; in MAVProxy type 'long DO_SET_MODE 1 6' (OFFBOARD), "
        "'long DO_SET_MODE 1 4 N' (N: 2 TAKEOFF, 3 HOLD, 4 MISSION, 5 RTL, 6 LAND), 'long DO_SET_MODE 1 7' "
        "(STABILIZED); or use 'ppc-mav gcs mode NAME'"
    )


def run_pair(
    config: str,
    scenario,
    instance: int,
    count: int,
    extra_sim: list[str],
    extra_ap: list[str] = (),
    grace_s: float = 3.0,
    shared: bool = False,
    autopilot_hosts: int = 1,
) -> int:
    from .ports import clash, pair_ports

    taken = clash(lambda i: pair_ports(scenario.autopilot.for_instance(i)), instance, count)
    if taken:
        print(f"ppc-mav sitl: {taken}", file=sys.stderr)
        return 1
    procs: list[subprocess.Popen] = []
    stopping = {"flag": False}

    def stop(signum, frame):
        stopping["flag"] = True

    old_int = signal.signal(signal.SIGINT, stop)
    old_term = signal.signal(signal.SIGTERM, stop)
    code = 0
    try:
        for i in range(instance, instance + count):
            print(describe(scenario, i), flush=True)
            if not shared:
                procs += [subprocess.Popen(cmd) for cmd in child_commands(config, i, extra_sim, extra_ap)]
        if shared:  # one SITL process for all K; the autopilots in ``autopilot_hosts`` processes
            for first, k in host_ranges(instance, count, autopilot_hosts):
                procs.append(subprocess.Popen(child_commands(config, first, extra_sim, extra_ap, k)[0]))
            hosts = ["--autopilot-hosts", str(autopilot_hosts)]  # the SITL sends each host its states in one datagram
            procs.append(subprocess.Popen(child_commands(config, instance, extra_sim + hosts, extra_ap, count)[1]))
        while not stopping["flag"]:
            dead = [p for p in procs if p.poll() is not None]
            if dead:
                # A SITL that ran its --duration exits 0: a normal end of the run.
                code = next((p.returncode for p in dead if p.returncode), 0)
                if code:
                    print(f"ppc-mav sitl: a child exited with code {code}; stopping the rest", file=sys.stderr)
                break
            time.sleep(0.1)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for p in procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    return code
