"""Record a flight with ppc-mav log, analyse the log alone, and compare with
the offline loop flying the same scenario; pymavlink's own tools read the log."""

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

from .pair import CONFIGS, _instances

pytestmark = pytest.mark.timeout(240)
CLI = [sys.executable, "-m", "ppc_mav.cli"]
CONFIG = "paper_case1_inverse_law.toml"
SECONDS = 10.0


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("flight")
    log = out / "flight.tlog"
    instance = next(_instances)
    rec = subprocess.Popen(
        CLI + ["log", "--out", str(log), "--instance", str(instance)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    time.sleep(1.0)
    pair = subprocess.run(
        CLI
        + [
            "sitl",
            str(CONFIGS / CONFIG),
            "--instance",
            str(instance),
            "--speed",
            "0",
            "--autostart",
            "mission",
            "--duration",
            str(SECONDS),
            "--log-dir",
            str(out / "log"),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    time.sleep(0.5)
    rec.send_signal(signal.SIGINT)
    rec_out, _ = rec.communicate(timeout=20)
    assert pair.returncode == 0, pair.stdout + pair.stderr
    assert rec.returncode == 0, rec_out
    analysed = subprocess.run(
        CLI + ["analyze", str(log), "--out", str(out / "analysis")], capture_output=True, text=True, timeout=120
    )
    assert analysed.returncode == 0, analysed.stdout + analysed.stderr
    return log, out / "analysis", analysed.stdout


def test_mavlogdump_reads_the_log(flight):
    log, _, _ = flight
    dump = Path(sys.executable).with_name("mavlogdump.py")
    out = subprocess.run(
        [sys.executable, str(dump), "--types", "HEARTBEAT,ATTITUDE", str(log)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("HEARTBEAT") >= 5 and out.stdout.count("ATTITUDE") > 100


def test_analysis_writes_metrics_figures_and_a_summary(flight):
    _, analysis, stdout = flight
    metrics = json.loads((analysis / "metrics.json").read_text())
    assert metrics["funnel_held"] is True
    assert {p.name for p in analysis.glob("*.png")} >= {
        "fig02_attitude.png",
        "fig03_tracking_error.png",
        "fig06_disturbance.png",
        "fig07_control.png",
    }
    assert "funnel held: yes" in stdout


def test_metrics_from_the_log_agree_with_the_offline_run(flight):
    """The log samples the internals at 50 Hz (the offline run keeps every
    1 kHz step) and carries float32, so the comparison is of physical
    quantities at that resolution: the verdict is the same, the steady-state
    RMS error within 10 %, the margin within 0.01, and the largest applied
    input within 30 % (a 50 Hz sample can miss the 1 kHz peak)."""
    _, analysis, _ = flight
    logged = json.loads((analysis / "metrics.json").read_text())
    scenario = load_scenario(CONFIGS / CONFIG)
    scenario = dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration_s=SECONDS))
    offline = compute_metrics(simulate(scenario).timeseries, transient_s=scenario.run.transient_s)
    assert logged["funnel_held"] == offline["funnel_held"]
    assert abs(logged["min_funnel_margin"] - offline["min_funnel_margin"]) < 0.01
    for axis in ("roll", "pitch", "yaw"):
        a, b = logged["rms_error_rad"][axis], offline["rms_error_rad"][axis]
        assert abs(a - b) <= 0.1 * b + 1e-7, (axis, a, b)
        u_log, u_off = logged["max_abs_u"][axis], offline["max_abs_u"][axis]
        assert u_log <= u_off * 1.0001 and u_log >= 0.7 * u_off, (axis, u_log, u_off)
        assert logged["observer_rms_error"][axis] < 0.1  # rad/s^2, against truth from the SITL
