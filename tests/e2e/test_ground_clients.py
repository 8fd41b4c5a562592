"""Real ground clients against the real pair: MAVProxy (headless, driven on
its stdin as a person would type) and MAVSDK (its own asyncio API)."""

from __future__ import annotations

import asyncio
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .pair import Pair

pytestmark = pytest.mark.timeout(180)


def mavproxy_session(pair: Pair, commands: list[str], workdir: Path, settle_s: float = 4.0, gap_s: float = 1.5) -> str:
    exe = Path(sys.executable).with_name("mavproxy.py")
    cmd = [
        sys.executable,
        str(exe),
        f"--master=udpin:127.0.0.1:{pair.gcs_port}",
        "--nowait",
        "--default-modules=param,arm,mode,cmdlong",
        f"--target-system={pair.sysid}",
        f"--state-basedir={workdir}",
    ]
    mp = subprocess.Popen(
        cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=workdir
    )
    try:
        time.sleep(settle_s)
        for c in commands:
            mp.stdin.write(c + "\n")
            mp.stdin.flush()
            time.sleep(gap_s)
        mp.stdin.write("quit\n")
        mp.stdin.flush()
        out, _ = mp.communicate(timeout=15)
    finally:
        if mp.poll() is None:
            mp.kill()
            mp.communicate()
    return out


def test_mavproxy_sees_vehicle_lists_sets_params_arms_and_disarms(tmp_path):
    with Pair() as pair:
        # the vehicle is up (its kernel loaded, 3-5 s on a busy machine) before MAVProxy's fixed settle starts
        pair.connect(port=pair.api_port).close()
        out = mavproxy_session(
            pair,
            [
                "param show PPC_K1_R",
                "param set PPC_K1_R 57",
                "param show PPC_K1_R",
                "arm throttle",
                "long DO_SET_MODE 1 4 3",  # AUTO.LOITER; see docs/sitl.md on MAVProxy's 'mode NAME'
                "disarm",
            ],
            tmp_path,
        )
    assert f"Detected vehicle {pair.sysid}:1" in out, out
    assert "Mode STABILIZED" in out, out
    assert "Received" in out and "parameters" in out, out
    assert "PPC_K1_R         60.0" in out and "PPC_K1_R         57.0" in out, out
    assert "COMPONENT_ARM_DISARM: ACCEPTED" in out and "ARMED" in out and "DISARMED" in out, out
    assert "Mode LOITER" in out or "LOITER>" in out, out
    assert (tmp_path / "mav.tlog").stat().st_size > 0  # MAVProxy's own log of the session


def test_mavsdk_connects_reads_sets_arms_and_flies_offboard_attitude():
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    async def session(pair):
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://0.0.0.0:{pair.api_port}")
            system = await mavsdk.first_autopilot(timeout_s=20.0)
            assert system is not None
            tel, act, off, par = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system), ParamAsync(system)
            await tel.set_rate_attitude_euler(50.0)
            e = None
            for _ in range(50):
                e = await tel.attitude_euler()
                if math.isfinite(e.roll_deg):
                    break
                await asyncio.sleep(0.1)
            assert math.isfinite(e.roll_deg)
            await par.set_param_float("PPC_K1_R", 58.0)
            assert abs(await par.get_param_float("PPC_K1_R") - 58.0) < 1e-4
            assert await par.get_param_int("PPC_OBS_A") == 9
            await act.arm()
            for _ in range(40):  # MAVSDK streams only after start(); OFFBOARD wants 1 s of stream first
                await off.set_attitude(Attitude(10.0, -5.0, 20.0, 0.5))
                await asyncio.sleep(0.05)
            await off.start()
            assert await tel.flight_mode() == FlightMode.OFFBOARD
            await asyncio.sleep(4.0)
            e = await tel.attitude_euler()
            await off.stop()
            await act.disarm()
            return e

    with Pair() as pair:
        e = asyncio.run(asyncio.wait_for(session(pair), 120))
    # the commanded attitude is reached; after 4 s the funnel is below 1 deg wide
    # for these gains, so within a degree is inside the prescribed bounds
    assert abs(e.roll_deg - 10.0) < 1.0 and abs(e.pitch_deg + 5.0) < 1.0 and abs(e.yaw_deg - 20.0) < 1.0
