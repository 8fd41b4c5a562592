"""How many vehicles fly in real time at once (``ppc-mav bench --swarm``).

For K = 1, 2, 4, ... the hosts the launcher starts for ``ppc-mav sitl
--count K`` (one SITL process for all K and one autopilot process per core,
each vehicle on its own ports) fly every vehicle's mission at 1x real time
for a few simulated seconds; the SITL reports each vehicle's real-time factor from its first
answer on. A row reports the slowest vehicle's factor (a swarm holds real time
only if every vehicle does) and the aggregate vehicle-steps per second.

The reference, measured in the same run: one vehicle in the same hosts as
fast as possible (``--speed 0``), the most vehicle-steps per second they do
with one vehicle. Real time for K vehicles
needs ``K * 1000`` vehicle-steps/s at 1 kHz; the ratio says what share of the
one-vehicle capacity the swarm reaches.

The load average is printed beside every row: on a machine others use, the
factors are pessimistic.
"""

from __future__ import annotations

import re
import sys
import tempfile

from . import bench_flight as flight
from .bench_flight import FlightError
from .bench_machine import load_average
from .launch import autopilot_hosts, host_ranges

HOLDS = 0.98  #: a swarm "holds real time" when its slowest vehicle runs at least this fast
SWARM_LINE = re.compile(
    r"sitl swarm: (\d+) vehicles, (\d+) vehicle-steps/s in all, slowest vehicle ([\d.]+)x real time"
)


SWARM_TIMEOUT_S = 120.0  #: the SITL's start-up allowance; 20 s per simulated vehicle-second on top


def fly(config: str, count: int, seconds: float, speed: float, instance: int, hosts: int | None = None) -> dict:
    """One swarm flight: the hosts as the launcher starts them, also for K = 1
    (``ppc-mav sim --count K`` and one ``ppc-mav autopilot --count k`` per
    core, :func:`ppc_mav.launch.host_ranges`),
    every vehicle on its mission; its figures as the SITL reports them. As the
    launcher does, the ports are checked first: when another program holds
    them, the swarm flies on the next instances that are free."""
    instance = flight.free_instance(config, instance, count)
    base = [sys.executable, "-m", "ppc_mav.cli"]
    load = load_average()
    sim = base + ["sim", str(config), "--instance", str(instance), "--count", str(count)]
    ranges = host_ranges(instance, count, autopilot_hosts(count, hosts))
    sim += ["--duration", str(seconds), "--speed", str(speed), "--autopilot-hosts", str(len(ranges))]
    with tempfile.TemporaryDirectory(prefix="ppc-mav-swarm-logs-") as logs:  # logged as flown, not kept
        autopilots = [
            base
            + ["autopilot", str(config), "--instance", str(first), "--count", str(k), "--autostart", "mission"]
            + ["--log-dir", logs]
            for first, k in ranges
        ]
        sim_text, _ = flight.fly(autopilots, sim, SWARM_TIMEOUT_S + 20 * seconds * count, f"the swarm of {count}")
    found = SWARM_LINE.search(sim_text)
    if found is None:
        raise FlightError(f"the swarm of {count} ran but its SITL printed no swarm summary: {sim_text[-1500:]}")
    return {
        "count": count,
        "autopilot_hosts": len(autopilots),
        "speed": speed,
        "seconds": seconds,
        "load_average": load,
        "vehicle_steps_per_s": int(found.group(2)),
        "slowest_real_time_factor": float(found.group(3)),
    }


def run(
    config: str,
    *,
    seconds: float = 4.0,
    max_count: int = 32,
    instance: int = 210,
    hosts: int | None = None,
    progress=None,
) -> dict:
    """Rows for K = 1, 2, 4, ... up to ``max_count``; stops doubling after the
    first K well below real time (the next would only be slower). The swarms
    start at ``instance``, or lower when the largest would run past the last
    system id."""
    from .config import load_scenario

    instance = max(0, min(instance, load_scenario(config).autopilot.last_instance() - max_count + 1))
    reference = fly(config, 1, seconds, 0.0, instance, hosts)
    if progress:
        progress(
            f"reference, one vehicle as fast as possible: {reference['vehicle_steps_per_s']} vehicle-steps/s "
            f"(load {reference['load_average']})"
        )
    rows, k = [], 1
    while k <= max_count:
        row = fly(config, k, seconds, 1.0, instance, hosts)
        row["of_reference"] = row["vehicle_steps_per_s"] / max(reference["vehicle_steps_per_s"], 1)
        rows.append(row)
        if progress:
            progress(format_row(row))
        if row["slowest_real_time_factor"] < 0.5:
            break
        k *= 2
    held = [r["count"] for r in rows if r["slowest_real_time_factor"] >= HOLDS]
    return {"reference": reference, "rows": rows, "largest_real_time": max(held) if held else 0, "holds": HOLDS}


def format_row(r: dict) -> str:
    return (
        f"{r['count']:4d} {r['autopilot_hosts']:6d} {r['slowest_real_time_factor']:12.2f} {r['vehicle_steps_per_s']:16d} "
        f"{r['of_reference']:14.2f}   {r['load_average']}"
    )


HEAD = f"{'K':>4s} {'hosts':>6s} {'x real time':>12s} {'vehicle-steps/s':>16s} {'of reference':>14s}   load average (1, 5, 15 min)"


def format_report(r: dict) -> str:
    ref = r["reference"]
    lines = [
        (
            f"reference: one vehicle in the swarm hosts as fast as possible, {ref['vehicle_steps_per_s']} "
            f"vehicle-steps/s (load {ref['load_average']})"
        ),
        HEAD,
        "-" * len(HEAD),
    ]
    lines += [format_row(row) for row in r["rows"]]
    lines.append(f"largest K whose slowest vehicle holds real time (>= {r['holds']:g}x): {r['largest_real_time']}")
    return "\n".join(lines)
