"""The flop counter of ``ppc-mav bench`` counts the kernel's own computation:
run on counting floats, the kernel's source flies the same flight as the
compiled kernel, and the count per step does not depend on the run length."""

from __future__ import annotations

import contextlib
import dataclasses

import numpy as np
import pytest

from ppc_mav import bench_flops
from ppc_mav.config import load_scenario

compiled = bench_flops._kernel_modules()[0]
pytestmark = pytest.mark.skipif(not compiled.available(), reason="needs numba (the 'fast' extra)")
CONFIG = "configs/paper_case1.toml"


def _fly(counted: bool, steps: int):
    s = load_scenario(CONFIG)
    packed = compiled.pack([s, dataclasses.replace(s, initial_state=(1.0, -2.0, 3.0, 0.0, 0.0, 0.0))])
    with bench_flops.counted_kernels() if counted else contextlib.nullcontext():
        return compiled.run(
            packed, steps=steps, dt=1e-3, substeps=s.run.physics_substeps, record_every=1, record=False, transient_s=0.0
        )


def test_the_counted_source_flies_the_compiled_flight():
    ref, got = _fly(False, 40), _fly(True, 40)
    # numba compiles without fast-math, so the same operations in the same order: equal to rounding
    np.testing.assert_allclose(got["metrics_axis"], ref["metrics_axis"], rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(got["metrics_scalar"], ref["metrics_scalar"], rtol=1e-12, equal_nan=True)


def test_windows_of_one_counted_flight_add_up_and_name_their_kinds():
    whole, first, second = bench_flops.count(CONFIG, 1, steps=60, windows=[(0, 60), (0, 20), (20, 60)])
    assert whole["flops_per_vehicle_step"] > 100
    # the steps of the two halves are the steps of the whole
    parts = 20 * first["flops_per_vehicle_step"] + 40 * second["flops_per_vehicle_step"]
    assert parts == pytest.approx(60 * whole["flops_per_vehicle_step"], rel=1e-12)
    assert whole["by_kind"]["mul"] > 0 and whole["by_kind"]["add"] > 0 and whole["by_kind"]["div"] > 0
    assert whole["flops_per_vehicle_step"] == pytest.approx(sum(whole["by_kind"].values()))


def test_a_counted_float_counts_each_operation():
    bench_flops.COUNTS.clear()
    x = bench_flops.Counted(2.0)
    y = (x * 3.0 + 1.0) / x - x
    assert float(y) == pytest.approx(1.5)
    assert bench_flops.COUNTS == {"mul": 1, "add": 2, "div": 1}
    assert float(bench_flops.Counted(1.0) / 0.0) == float("inf")


def test_the_fma_probe_computes_its_recurrence_and_reports_both_peaks():
    from ppc_mav import bench_machine
    from ppc_mav.kernels import probe

    arrays = [np.linspace(0.1, 0.9, 16) + k for k in range(probe.CHAINS)]
    want = [a.copy() for a in arrays]
    for _ in range(3 * probe.DEPTH):  # 3 passes of DEPTH multiply-adds, in plain numpy
        want = [w * 0.999 + 5e-4 for w in want]
    probe.fma_chains(*arrays, 3, 0.999, 5e-4)
    for got, ref in zip(arrays, want, strict=True):
        np.testing.assert_allclose(got, ref, rtol=1e-14)  # fused or not, the same recurrence
    peak = bench_machine.measured_peak(threads=1, n=64, reps=50, repeats=1)
    assert peak["threads"] == 1 and peak["gflops"] > 0
    host = {**bench_machine.machine(measure=False), "measured_peak": peak}
    text = bench_machine.format_machine(host)
    assert "textbook formula" in text and "measured in this run" in text
    rows = [{"n_vehicles": 1, "flight_steps": 10, "counted_window": [0, 10], "vehicle_steps_per_s": 1e5}]
    rows[0].update(flops_per_vehicle_step=3000.0, by_kind={"add": 1, "mul": 1, "div": 1, "sqrt": 0})
    rows[0].update(library_calls_per_vehicle_step={}, gflops=0.3, of_peak=0.003, of_measured_peak=0.0015)
    line = bench_flops.format_report(rows).splitlines()[2]
    assert "0.3%" in line and "0.1%" in line  # both fractions printed
