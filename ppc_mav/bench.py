"""Benchmarks that print figures (``ppc-mav bench``); never timed assertions.

Each figure is measured in this process, side by side, so ratios compare
like with like on whatever machine runs them.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from .config import load_scenario
from .sim import compiled
from .sim.closed_loop import simulate


def step_cost(config: str | Path, *, seconds: float, engine: str, repeats: int = 3) -> dict:
    """Best-of-``repeats`` cost of one closed-loop step (controller, observer,
    physics and recording) for ``seconds`` of simulated time."""
    scenario = load_scenario(config)
    run = dataclasses.replace(scenario.run, duration_s=seconds, transient_s=min(scenario.run.transient_s, seconds / 2))
    scenario = dataclasses.replace(scenario, run=run)
    best = float("inf")
    for _ in range(repeats):
        result = simulate(scenario, engine=engine)
        best = min(best, result.wall_seconds / max(result.steps, 1))
    dt = 1.0 / scenario.run.control_rate_hz
    return {
        "config": str(config),
        "engine": result.engine,
        "control_rate_hz": scenario.run.control_rate_hz,
        "sim_seconds": seconds,
        "us_per_step": best * 1e6,
        "real_time_factor": dt / best,
    }


def rotorpy_step_cost(seconds: float, repeats: int = 2) -> dict | None:
    """RotorPy's cost per 1 kHz step, when it is installed (the ``rotorpy``
    extra): its Environment with the Crazyflie multirotor, its SE(3)
    controller and a hover trajectory, which is RotorPy's own closed loop of
    controller and rigid-body physics. None without RotorPy."""
    try:
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.environments import Environment
        from rotorpy.trajectories.hover_traj import HoverTraj
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
        from rotorpy.world import World
    except ImportError:
        return None
    import rotorpy

    rate = 1000.0
    best = float("inf")
    for _ in range(repeats):
        env = Environment(
            vehicle=Multirotor(quad_params),
            controller=SE3Control(quad_params),
            trajectory=HoverTraj(),
            sim_rate=rate,
            world=World.empty([-5, 5, -5, 5, -5, 5]),
        )
        wall0 = time.perf_counter()
        env.run(t_final=seconds, use_mocap=False, terminate=False, plot=False, animate_bool=False, verbose=False)
        best = min(best, (time.perf_counter() - wall0) / (seconds * rate))
    return {
        "engine": "rotorpy",
        "version": getattr(rotorpy, "__version__", "?"),
        "scenario": "RotorPy Environment: Crazyflie Multirotor + SE3Control, hover",
        "control_rate_hz": rate,
        "sim_seconds": seconds,
        "us_per_step": best * 1e6,
        "real_time_factor": (1.0 / rate) / best,
    }


BATCH_SIZES = (1, 64, 1024, 4096)


def batch_throughput(
    config: str | Path,
    sizes=BATCH_SIZES,
    *,
    vehicle_steps: float = 4e6,
    numpy_vehicle_steps: float = 2e5,
    numpy_max_steps: int = 2000,
    repeats: int = 3,
) -> list[dict]:
    """Vehicle-steps per second of the batch engines for each N: the compiled
    kernel (metrics folded in at every recorded step, no time series: how
    sweeps fly) and the plain
    numpy batch, on N copies of ``config`` with the initial attitude spread
    so the vehicles differ. About ``vehicle_steps`` per measurement (fewer
    for numpy, which is slower, and at most ``numpy_max_steps`` steps: one
    numpy vehicle takes a few hundred microseconds a step, so 2e5 of them
    alone were a minute of the bench), best of ``repeats``."""
    from .sim import batch_numpy

    base = load_scenario(config)
    dt = 1.0 / base.run.control_rate_hz
    rows = []
    for n in sizes:
        scale = np.linspace(0.5, 1.0, n)
        x0 = np.array(base.initial_state)
        scenarios = [
            dataclasses.replace(base, initial_state=tuple(np.concatenate([x0[:3] * c, x0[3:]]))) for c in scale
        ]
        row = {"n_vehicles": n}
        if compiled.available():
            packed = compiled.pack(scenarios)
            steps = max(20, int(vehicle_steps / n))
            every = base.run.record_every  # the metrics fold every recorded step, as in a sweep
            compiled.run(packed, steps=1, dt=dt, substeps=base.run.physics_substeps, record_every=every, record=False)
            best = float("inf")
            for _ in range(repeats):
                wall0 = time.perf_counter()
                compiled.run(
                    packed,
                    steps=steps,
                    dt=dt,
                    substeps=base.run.physics_substeps,
                    record_every=every,
                    record=False,
                    transient_s=min(base.run.transient_s, steps * dt / 2),
                )
                best = min(best, time.perf_counter() - wall0)
            row.update(compiled_steps=steps, compiled_vehicle_steps_per_s=n * steps / best)
            arrays = packed.arrays
            steps = max(5, min(numpy_max_steps, int(numpy_vehicle_steps / n)))
            best = float("inf")
            for _ in range(max(1, repeats - 1)):
                wall0 = time.perf_counter()
                batch_numpy.run(arrays, n, steps=steps, dt=dt, substeps=base.run.physics_substeps, record_every=steps)
                best = min(best, time.perf_counter() - wall0)
            row.update(numpy_steps=steps, numpy_vehicle_steps_per_s=n * steps / best)
        rows.append(row)
    return rows


def run_benchmarks(config: str | Path, *, seconds: float = 5.0, rotorpy_seconds: float = 1.0) -> list[dict]:
    """One offline closed-loop step per engine, and RotorPy's when installed."""
    rows = [step_cost(config, seconds=seconds, engine="numpy")]
    if compiled.available():
        rows.append(step_cost(config, seconds=seconds, engine="compiled"))
    if rotorpy_seconds > 0:
        theirs = rotorpy_step_cost(rotorpy_seconds)
        if theirs is not None:
            rows.append(theirs)
    return rows


