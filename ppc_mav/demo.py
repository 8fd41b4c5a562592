"""``ppc-mav demo``: the whole loop a user runs, in one command.

For each scenario: start the recorder on the vehicle's ground link
(``ppc-mav log``), launch the SITL pair (``ppc-mav sitl``) armed into
AUTO.MISSION so the autopilot flies the scenario's reference, let it run its
duration, stop the recorder, and analyse the log alone (``ppc-mav analyze``)
into metrics.json and figures. The two scenarios: the paper's Case 1
trajectory on the paper's rig, and a step with a wind gust on the 6-DOF
quadrotor.

Each flight is then held to what it claims: the log must show the vehicle
armed in AUTO.MISSION from the start to the end of the run, with no
failsafe, no fallback to the baseline and no critical error
(:mod:`ppc_mav.analysis.events`); otherwise the demo ends with one line
saying what flew instead and exit code 1. Ctrl-C or SIGTERM to this process
alone stops the pair and the recorder it started.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


MODE = "AUTO.MISSION"  #: the mode every demo flight claims to fly from start to end (--autostart mission)


class FlightFailed(RuntimeError):
    """A flight did not fly what it claims; the message is the one line to print."""


@dataclass(frozen=True)
class DemoFlight:
    name: str
    config: str
    what: str


FLIGHTS = (
    DemoFlight("paper_case1", "configs/paper_case1.toml", "the paper's Case 1 reference on the paper's attitude rig"),
    DemoFlight(
        "quad_step_gust",
        "configs/quad_step_gust.toml",
        "a 10 deg roll / 20 deg yaw step with a torque gust on the 6-DOF quadrotor",
    ),
)


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "ppc_mav.cli", *args]


class _LogClock:
    """The simulation time the flight has reached, read from the growing tlog
    (the recorder flushes it every second): the autopilot's last ATTITUDE
    ``time_boot_ms``. A progress bar on it stands still while the pair
    starts (and compiles) and ends when the flight does."""

    def __init__(self, path: Path):
        from pymavlink import mavutil

        self.path, self.offset, self.t = path, 0, 0.0
        self.mav = mavutil.mavlink.MAVLink(None)
        self.attitude = mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE

    def read(self) -> float:
        from .gcs.tlog import frame_ids, scan

        try:
            with open(self.path, "rb") as f:
                f.seek(self.offset)
                data = f.read()
        except OSError:
            return self.t
        records, used = scan(data)
        self.offset += used
        for _, frame in records:
            _, comp, msgid = frame_ids(frame)
            if comp == 1 and msgid == self.attitude:
                try:
                    self.t = max(self.t, self.mav.decode(bytearray(frame)).time_boot_ms * 1e-3)
                except Exception:  # noqa: BLE001  (a frame the recorder logged but nobody can decode)
                    continue
        return self.t


def _read_pair(pair: subprocess.Popen, lines: list[str]) -> None:
    """Keep the pair's output for an error message; pass its first-run compile lines on at once."""
    for line in pair.stdout:
        lines.append(line)
        if "compil" in line:
            print(line.rstrip(), file=sys.stderr, flush=True)


