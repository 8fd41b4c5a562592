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

import os
import re
import subprocess
import sys

from .bench_machine import load_average
from .launch import host_ranges

HOLDS = 0.98  #: a swarm "holds real time" when its slowest vehicle runs at least this fast
SWARM_LINE = re.compile(
    r"sitl swarm: (\d+) vehicles, (\d+) vehicle-steps/s in all, slowest vehicle ([\d.]+)x real time"
)


def fly(config: str, count: int, seconds: float, speed: float, instance: int, hosts: int | None = None) -> dict:
    """One swarm flight: the hosts as the launcher starts them, also for K = 1
    (``ppc-mav sim --count K`` and one ``ppc-mav autopilot --count k`` per
    core, :func:`ppc_mav.launch.host_ranges`),
    every vehicle on its mission; its figures as the SITL reports them."""
    base = [sys.executable, "-m", "ppc_mav.cli"]
    where = [str(config), "--instance", str(instance), "--count", str(count)]
    load = load_average()
    aps = [
        subprocess.Popen(
            base + ["autopilot", str(config), "--instance", str(first), "--count", str(k), "--autostart", "mission"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for first, k in host_ranges(instance, count, hosts or os.cpu_count() or 1)
    ]
    try:
        sim = subprocess.run(
            base + ["sim"] + where + ["--duration", str(seconds), "--speed", str(speed)],
            check=False,
            capture_output=True,
            text=True,
            timeout=120 + 20 * seconds * count,
        )
    finally:
        ap_err = ""
        for ap in aps:
            ap.terminate()
            try:
                ap_err += ap.communicate(timeout=10)[1]
            except subprocess.TimeoutExpired:
                ap.kill()
                ap_err += ap.communicate()[1]
    found = SWARM_LINE.search(sim.stderr)
    if sim.returncode != 0 or found is None:
        raise RuntimeError(f"the swarm of {count} did not run: {sim.stderr[-1500:]}\nautopilot: {ap_err[-1500:]}")
    return {
        "count": count,
        "autopilot_hosts": len(aps),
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
    first K well below real time (the next would only be slower)."""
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
