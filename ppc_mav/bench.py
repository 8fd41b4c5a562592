"""Benchmarks that print figures (``ppc-mav bench``); never timed assertions.

Each figure is measured in this process, side by side, so ratios compare
like with like on whatever machine runs them.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import time
from pathlib import Path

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
        "config": str(config), "engine": result.engine, "control_rate_hz": scenario.run.control_rate_hz,
        "sim_seconds": seconds, "us_per_step": best * 1e6, "real_time_factor": dt / best,
    }


def run_benchmarks(config: str | Path, *, seconds: float = 5.0) -> list[dict]:
    rows = [step_cost(config, seconds=seconds, engine="numpy")]
    if compiled.available():
        rows.append(step_cost(config, seconds=seconds, engine="compiled"))
    return rows


def format_rows(rows: list[dict]) -> str:
    head = f"{'engine':10s} {'us/step':>10s} {'x real time':>12s}  scenario"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['engine']:10s} {r['us_per_step']:10.2f} {r['real_time_factor']:12.1f}  {r['config']} @ {r['control_rate_hz']:g} Hz")
    if len(rows) == 2:
        lines.append(f"compiled / numpy speed-up: {rows[0]['us_per_step'] / rows[1]['us_per_step']:.1f}x")
    return "\n".join(lines)


def write_report(rows: list[dict], path: Path, pair: dict | None = None) -> None:
    report = {"machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
              "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "step_cost": rows, "pair": pair}
    path.write_text(json.dumps(report, indent=2) + "\n")