def format_rows(rows: list[dict]) -> str:
    head = f"{'engine':10s} {'us/step':>10s} {'x real time':>12s}  scenario"
    lines = [head, "-" * len(head)]
    for r in rows:
        where = r.get("config") or r.get("scenario")
        lines.append(
            f"{r['engine']:10s} {r['us_per_step']:10.2f} {r['real_time_factor']:12.1f}  {where} @ {r['control_rate_hz']:g} Hz"
        )
    by = {r["engine"]: r for r in rows}
    if "numpy" in by and "compiled" in by:
        lines.append(f"compiled / numpy speed-up: {by['numpy']['us_per_step'] / by['compiled']['us_per_step']:.1f}x")
    for ours in ("numpy", "compiled"):
        if ours in by and "rotorpy" in by:
            lines.append(
                f"{ours} / RotorPy speed-up per simulated second: "
                f"{by['rotorpy']['us_per_step'] / by[ours]['us_per_step']:.0f}x"
            )
    return "\n".join(lines)


def format_batch(rows: list[dict]) -> str:
    head = f"{'N':>6s} {'compiled vehicle-steps/s':>26s} {'numpy batch vehicle-steps/s':>29s} {'ratio':>7s}"
    lines = [head, "-" * len(head)]
    for r in rows:
        c, p = r.get("compiled_vehicle_steps_per_s"), r.get("numpy_vehicle_steps_per_s")
        ratio = f"{c / p:7.0f}" if c and p else "      -"
        lines.append(f"{r['n_vehicles']:6d} {c or 0:26.3g} {p or 0:29.3g} {ratio}")
    return "\n".join(lines)


def write_report(
    rows: list[dict], path: Path, pair: dict | None = None, batch: list[dict] | None = None, **extra
) -> None:
    """``extra``: further sections (``machine``, ``flops``, ``swarm``) as they are."""
    report = {
        "machine": {
            "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
            "cores": os.cpu_count(),
        },
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "step_cost": rows,
        "batch": batch,
        "pair": pair,
        **extra,
    }
    path.write_text(json.dumps(report, indent=2) + "\n")
