"""The everyday workflow with the project's own tools, end to end: launch the
pair, fly with `ppc-mav gcs`, record with `ppc-mav log`, analyse with
`ppc-mav analyze`, and compare with the offline loop."""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ppc_mav.analysis.metrics import compute_metrics
from ppc_mav.config import load_scenario
from ppc_mav.sim.closed_loop import simulate

from .pair import CONFIGS, Pair

pytestmark = pytest.mark.timeout(240)
CLI = [sys.executable, "-m", "ppc_mav.cli"]
SECONDS = 10.0


def gcs(pair, *args):
    out = subprocess.run(
        CLI + ["gcs", "--url", f"udpin:127.0.0.1:{pair.api_port}", *args], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


def test_fly_with_gcs_record_analyse_and_compare(tmp_path):
    log = tmp_path / "flight.tlog"
    with Pair("paper_case1_inverse_law.toml") as pair:
        rec = subprocess.Popen(
            CLI + ["log", "--out", str(log), "--instance", str(pair.instance)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        time.sleep(1.5)
        assert "accepted" in gcs(pair, "arm")
        assert "accepted" in gcs(pair, "mode", "MISSION")  # the autopilot flies the paper's reference
        time.sleep(SECONDS)
        assert "accepted" in gcs(pair, "disarm")
        time.sleep(0.5)
        rec.send_signal(signal.SIGINT)
        rec_out, _ = rec.communicate(timeout=20)
    assert rec.returncode == 0, rec_out
    dump = subprocess.run(
        [
            sys.executable,
            str(Path(sys.executable).with_name("mavlogdump.py")),
            "--types",
            "DEBUG_FLOAT_ARRAY",
            str(log),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert dump.returncode == 0 and dump.stdout.count("PPC") > 100, dump.stderr
    out = tmp_path / "analysis"
    an = subprocess.run(CLI + ["analyze", str(log), "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert an.returncode == 0, an.stdout + an.stderr
    logged = json.loads((out / "metrics.json").read_text())
    assert logged["funnel_held"] is True
    # Offline, the same scenario from t = 0. Through the pair the mission starts
    # a second or two into the simulation (when the mode was set), so the paper's
    # slow disturbance d(t) is slightly advanced; tolerances as in
    # test_log_analysis, with the RMS error within 25 %.
    scenario = load_scenario(CONFIGS / "paper_case1_inverse_law.toml")
    scenario = dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration_s=SECONDS))
    offline = compute_metrics(simulate(scenario).timeseries, transient_s=scenario.run.transient_s)
    assert logged["funnel_held"] == offline["funnel_held"]
    # The smallest margin is at the instant the mission starts (the yaw error
    # is 9/10 of its bound); offline that is sample 0, in the log it falls
    # between two 50 Hz samples, so the log can only see a larger one.
    assert logged["min_funnel_margin"] >= offline["min_funnel_margin"] - 0.01
    for axis in ("roll", "pitch", "yaw"):
        a, b = logged["rms_error_rad"][axis], offline["rms_error_rad"][axis]
        assert abs(a - b) <= 0.25 * b + 1e-7, (axis, a, b)
