"""The machine a benchmark ran on, and its double-precision peak.

Peak (GFLOP/s) = cores x SIMD width in doubles x 2 if the CPU has FMA x clock
(GHz), read from ``/proc/cpuinfo``: the widest vector extension in ``flags``
(avx512f: 8 doubles, avx: 4, else sse2: 2), ``fma`` in ``flags``, and the
clock as ``cpuinfo_max_freq`` when the kernel exposes it, else the largest
``cpu MHz`` listed (a virtual machine often reports only that). This is the
textbook peak of one FMA pipe per core; a CPU with two FMA pipes (or one
that splits 256-bit operations in two halves, as AMD's Zen 1 does) differs
by that factor, and the report says which formula it used.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path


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


def machine() -> dict:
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
    }


def load_average() -> str:
    one, five, fifteen = os.getloadavg()
    return f"{one:.2f} {five:.2f} {fifteen:.2f}"


def format_machine(m: dict) -> str:
    peak = f"{m['peak_gflops']:.1f} GFLOP/s" if m["peak_gflops"] else "unknown"
    return (
        f"machine: {m['cpu']}, {m['cores']} cores, load average {load_average()} (1, 5, 15 min), "
        f"Python {m['python']}\ndouble-precision peak {peak} = {m['peak_formula']}"
    )
