"""The real autopilot's onboard ULog: a lockstep flight's log read by pyulog and analysed
against the offline loop, downloaded over MAVLink with `ppc-mav gcs logs` and MAVSDK
while the pair flies on, and left readable by a kill -9 at seeded random moments."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pyulog import ULog

from ppc_mav.analysis.metrics import compute_metrics
from ppc_mav.config import load_scenario
from ppc_mav.sim.closed_loop import simulate

from .pair import CONFIGS, ROOT, Pair, _instances, drain, wait_for

pytestmark = pytest.mark.timeout(240)
CLI = [sys.executable, "-m", "ppc_mav.cli"]
CONFIG = "paper_case1_inverse_law.toml"  # the config of the pair-versus-offline test (test_lockstep.py)
SECONDS = 3.0
TRANSIENT = 1.5


def _only_log(root: Path) -> Path:
    files = sorted(root.glob("*/*.ulg"))
    assert len(files) == 1, files
    return files[0]


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A lockstep flight of SECONDS as fast as the pair goes, armed at the first state (AUTO.MISSION)."""
    out = tmp_path_factory.mktemp("onboard")
    run = subprocess.run(
        CLI
        + [
            "sitl",
            str(CONFIGS / CONFIG),
            "--instance",
            str(next(_instances)),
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
    assert run.returncode == 0, run.stdout + run.stderr
    return _only_log(out / "log"), out


def test_pyulog_and_its_tools_read_the_flight(flight):
    path, out = flight
    ulog = ULog(str(path))
    assert not ulog.file_corruption and ulog.dropouts == []
    steps = int(round(SECONDS * 1000)) + 1  # 1 kHz, both ends included
    internals = ulog.get_dataset("ppc_internals").data
    assert len(internals["timestamp"]) == steps and set(internals["active"]) == {1}
    assert np.all(np.diff(internals["timestamp"]) == 1000)
    for topic in ("vehicle_attitude", "vehicle_angular_velocity", "vehicle_attitude_setpoint", "actuator_outputs"):
        assert len(ulog.get_dataset(topic).data["timestamp"]) == steps, topic
    status = ulog.get_dataset("vehicle_status").data
    assert list(status["nav_state"]) == [15, 3]  # STABILIZED at arming, then AUTO.MISSION (PX4 numbering)
    assert set(status["arming_state"]) == {2}  # armed throughout: the process ended the flight, not a disarm
    assert ulog.initial_parameters["SDLOG_MODE"] == 0 and "PPC_K1_R" in ulog.initial_parameters
    assert [m.message for m in ulog.logged_messages] == ["Mode STABILIZED -> AUTO.MISSION"]
    assert ulog.msg_info_dict["scenario"] == "paper_case1_inverse_law"
    bindir = Path(sys.executable).parent
    for tool, args in (("ulog_info", []), ("ulog_params", []), ("ulog2csv", ["-o", str(out / "csv")])):
        done = subprocess.run([str(bindir / tool), *args, str(path)], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, (tool, done.stderr)
    assert (
        "PPC_K1_R"
        in subprocess.run([str(bindir / "ulog_params"), str(path)], capture_output=True, text=True, timeout=60).stdout
    )
    assert (out / "csv" / f"{path.stem}_ppc_internals_0.csv").is_file()


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def test_analyze_of_the_real_autopilots_log_against_the_offline_loop(flight):
    """Against the offline loop flown through the pair's wire (``simulate(wire=True)``: the
    state as ATTITUDE's float32 fields and SYSTEM_TIME's microseconds, the command as
    HIL_ACTUATOR_CONTROLS' float32), the log gives the same verdict and the same min margin,
    peak input and RMS error to 1e-6 relative. Against the float64 loop the verdict, margin
    and peak input agree as well, but the RMS error does not: this law's steady-state error
    (1e-8 to 1e-5 rad) is at the float32 resolution of the angles the autopilot is sent;
    that comparison is printed, and held to the angles' float32 resolution."""
    path, out = flight
    done = subprocess.run(
        CLI + ["analyze", str(path), "--out", str(out / "an"), "--transient", str(TRANSIENT), "--no-figures"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    got = json.loads((out / "an" / "metrics.json").read_text())
    s = load_scenario(CONFIGS / CONFIG)
    s = dataclasses.replace(
        s, run=dataclasses.replace(s.run, duration_s=SECONDS, record_every=1, transient_s=TRANSIENT)
    )
    report = {}
    for wire in (True, False):
        offline = simulate(s, engine="numpy", wire=wire)
        want = compute_metrics(offline.timeseries, transient_s=TRANSIENT)
        assert got["funnel_held"] is want["funnel_held"] is True
        assert got["steps"] == want["steps"] and got["samples"] == want["steps"] + 1
        rel = {"min_margin": _rel(got["min_funnel_margin"], want["min_funnel_margin"])}
        y = offline.timeseries.y
        for k, axis in enumerate(("roll", "pitch", "yaw")):
            rel[f"max_u {axis}"] = _rel(got["max_abs_u"][axis], want["max_abs_u"][axis])
            a, b = got["rms_error_rad"][axis], want["rms_error_rad"][axis]
            rel[f"rms {axis}"] = _rel(a, b)
            if not wire:  # one float32 step at the largest angle flown: the measurement's rounding
                resolution = float(np.spacing(np.float32(np.abs(y[:, k]).max())))
                assert abs(a - b) <= resolution, (axis, a, b, resolution)
        report["through the wire" if wire else "float64"] = rel
        limited = rel if wire else {k: v for k, v in rel.items() if not k.startswith("rms")}
        assert max(limited.values()) <= 1e-6, (wire, rel)
    print("relative differences, the real autopilot's ULog vs the offline loop:", report)


# ---------------------------------------------------------------------- download
def _gcs_download(port: int, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        CLI
        + ["gcs", "--url", f"udpin:127.0.0.1:{port}", "--timeout", "10", "logs", "download", "latest"]
        + ["--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=90,
    )


def _mavsdk_download(port: int, out: Path):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync

    async def session():
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await mavsdk.first_autopilot(timeout_s=20.0)
            assert system is not None
            logs = LogFilesAsync(system)
            entries = await logs.get_entries()
            last = None
            async for result, _progress in logs.download_log_file(entries[-1], str(out)):
                last = result
            return entries, last

    return asyncio.run(asyncio.wait_for(session(), 90))


def test_the_flights_log_downloads_byte_identical_with_gcs_and_mavsdk(tmp_path):
    """Fly two seconds in real time, change a parameter, disarm (the file closes), then download
    it over each link while the pair keeps stepping."""
    from mavsdk.asyncio.plugins.log_files import LogFilesResult

    root = tmp_path / "log"
    with Pair(CONFIG, autostart="mission", extra=["--log-dir", str(root)]) as pair:
        m = pair.connect()
        end = time.monotonic() + 2.0
        while time.monotonic() < end:  # fly, reading the link: a full socket buffer would drop the replies
            time.sleep(0.05)
            drain(m)
        m.mav.param_set_send(
            m.target_system, m.target_component, b"REF_FILT_W", 12.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32
        )
        assert wait_for(m, "PARAM_VALUE", 5.0, lambda v: v.param_id == "REF_FILT_W" and v.param_value == 12.0)
        m.mav.command_long_send(m.target_system, m.target_component, 400, 0, 0, 0, 0, 0, 0, 0, 0)
        assert wait_for(m, "COMMAND_ACK", 5.0, lambda a: a.command == 400 and a.result == 0)
        m.close()
        time.sleep(0.5)  # the writer thread closes the file
        path = _only_log(root)
        t0 = time.monotonic()
        gcs = _gcs_download(pair.gcs_port, tmp_path / "gcs.ulg")
        gcs_s = time.monotonic() - t0
        assert gcs.returncode == 0, gcs.stderr + pair.output()
        t0 = time.monotonic()
        entries, result = _mavsdk_download(pair.api_port, tmp_path / "mavsdk.ulg")
        mavsdk_s = time.monotonic() - t0
        alive = pair.proc.poll() is None
    assert alive
    data = path.read_bytes()
    assert (tmp_path / "gcs.ulg").read_bytes() == data
    assert result == LogFilesResult.SUCCESS and entries[-1].size_bytes == len(data)
    assert (tmp_path / "mavsdk.ulg").read_bytes() == data
    ulog = ULog(str(path))
    assert [name for _t, name, _v in ulog.changed_parameters] == ["REF_FILT_W"]
    assert list(ulog.get_dataset("vehicle_status").data["arming_state"])[-1] == 1  # the disarming closed it
    print(f"{len(data)} bytes: gcs logs download {gcs_s:.2f} s, MAVSDK {mavsdk_s:.2f} s (both with startup)")


# ---------------------------------------------------------------------- kill -9
def _start(role: str, instance: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        CLI + [role, str(CONFIGS / CONFIG), "--instance", str(instance), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_kill_9_of_the_autopilot_leaves_a_readable_log(tmp_path, seed):
    """The autopilot and the SITL as two processes in real-time lockstep; SIGKILL the
    autopilot at a seeded random moment. In lockstep the SITL steps only when answered, so
    the time it stopped at is the last step the autopilot flew: the log may lack at most the
    last buffered second of it."""
    instance = next(_instances)
    root = tmp_path / "log"
    ap = _start("autopilot", instance, "--autostart", "mission", "--log-dir", str(root))
    sim = None
    try:
        assert "autopilot sysid" in ap.stdout.readline()  # built and bound: the SITL may start
        sim = _start("sim", instance, "--speed", "1")
        head = sim.stdout.readline()
        while head.startswith("sitl:") and "lockstep" not in head:  # the physics compiling or loading
            head = sim.stdout.readline()
        assert "lockstep" in head, head  # stepping from now on
        time.sleep(random.Random(seed).uniform(0.5, 2.5))
        os.kill(ap.pid, signal.SIGKILL)
        ap.wait(timeout=10)
        sim.send_signal(signal.SIGTERM)
        sim_out = head + sim.communicate(timeout=20)[0]
    finally:
        for p in (ap, sim):
            if p is not None and p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    stopped = [line for line in sim_out.splitlines() if line.startswith("sitl stopped at t = ")]
    assert stopped, sim_out
    t_sim = float(stopped[0].split("t = ")[1].split()[0])
    path = _only_log(root)
    ulog = ULog(str(path))
    assert not ulog.file_corruption
    ts = ulog.get_dataset("ppc_internals").data["t_s"]
    assert np.all(np.diff(ts) > 0) and ts[0] == 0.0
    lost = t_sim - ts[-1]
    assert -0.002 <= lost <= 1.0, (t_sim, ts[-1])
    print(f"seed {seed}: killed at sim t = {t_sim:.3f} s, log ends at {ts[-1]:.3f} s: lost {lost:.3f} s")
