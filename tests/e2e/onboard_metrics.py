"""What a flight's onboard ULogs say about the paper's law: the share of control steps it flew and
``ppc-mav analyze``'s metrics of each log (one log per arming, SDLOG_MODE 0)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from pyulog import ULog

CLI = [sys.executable, "-m", "ppc_mav.cli"]


def ppc_logs(log_root: Path, out: Path, count: int | None = None) -> list[dict]:
    """Each onboard ULog under ``log_root``, oldest first (``count``: how many the flight must have
    written): its control steps, the share the PPC law flew (ppc_internals.active) and the metrics
    ``ppc-mav analyze`` computes from it."""
    logs = sorted(log_root.glob("*/*.ulg"))
    assert logs and (count is None or len(logs) == count), logs
    found = []
    for k, path in enumerate(logs):
        active = ULog(str(path), ["ppc_internals"]).get_dataset("ppc_internals").data["active"]
        done = subprocess.run(
            CLI + ["analyze", str(path), "--out", str(out / str(k)), "--no-figures"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 0, done.stdout + done.stderr
        metrics = json.loads((out / str(k) / "metrics.json").read_text())
        found.append({"log": path.name, "steps": len(active), "ppc_share": float((active == 1).mean()), **metrics})
    return found


def ppc_log(log_root: Path, out: Path) -> dict:
    """The one onboard ULog of a flight armed once."""
    return ppc_logs(log_root, out, count=1)[0]


def print_ppc(name: str, log: dict):
    rms = ", ".join(f"{a} {v:.4f}" for a, v in log["rms_error_rad"].items())
    print(
        f"{name}: PPC law flew {log['ppc_share']:.1%} of {log['steps']} control steps; funnel held "
        f"{log['funnel_held']}, min margin {log['min_funnel_margin']:.3f}, tracking RMS (rad) {rms}"
    )
