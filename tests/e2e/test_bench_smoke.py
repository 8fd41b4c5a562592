"""``ppc-mav bench --smoke``: every benchmark runs, tiny, and reports its figures.

The figures themselves are not judged here (the machines are shared and
noisy); that they are measured, positive and written out is.
"""

from __future__ import annotations

import json
import subprocess
import sys


def test_bench_smoke_runs_every_measurement_and_writes_them(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "ppc_mav.cli", "bench", "--smoke", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=420,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = proc.stdout
    for heading in (
        "machine: ",
        "double-precision peak",
        "measured in this run: ",
        "one offline closed-loop step",
        "batch engines, N vehicles at once",
        "the batch kernel against the machine's peak",
        "lockstep through the SITL pair",
        "a swarm in real time",
        "largest K whose slowest vehicle holds real time",
    ):
        assert heading in text, text
    report = json.loads((tmp_path / "bench.json").read_text())
    engines = {r["engine"]: r for r in report["step_cost"]}
    assert {"numpy", "compiled"} <= set(engines)
    assert all(r["us_per_step"] > 0 and r["real_time_factor"] > 0 for r in engines.values())
    sizes = [r["n_vehicles"] for r in report["batch"]]
    assert sizes == [1, 64]
    for r in report["batch"]:
        assert r["compiled_vehicle_steps_per_s"] > 0 and r["numpy_vehicle_steps_per_s"] > 0
    pair = report["pair"]
    assert pair["pair_over_floor"] and all(v > 0 for v in pair["pair_over_floor"].values())
    assert all(f["round_trips_per_s"] > 0 for f in pair["floor"].values())
    assert "pair/floor" in text
    # the least pair flew the law on its steps (it raises when it answers zeros) and is held to the same floor
    assert pair["least"]["steps_per_s"] > 0 and len(pair["least"]["all"]) == len(pair["floor_fast_codec"]["all"])
    assert "the least pair, the fast codec and the compiled kernels of a step alone" in text
    assert "bench took" in text  # its own time, for the 5-minute budget
    assert report["machine_info"]["cores"] >= 1 and report["machine_info"]["cpu"]
    assert report["machine_info"]["measured_peak"]["gflops"] > 0  # the limit, measured in the same run
    for r in report["flops"]:
        assert r["flops_per_vehicle_step"] > 0 and r["gflops"] > 0 and r["of_measured_peak"] > 0
    swarm = report["swarm"]
    assert [r["count"] for r in swarm["rows"]][:1] == [1]
    assert all(r["vehicle_steps_per_s"] > 0 for r in swarm["rows"]) and swarm["reference"]["vehicle_steps_per_s"] > 0


def test_bench_swarm_runs_alone():
    proc = subprocess.run(
        [sys.executable, "-m", "ppc_mav.cli", "bench", "--smoke", "--swarm"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "a swarm in real time" in proc.stdout and "machine: " in proc.stdout
    assert "batch engines" not in proc.stdout and "lockstep through the SITL pair" not in proc.stdout
