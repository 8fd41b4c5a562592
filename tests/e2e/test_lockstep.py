"""Lockstep through the real pair: deterministic at any pacing, and the same
flight as the offline loop up to MAVLink's float32 fields."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ppc_mav.config import load_scenario
from ppc_mav.sim.closed_loop import simulate

from .pair import CONFIGS, _instances, log_dir_args

pytestmark = pytest.mark.timeout(240)
CONFIG = "paper_case1_inverse_law.toml"
ROOT = Path(__file__).resolve().parents[2]


def fly(tmp_path, name, speed, seconds):
    out = tmp_path / f"{name}.npz"
    cmd = [
        sys.executable,
        "-m",
        "ppc_mav.cli",
        "sitl",
        str(CONFIGS / CONFIG),
        "--instance",
        str(next(_instances)),
        "--autostart",
        "mission",
        "--speed",
        str(speed),
        "--duration",
        str(seconds),
        "--record",
        str(out),
        *log_dir_args(),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return np.load(out)


def test_paced_and_fast_runs_give_identical_actuator_sequences(tmp_path):
    paced = fly(tmp_path, "paced", 1.0, 3.0)
    fast = fly(tmp_path, "fast", 0.0, 3.0)
    assert paced["u"].shape == (3000, 3)
    assert str(paced["actuator_sha256"]) == str(fast["actuator_sha256"])
    assert np.array_equal(paced["x"], fast["x"])


def test_pair_agrees_with_the_offline_loop(tmp_path):
    seconds = 5.0
    pair = fly(tmp_path, "pair", 0.0, seconds)
    scenario = load_scenario(CONFIGS / CONFIG)
    scenario = dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration_s=seconds, transient_s=1.0))
    offline = simulate(scenario, engine="numpy").timeseries
    # pair["x"][k] is the state at step k, offline y[k] the angles at step k
    y_pair = pair["x"][:, :3]
    y_off = offline.y[: len(y_pair)]
    err = np.abs(y_pair - y_off).max()
    # MAVLink carries the state and the command as float32: a relative
    # rounding of 6e-8 per step, which the closed loop does not amplify
    # with this law (measured: about 1e-6 rad).
    assert err < 1e-4, err
    print(f"largest angle difference pair vs offline over {seconds} s: {err:.3g} rad")
    # lockstep makes it independent of timing: docs/sitl.md states it, from docs/bench.json
    stored = json.loads((ROOT / "docs" / "bench.json").read_text())["agreement"]
    assert stored["seconds"] == seconds and stored["config"] == f"configs/{CONFIG}"
    assert math.isclose(err, stored["max_angle_difference_rad"], rel_tol=5e-3), (
        f"{err:.3g} rad, docs/sitl.md says {stored['max_angle_difference_rad']:.3g}: "
        "python -m ppc_mav.docs_figures --bench agreement --write"
    )
