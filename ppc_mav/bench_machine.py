"""The machine a benchmark ran on, and its double-precision peak.

Peak (GFLOP/s) = cores x SIMD width in doubles x 2 if the CPU has FMA x clock
(GHz), read from ``/proc/cpuinfo``: the widest vector extension in ``flags``
(avx512f: 8 doubles, avx: 4, else sse2: 2), ``fma`` in ``flags``, and the
clock as ``cpuinfo_max_freq`` when the kernel exposes it, else the largest
``cpu MHz`` listed (a virtual machine often reports only that). This is the
textbook peak of one FMA pipe per core at the listed clock; a CPU with two
FMA pipes, or one that boosts past that clock, does more (an AMD Zen 5 here
2.2 to 3 times as much), one that splits 256-bit operations in two halves (Zen 1)
less. So the limit the batch kernel is held against is also measured, in the
same run: :func:`measured_peak` times :func:`ppc_mav.kernels.probe.fma_chains`
on one thread per core.
"""

from __future__ import annotations

import os
import platform
import threading
import time
from pathlib import Path

import numpy as np


def _cpuinfo() -> list[dict[str, str]]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return []
    cpus = []
    for block in text.strip().split("\n\n"):
        fields = {}
        for line in block.splitlines():
            key, _, value = line.partition(":")
            fields[key.strip()] = value.strip()
        cpus.append(fields)
    return cpus


def machine(measure: bool = True) -> dict:
    """The CPU, its textbook peak and (``measure``) its measured FMA throughput."""
    cpus = _cpuinfo()
    first = cpus[0] if cpus else {}
    flags = set(first.get("flags", "").split())
    width = 8 if "avx512f" in flags else 4 if "avx" in flags else 2
    fma = 2 if "fma" in flags else 1
    mhz = None
    max_freq = Path("/sys/devices/system/cpu/cpu0/cpufreq/cpuinfo_max_freq")
    if max_freq.exists():
        mhz, clock_from = int(max_freq.read_text()) / 1000.0, "cpuinfo_max_freq"
    else:
        listed = [float(c["cpu MHz"]) for c in cpus if "cpu MHz" in c]
        mhz, clock_from = (max(listed), "cpu MHz") if listed else (None, "unknown")
    cores = os.cpu_count() or 1
    peak = cores * width * fma * mhz / 1000.0 if mhz else None
    simd = "avx512f" if width == 8 else "avx" if width == 4 else "sse2"
    return {
        "cpu": first.get("model name", platform.processor() or platform.machine()),
        "cores": cores,
        "load_average": list(os.getloadavg()),
        "python": platform.python_version(),
        "simd": simd,
        "simd_doubles": width,
        "fma": fma == 2,
        "clock_mhz": mhz,
        "clock_from": clock_from,
        "peak_gflops": peak,
        "peak_formula": f"{cores} cores x {width} doubles ({simd}) x {fma} (FMA) x "
        f"{(mhz or 0) / 1000:.3f} GHz ({clock_from})",
        "measured_peak": measured_peak(cores) if measure else None,
    }


def measured_peak(threads: int | None = None, n: int = 512, reps: int = 60000, repeats: int = 5) -> dict | None:
    """GFLOP/s of fused multiply-adds on ``threads`` threads (default: one per
    core), best of ``repeats``; None without numba. About 20 ms a repeat."""
    from .kernels import probe

    if probe.fma_chains is None:
        return None
    threads = threads or os.cpu_count() or 1
    arrays = [[np.full(n, 0.5) for _ in range(probe.CHAINS)] for _ in range(threads)]
    probe.fma_chains(*arrays[0], 1, 0.999, 5e-4)  # load (or compile) first
    best = float("inf")
    for _ in range(repeats):
        jobs = [threading.Thread(target=probe.fma_chains, args=(*group, reps, 0.999, 5e-4)) for group in arrays]
        start = time.perf_counter()
        for job in jobs:
            job.start()
        for job in jobs:
            job.join()
        best = min(best, time.perf_counter() - start)
    gflops = threads * probe.FLOPS_PER_VISIT * n * reps / best / 1e9
    return {
        "gflops": gflops,
        "threads": threads,
        "per_thread_gflops": gflops / threads,
        "method": f"{probe.CHAINS} x {probe.DEPTH} fused multiply-adds per element of L1-resident arrays, "
        "one thread per core (ppc_mav/kernels/probe.py)",
    }


def load_average() -> str:
    one, five, fifteen = os.getloadavg()
    return f"{one:.2f} {five:.2f} {fifteen:.2f}"


def format_machine(m: dict) -> str:
    peak = f"{m['peak_gflops']:.1f} GFLOP/s" if m["peak_gflops"] else "unknown"
    text = (
        f"machine: {m['cpu']}, {m['cores']} cores, load average {load_average()} (1, 5, 15 min), "
        f"Python {m['python']}\ndouble-precision peak by the textbook formula {peak} = {m['peak_formula']}"
    )
    got = m.get("measured_peak")
    if got:
        text += (
            f"\nmeasured in this run: {got['gflops']:.1f} GFLOP/s of fused multiply-adds on {got['threads']} threads "
            f"({got['per_thread_gflops']:.1f} a thread; "
            f"{got['gflops'] / m['peak_gflops'] if m['peak_gflops'] else 0:.2f}x the formula)"
        )
    return text
