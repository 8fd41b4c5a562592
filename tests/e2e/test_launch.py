"""Launching: several vehicles, clean shutdown on Ctrl-C and SIGTERM, the
free-running mode, and a SITL that reports a quiet autopilot."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from pymavlink import mavutil

from .pair import CONFIGS, Pair, _instances, log_dir_args

pytestmark = pytest.mark.timeout(120)
CLI = [sys.executable, "-m", "ppc_mav.cli"]


@pytest.mark.parametrize("layout", ["shared", "process-per-vehicle"])
def test_count_starts_vehicles_with_offset_ports_and_ids(layout):
    first = next(_instances)
    next(_instances)
    extra = ["--process-per-vehicle"] if layout == "process-per-vehicle" else []
    proc = subprocess.Popen(
        CLI
        + ["sitl", str(CONFIGS / "paper_case1_inverse_law.toml"), "--instance", str(first), "--count", "2"]
        + extra
        + log_dir_args(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        seen = {}
        for i in (first, first + 1):
            conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14550 + i}", source_system=255)
            hb = conn.wait_heartbeat(timeout=20)
            assert hb is not None, f"instance {i} sent no heartbeat"
            seen[i] = hb.get_srcSystem()
            conn.close()
        assert seen == {first: 1 + first, first + 1: 2 + first}
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=15)
    assert proc.returncode == 0, out
    if extra:
        assert out.count("autopilot stopped") == 2 and out.count("sitl stopped") == 2, out
    else:  # one host of each kind, every vehicle reported by the SITL's
        hosted = [int(n) for n in re.findall(r"autopilot swarm of (\d+) stopped", out)]
        assert sum(hosted) == 2 and "sitl swarm: 2 vehicles" in out, out
        assert f"sitl {1 + first}: stopped" in out and f"sitl {2 + first}: stopped" in out, out


def test_a_shared_swarm_refuses_free_running_with_one_line():
    proc = subprocess.run(
        CLI + ["sitl", str(CONFIGS / "paper_case1_inverse_law.toml"), "--count", "2", "--no-lockstep", *log_dir_args()],
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode != 0
    assert "--process-per-vehicle" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_every_process(sig):
    pair = Pair().start()
    pair.connect()
    pair.proc.send_signal(sig)
    pair.proc.wait(timeout=15)
    out = pair.proc.stdout.read()
    assert pair.proc.returncode == 0, out
    assert "autopilot stopped" in out and "sitl stopped" in out, out
    # nothing left behind: the ports are free again
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{pair.gcs_port}", source_system=255)
    assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0) is None
    conn.close()


def free_run(tmp_path, config):
    out = tmp_path / "free.npz"
    cmd = CLI + [
        "sitl",
        str(CONFIGS / config),
        "--instance",
        str(next(_instances)),
        "--no-lockstep",
        "--autostart",
        "mission",
        "--duration",
        "3",
        "--record",
        str(out),
        *log_dir_args(),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return np.load(out), proc.stderr


def test_free_running_mode_flies_the_baseline(tmp_path):
    rec, _ = free_run(tmp_path, "paper_case1_baseline.toml")
    # paced on the wall clock, commands applied whenever they arrive (a step
    # late or more): the PID still brings the 4.5 rad error down
    assert rec["u"].shape[0] == 3000
    assert np.abs(rec["x"][-1, :3]).max() < 1.0 < np.abs(rec["x"][0, :3]).max()


def test_a_diverging_simulation_is_held_and_reported(capsys):
    """In-process (the free-running divergence of the paper's gains depends on
    wall-clock timing, so it is no test): the SITL keeps its last finite state
    and says when the physics left any sane range."""
    from ppc_mav.config import load_scenario
    from sitl.server import Sitl

    scenario = load_scenario(CONFIGS / "paper_case1_inverse_law.toml")
    port = 4560 + 10 * next(_instances)
    sim = Sitl(scenario, scenario.sitl, port, port + 1, 1)
    try:
        sim.armed = True
        for _ in range(2000):
            sim.advance(np.array([1e12, 0.0, 0.0]))  # an absurd torque
        assert sim.diverged_at is not None
        assert np.all(np.isfinite(sim.air.state())) and np.abs(sim.air.state()).max() < 1e6
        assert "the physics diverged at t =" in capsys.readouterr().err
        sim.state_datagram()  # still encodable: no float32 overflow
    finally:
        sim.close()


def unanswered_sitl(*extra: str, waits: int = 1) -> tuple[int, str]:
    """What ``ppc-mav sim`` prints with no autopilot at all, until ``waits``
    lines say it waits for one (the SITL's start, imports and kernel, takes
    longer on a loaded machine) and a moment after; then SIGTERM."""
    instance = next(_instances)
    sim = subprocess.Popen(
        CLI + ["sim", str(CONFIGS / "paper_case1_inverse_law.toml"), "--instance", str(instance), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(sim.stdout), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and sum("waiting for the autopilot" in ln for ln in lines) < waits:
            time.sleep(0.1)
        time.sleep(1.0)
    finally:
        sim.send_signal(signal.SIGTERM)
        sim.wait(timeout=10)
        reader.join(timeout=10)
    return instance, "".join(lines)


def test_sitl_waits_for_an_autopilot_that_never_answered_and_holds_its_state():
    _, out = unanswered_sitl()
    # before the first answer the autopilot is starting (a first run compiles), not lost
    assert "waiting for the autopilot's first answer" in out and "autopilot quiet" not in out, out
    assert "sitl stopped at t = 0.000 s after 0 steps" in out, out


def test_a_swarm_sitl_waits_for_each_autopilot_as_a_lone_one_does():
    """The swarm SITL repairs and reports an unanswered vehicle as the
    one-vehicle SITL does: the state resent, one line per vehicle saying it
    waits for its autopilot's first answer (a start-up, not a lost link)."""
    instance, out = unanswered_sitl("--count", "2", waits=2)
    for sysid in (instance + 1, instance + 2):  # the instances' system ids
        assert f"sitl {sysid}: waiting for the autopilot's first answer before the first step" in out, out
        resent = re.search(rf"sitl {sysid}: stopped at t = 0\.000 s after 0 steps \((\d+) repeated states", out)
        assert resent and int(resent.group(1)) > 0, out
    assert "autopilot quiet" not in out, out