def fly_and_analyse(
    flight: DemoFlight, out: Path, instance: int, speed: float, seconds: float | None, quiet: bool = False
) -> dict:
    from tqdm import tqdm

    from .analysis.events import REFERENCE_NOTE, check_flew, read_events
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
    onboard = out / "log"  # the vehicle's own ULog (PX4's logger), beside the ground's tlog
    if onboard.exists():
        shutil.rmtree(onboard)
    recorder = subprocess.Popen(
        _cli("log", "--out", str(log_path), "--instance", str(instance)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    pair = None
    try:
        time.sleep(0.8)  # listening before the vehicle's first datagram
        if recorder.poll() is not None:
            raise FlightFailed(f"the recorder did not start: {recorder.stderr.read().strip()}")
        pair = subprocess.Popen(
            _cli(
                "sitl",
                str(config),
                "--instance",
                str(instance),
                "--speed",
                str(speed),
                "--autostart",
                "mission",
                "--duration",
                str(duration),
                "--log-dir",
                str(onboard),
            ),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        lines: list[str] = []
        reader = threading.Thread(target=_read_pair, args=(pair, lines), daemon=True)
        reader.start()
        clock = _LogClock(log_path)
        with tqdm(
            total=round(duration, 1),
            unit="sim s",
            desc=flight.name,
            disable=quiet,
            file=sys.stderr,
            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}]",
        ) as bar:
            while pair.poll() is None:
                time.sleep(0.2)
                bar.update(round(min(clock.read(), duration), 1) - bar.n)  # the flight's own clock, from its log
            bar.update(bar.total - bar.n)
        reader.join(timeout=5)
        pair_out = "".join(lines)
        time.sleep(0.3)  # the last datagrams in flight
    finally:
        # also on Ctrl-C / SIGTERM to this process alone: the pair stops its own children on SIGTERM
        for p in (pair, recorder):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT if p is recorder else signal.SIGTERM)
        for p in (pair, recorder):
            if p is None:
                continue
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    if pair.returncode != 0:
        last = [ln for ln in pair_out.splitlines() if ln.strip()][-1:] or ["(no output)"]
        raise FlightFailed(f"the SITL pair exited with {pair.returncode}: {last[0]}")
    events = read_events(log_path)
    ts, info = read_log(log_path)
    window = info.first_armed_s + min(scenario.run.transient_s, 0.5 * (info.last_s - info.first_armed_s))
    metrics = compute_metrics(ts, transient_s=window)
    metrics.update(
        {
            "scenario": flight.name,
            "config": flight.config,
            "log": str(log_path),
            "onboard_logs": [str(p) for p in sorted(onboard.glob("*/*.ulg"))],
            "messages": info.messages,
            "torn_tail": info.torn_tail,
            "events": events.as_dict(),
        }
    )
    save_timeseries(out / "timeseries.npz", ts)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    figures = write_figures(
        ts, out, title=flight.name, input_unit=getattr(scenario.make_model(), "input_units", "-"), steady_from_s=window
    )
    print(f"\n{flight.name}: {flight.what}")
    for line in events.lines():
        print(line)
    print(REFERENCE_NOTE)
    print(summary_table(metrics))
    problem = check_flew(events, MODE)
    return {
        "name": flight.name,
        "out": str(out),
        "figures": [str(f) for f in figures],
        "metrics": metrics,
        "problem": problem,
    }


def run_demo(
    out: Path,
    instance: int = 0,
    speed: float = 0.0,
    seconds: float | None = None,
    only: str | None = None,
    quiet: bool = False,
) -> int:
    from .config import load_scenario
    from .ports import clash, pair_ports

    flights = [f for f in FLIGHTS if not only or f.name == only]
    ap = load_scenario(ROOT / flights[0].config).autopilot
    # the pair's ports and the recorder's (the ground-station port the vehicle sends to)
    taken = clash(
        lambda i: (
            pair_ports(ap.for_instance(i))
            + [(ap.for_instance(i).gcs_remote_port, "the recorder's ground-station port")]
        ),
        instance,
    )
    if taken:
        print(f"ppc-mav demo: {taken}", file=sys.stderr)
        return 1

    def stop(signum, frame):
        raise KeyboardInterrupt  # unwinds through fly_and_analyse, which stops its children

    # both installed here, also SIGINT: a demo started in the background inherits SIGINT
    # ignored, and Python then never raises KeyboardInterrupt for it
    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    results = []
    try:
        for flight in flights:
            try:
                results.append(fly_and_analyse(flight, out / flight.name, instance, speed, seconds, quiet))
            except FlightFailed as exc:
                print(f"ppc-mav demo: {flight.name}: {exc}", file=sys.stderr)
                return 1
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    print("\nwritten:")
    for r in results:
        m = r["metrics"]
        verdict = "held" if m["funnel_held"] else f"left at t = {m['first_violation_s']:.3f} s"
        onboard = [str(Path(p).relative_to(r["out"])) for p in m["onboard_logs"]]
        print(
            f"  {r['out']}/  flight.tlog, {', '.join(onboard) + ', ' if onboard else ''}metrics.json, "
            f"timeseries.npz, {len(r['figures'])} figures (prescribed bounds {verdict})"
        )
    failed = [r for r in results if r["problem"]]
    for r in failed:
        print(f"ppc-mav demo: {r['name']} did not fly what it claims: {r['problem']}", file=sys.stderr)
    return 1 if failed else 0
