"""``ppc-mav demo``: the whole loop a user runs, in one command.

For each scenario: start the recorder on the vehicle's ground link
(``ppc-mav log``), launch the SITL pair (``ppc-mav sitl``) armed into
AUTO.MISSION so the autopilot flies the scenario's reference, let it run its
duration, stop the recorder, and analyse the log alone (``ppc-mav analyze``)
into metrics.json and figures. The two scenarios: the paper's Case 1
trajectory on the paper's rig, and a step with a wind gust on the 6-DOF
quadrotor.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class DemoFlight:
    name: str
    config: str
    what: str


FLIGHTS = (
    DemoFlight("paper_case1", "configs/paper_case1.toml", "the paper's Case 1 reference on the paper's attitude rig"),
    DemoFlight("quad_step_gust", "configs/quad_step_gust.toml", "a 10 deg roll / 20 deg yaw step with a torque gust on the 6-DOF quadrotor"),
)


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "ppc_mav.cli", *args]


def fly_and_analyse(flight: DemoFlight, out: Path, instance: int, speed: float, seconds: float | None,
                    quiet: bool = False) -> dict:
    from tqdm import tqdm

    from .analysis.figures import write_figures
    from .analysis.from_log import read_log
    from .analysis.metrics import compute_metrics, summary_table
    from .analysis.timeseries import save_timeseries
    from .config import load_scenario

    config = ROOT / flight.config if not Path(flight.config).is_absolute() else Path(flight.config)
    scenario = load_scenario(config)
    duration = seconds if seconds is not None else scenario.run.duration_s
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "flight.tlog"
    if log_path.exists():
        log_path.unlink()
    recorder = subprocess.Popen(_cli("log", "--out", str(log_path), "--instance", str(instance)),
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    time.sleep(0.8)  # listening before the vehicle's first datagram
    if recorder.poll() is not None:
        raise RuntimeError(f"the recorder did not start: {recorder.stderr.read()}")
    pair = subprocess.Popen(_cli("sitl", str(config), "--instance", str(instance), "--speed", str(speed),
                                 "--autostart", "mission", "--duration", str(duration)),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    expected = duration / speed if speed > 0 else duration / 3.0
    total = max(1, int(round(duration)))
    with tqdm(total=total, unit="sim s", desc=flight.name, disable=quiet, file=sys.stderr) as bar:
        t0 = time.monotonic()
        while pair.poll() is None:
            time.sleep(0.2)
            done = int(min(total - 1, (time.monotonic() - t0) / expected * total))
            bar.update(max(0, done - bar.n))  # an estimate from the pace until the pair reports
        bar.update(total - bar.n)
    pair_out = pair.stdout.read()
    time.sleep(0.3)  # the last datagrams in flight
    recorder.send_signal(signal.SIGINT)
    try:
        recorder.wait(timeout=10)
    except subprocess.TimeoutExpired:
        recorder.kill()
        recorder.wait()
    if pair.returncode != 0:
        raise RuntimeError(f"the SITL pair for {flight.name} exited with {pair.returncode}:\n{pair_out}")
    ts, info = read_log(log_path)
    window = info.first_armed_s + min(scenario.run.transient_s, 0.5 * (info.last_s - info.first_armed_s))
    metrics = compute_metrics(ts, transient_s=window)
    metrics.update({"scenario": flight.name, "config": flight.config, "log": str(log_path),
                    "messages": info.messages, "torn_tail": info.torn_tail})
    save_timeseries(out / "timeseries.npz", ts)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    figures = write_figures(ts, out, title=flight.name, input_unit=getattr(scenario.make_model(), "input_units", "-"),
                            steady_from_s=window)
    print(f"\n{flight.name}: {flight.what}")
    print(summary_table(metrics))
    return {"name": flight.name, "out": str(out), "figures": [str(f) for f in figures], "metrics": metrics}


def run_demo(out: Path, instance: int = 0, speed: float = 0.0, seconds: float | None = None,
             only: str | None = None, quiet: bool = False) -> int:
    results = []
    for flight in FLIGHTS:
        if only and flight.name != only:
            continue
        results.append(fly_and_analyse(flight, out / flight.name, instance, speed, seconds, quiet))
    print("\nwritten:")
    for r in results:
        m = r["metrics"]
        verdict = "held" if m["funnel_held"] else f"left at t = {m['first_violation_s']:.3f} s"
        print(f"  {r['out']}/  flight.tlog, metrics.json, {len(r['figures'])} figures (prescribed bounds {verdict})")
    return 0
