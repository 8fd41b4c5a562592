"""Onboard logs downloaded over real UDP from a separate process serving the log
protocol (tests/e2e/log_server.py), with `ppc-mav gcs logs` and with MAVSDK's
LogFiles plugin; the downloaded file must be byte-identical to the one on disk.

The stand-in runs the same LogServer the vehicle does, over a folder of logs
made for the test (two in one wall second, one being written, none); the
vehicle's own log of a real flight is downloaded in test_onboard_log_flight.py.
"""

from __future__ import annotations

import asyncio
import datetime
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from ppc_mav.autopilot import logger as lg

from .pair import ROOT, _instances


def _write_log(root: Path, steps: int) -> Path:
    """A real onboard log: the logger fed ``steps`` control steps of a made-up motion."""
    log = lg.OnboardLogger(
        lg.LoggerConfig(root=root), 2, 3, {"PPC_K1_R": 20.0, "SDLOG_MODE": 0}, wall_utc=lambda: 1_767_000_000.0
    )
    log.arming(0.0, True)
    for k in range(steps):
        t = k * 1e-3
        y = np.array([0.1 * np.sin(t), 0.05 * np.cos(t), 0.2 * t])
        log.control_step(
            lg.ControlRecord(
                t=t,
                x=np.stack([y, np.zeros(3)]),
                yd=y * 0.9,
                u=y * 3.0,
                body_rates=np.zeros(3),
                outputs=np.full(4, 0.5),
            )
        )
    log.arming(steps * 1e-3, False)
    log.shutdown()
    return log.files[0]


class Server:
    def __init__(self, root: Path, *extra: str):
        self.instance = next(_instances)
        self.port = 14550 + self.instance
        self.sysid = 1 + self.instance
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tests.e2e.log_server", str(root), str(self.port), str(self.sysid), *extra],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.proc.stdout.readline().strip() == "serving"

    def stop(self):
        self.proc.kill()
        self.proc.wait()


def _gcs(server: Server, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "ppc_mav.cli",
            "gcs",
            "--url",
            f"udpin:127.0.0.1:{server.port}",
            "--timeout",
            "10",
            "logs",
            *args,
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


@pytest.mark.parametrize("drop", [0, 20], ids=["clean link", "every 20th LOG_DATA lost"])
def test_gcs_logs_list_and_download_are_byte_identical(tmp_path, drop):
    first = _write_log(tmp_path / "log", 300)
    path = _write_log(tmp_path / "log", 2500)  # same wall second: PX4's name with _1
    server = Server(tmp_path / "log", *(["--drop-every", str(drop)] if drop else []))
    try:
        listed = _gcs(server, "list")
        assert listed.returncode == 0, listed.stderr
        lines = listed.stdout.splitlines()
        assert len(lines) == 2 and "2 logs" in listed.stderr
        assert lines[1].split()[0] == "1" and lines[1].split()[2] == str(path.stat().st_size)
        out = tmp_path / "down.ulg"
        t0 = time.monotonic()
        done = _gcs(server, "download", "latest", "--out", str(out))
        took = time.monotonic() - t0
        assert done.returncode == 0, done.stderr
    finally:
        server.stop()
    assert out.read_bytes() == path.read_bytes()
    assert not out.with_name("down.ulg.part").exists()
    assert len(ULog(str(out)).get_dataset("ppc_internals").data["timestamp"]) == 2500
    assert first.name == "09_20_00.ulg" and path.name == "09_20_00_1.ulg"
    print(f"{path.stat().st_size} bytes in {took:.2f} s ({done.stdout.strip()})")


def test_gcs_logs_erase_keeps_the_log_being_written(tmp_path):
    done = _write_log(tmp_path / "log", 50)
    open_one = _write_log(tmp_path / "log", 60)
    server = Server(tmp_path / "log", "--writing", str(open_one))
    try:
        erased = _gcs(server, "erase")
        listed = _gcs(server, "list")
    finally:
        server.stop()
    assert erased.returncode == 0, erased.stderr
    assert erased.stdout.strip() == "erased 1 of 2 logs; kept 1 (the log being written)"
    assert not done.exists() and open_one.exists()
    assert len(listed.stdout.splitlines()) == 1


def test_gcs_logs_says_when_there_is_nothing(tmp_path):
    server = Server(tmp_path / "empty")
    try:
        listed = _gcs(server, "list")
        down = _gcs(server, "download", "0")
    finally:
        server.stop()
    assert listed.returncode == 0 and listed.stdout == "" and "0 logs" in listed.stderr
    assert down.returncode == 1 and down.stderr.strip() == "ppc-mav gcs: logs download: the vehicle has no logs"


def test_mavsdk_log_files_downloads_the_same_bytes(tmp_path):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync, LogFilesResult

    path = _write_log(tmp_path / "log", 1500)
    out = tmp_path / "mavsdk.ulg"

    async def session(port):
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await mavsdk.first_autopilot(timeout_s=20.0)
            assert system is not None
            logs = LogFilesAsync(system)
            entries = await logs.get_entries()
            assert [e.size_bytes for e in entries] == [path.stat().st_size]
            last = None
            async for result, _progress in logs.download_log_file(entries[0], str(out)):
                last = result
            return entries, last

    server = Server(tmp_path / "log")
    try:
        entries, last = asyncio.run(asyncio.wait_for(session(server.port), 90))
    finally:
        server.stop()
    assert last == LogFilesResult.SUCCESS
    mtime = datetime.datetime.fromtimestamp(int(path.stat().st_mtime), tz=datetime.UTC)
    assert entries[0].date == mtime.strftime("%Y-%m-%dT%H:%M:%SZ")  # time_utc: the file's mtime, as PX4
    assert out.read_bytes() == path.read_bytes()
