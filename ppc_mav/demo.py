"""``ppc-mav demo``: the whole loop a user runs, in one command.

For each scenario: start the recorder on the vehicle's ground link
(``ppc-mav log``), launch the SITL pair (``ppc-mav sitl``), fly it, stop the
recorder, and analyse the log alone (``ppc-mav analyze``) into metrics.json
and figures. Three flights: the paper's Case 1 trajectory on the paper's
rig and a step with a wind gust on the 6-DOF quadrotor, each armed into
AUTO.MISSION at the first state (``--autostart mission``) so the autopilot
flies the scenario's reference for its duration; and a takeoff, a mission
and a landing on the quadrotor, flown from the ground as a PX4 user flies
one (:func:`fly_mission`: wait for a valid position and home, upload the
waypoints with the mission protocol, NAV_TAKEOFF, arm, MISSION_START once
the takeoff holds, NAV_LAND once the last waypoint is reached, until the
vehicle disarms itself).

Each flight is then held to what it claims: the first two must show the
vehicle armed in AUTO.MISSION from the start to the end of the run; the
mission flight must have flown AUTO.TAKEOFF -> AUTO.LOITER -> AUTO.MISSION
-> AUTO.LAND, taken off to MIS_TAKEOFF_ALT, passed each waypoint within its
acceptance radius and landed and disarmed, with the PPC law engaged
throughout (:mod:`ppc_mav.analysis.mission`); and none may have a failsafe,
a fallback to the baseline or a critical error
(:mod:`ppc_mav.analysis.events`). Otherwise the demo ends with one line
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


MODE = "AUTO.MISSION"  #: the mode the reference flights claim to fly from start to end (--autostart mission)
#: the modes the mission flight claims, in order, as PX4 flies takeoff, a mission and a landing
MISSION_MODES = ["AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.MISSION", "AUTO.LAND"]
#: the mission flight's pace at most (x real time): its ground client runs on the wall clock and
#: sends its heartbeat at 1 Hz, which must stay within COM_DL_LOSS_T (5 s) of simulation time
MISSION_MAX_SPEED = 3.0
#: wall seconds the mission flight's client waits for the vehicle at start (the pair may compile its
#: kernels first) and for its valid position (10 s of simulation, but a loaded machine slows the pair)
START_TIMEOUT_S = 300.0
#: each phase of the mission flight must end within this much of the vehicle's simulated time (the
#: longest, the mission or the landing, takes a fraction of it), and the vehicle's clock may not stand still for STALL_S of wall time
PHASE_SIM_S, STALL_S = 60.0, 30.0
#: simulated seconds the mission flight holds after its takeoff before it starts the mission: the
#: takeoff ends within NAV_MC_ALT_RAD of MIS_TAKEOFF_ALT, and the hold then climbs the rest of the way
TAKEOFF_HOLD_S = 2.0


class FlightFailed(RuntimeError):
    """A flight did not fly what it claims; the message is the one line to print."""


@dataclass(frozen=True)
class Waypoint:
    """A waypoint of the mission flight, placed from home: north, east (m), height above home (m)."""

    north_m: float
    east_m: float
    alt_m: float
    radius_m: float  #: its acceptance radius (MISSION_ITEM_INT param2)


@dataclass(frozen=True)
class DemoFlight:
    name: str
    config: str
    what: str
    mission: tuple[Waypoint, ...] = ()  #: flown from the ground after a takeoff when given; else the reference


#: an 8 m square at 4 m, back over home, each corner to be passed within 1 m
SQUARE = tuple(Waypoint(n, e, 4.0, 1.0) for n, e in ((8.0, 0.0), (8.0, 8.0), (0.0, 8.0), (0.0, 0.0)))

FLIGHTS = (
    DemoFlight("paper_case1", "configs/paper_case1.toml", "the paper's Case 1 reference on the paper's attitude rig"),
    DemoFlight(
        "quad_step_gust",
        "configs/quad_step_gust.toml",
        "a 10 deg roll / 20 deg yaw step with a torque gust on the 6-DOF quadrotor",
    ),
    DemoFlight(
        "quad_mission",
        "configs/quad_x_ppc.toml",
        "takeoff to MIS_TAKEOFF_ALT, a mission of four waypoints (an 8 m square at 4 m) and a landing "
        "on the 6-DOF quadrotor",
        SQUARE,
    ),
)


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "ppc_mav.cli", *args]


def mission_speed(speed: float) -> float:
    """The mission flight's pace for the demo's ``--speed`` (0: as fast as possible)."""
    return min(speed, MISSION_MAX_SPEED) if speed > 0 else MISSION_MAX_SPEED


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


class _Running:
    """The recorder on the ground link and the SITL pair, for one flight.

    On the way out (also on Ctrl-C / SIGTERM to this process alone) the pair is
    stopped if it still runs (it stops its own children on SIGTERM), then the
    recorder, after the last datagrams have arrived. A pair that ended with a
    non-zero code by itself is the failure to report, before anything the
    flight's body raised about the vehicle going quiet."""

    def __init__(self, config: Path, log_path: Path, onboard: Path, instance: int, speed: float, extra: list[str]):
        self.args = (config, log_path, onboard, instance, speed, extra)
        self.recorder = self.pair = self.reader = None
        self.lines: list[str] = []

    def __enter__(self) -> _Running:
        config, log_path, onboard, instance, speed, extra = self.args
        self.recorder = subprocess.Popen(
            _cli("log", "--out", str(log_path), "--instance", str(instance)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            time.sleep(0.8)  # listening before the vehicle's first datagram
            if self.recorder.poll() is not None:
                raise FlightFailed(f"the recorder did not start: {self.recorder.stderr.read().strip()}")
            self.pair = subprocess.Popen(
                _cli(
                    "sitl",
                    str(config),
                    "--instance",
                    str(instance),
                    "--speed",
                    str(speed),
                    "--log-dir",
                    str(onboard),
                    *extra,
                ),
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
        except BaseException:
            self._stop()
            raise
        self.reader = threading.Thread(target=_read_pair, args=(self.pair, self.lines), daemon=True)
        self.reader.start()
        return self

    def _stop(self) -> None:
        for p in (self.pair, self.recorder):
            if p is None:
                continue
            if p.poll() is None:
                p.send_signal(signal.SIGINT if p is self.recorder else signal.SIGTERM)
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            if p is self.pair:
                if self.reader is not None:
                    self.reader.join(timeout=5)
                time.sleep(0.3)  # the last datagrams in flight, before the recorder stops

    def __exit__(self, exc_type, exc, tb) -> bool:
        ended_itself = self.pair is not None and self.pair.poll() is not None
        self._stop()
        code = self.pair.returncode if self.pair is not None else 0
        if code != 0 and (exc_type is None or (ended_itself and issubclass(exc_type, Exception))):
            last = [ln for ln in "".join(self.lines).splitlines() if ln.strip()][-1:] or ["(no output)"]
            raise FlightFailed(f"the SITL pair exited with {code}: {last[0]}") from exc
        return False


def _bar(flight: DemoFlight, total: float | None, quiet: bool):
    from tqdm import tqdm

    return tqdm(
        total=None if total is None else round(total, 1),
        unit="sim s",
        desc=flight.name,
        disable=quiet,
        file=sys.stderr,
        bar_format=(
            "{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}]"
            if total is not None
            else "{desc}: {n:.1f} sim s [{elapsed}]{postfix}"
        ),
    )


def _fly_reference(flight: DemoFlight, running: _Running, clock: _LogClock, duration: float, quiet: bool) -> None:
    """The pair armed into AUTO.MISSION at its first state flies its reference until its --duration."""
    with _bar(flight, duration, quiet) as bar:
        while running.pair.poll() is None:
            time.sleep(0.2)
            bar.update(round(min(clock.read(), duration), 1) - bar.n)  # the flight's own clock, from its log
        bar.update(bar.total - bar.n)


def mission_items(waypoints, home_lat_deg: float, home_lon_deg: float) -> list:
    """The waypoints as the mission items a ground station uploads: NAV_WAYPOINT in the
    global frame with altitudes above home, their latitude/longitude from home's."""
    from pymavlink.dialects.v20 import common as M

    from sitl.geo import MapProjection

    from .autopilot.topics import MissionItem

    home = MapProjection(home_lat_deg, home_lon_deg)
    items = []
    for seq, wp in enumerate(waypoints):
        lat, lon = home.reproject(wp.north_m, wp.east_m)
        items.append(
            MissionItem(
                seq,
                M.MAV_CMD_NAV_WAYPOINT,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                param2=wp.radius_m,
                lat_deg=lat,
                lon_deg=lon,
                alt_m=wp.alt_m,
            )
        )
    return items


def fly_mission(flight: DemoFlight, url: str, running: _Running, clock: _LogClock, quiet: bool) -> dict:
    """Fly takeoff, the flight's waypoints and a landing from the ground, as a PX4 user does,
    through the ground client on ``url``; returns what the verdict needs from the vehicle
    (the items uploaded, MIS_TAKEOFF_ALT, NAV_MC_ALT_RAD)."""
    from .gcs.client import GcsError, Vehicle

    with _bar(flight, None, quiet) as bar:

        def wait(v, what: str, done, kind=None, cond=lambda m: True):
            """Read the vehicle until ``done(v)`` (or a ``kind`` message meeting ``cond``); FlightFailed
            after PHASE_SIM_S of the vehicle's own clock, or when that clock stands still for STALL_S."""
            bar.set_postfix_str(f"until it is {what}", refresh=False)  # what is awaited, not yet what is flown
            t0_ms = last_ms = v.attitude.time_boot_ms if v.attitude is not None else None
            moved = time.monotonic()
            while not done(v):
                if running.pair.poll() is not None:
                    raise FlightFailed(f"the SITL pair ended while the vehicle was to be {what}")
                now_ms = v.attitude.time_boot_ms if v.attitude is not None else None
                if now_ms != last_ms:
                    last_ms, moved = now_ms, time.monotonic()
                    t0_ms = now_ms if t0_ms is None else t0_ms
                late = now_ms is not None and now_ms - t0_ms > PHASE_SIM_S * 1e3
                if late or time.monotonic() - moved > STALL_S:
                    said = "; ".join(list(v.statustexts)[-3:]) or "nothing"
                    raise FlightFailed(
                        f"not {what} after "
                        + (
                            f"{PHASE_SIM_S:g} s of simulation"
                            if late
                            else f"{STALL_S:g} s with the vehicle's clock still"
                        )
                        + f" (mode {v.mode}, {'armed' if v.armed else 'disarmed'}; it said: {said})"
                    )
                if kind is not None:
                    if v.wait_for(kind, cond, timeout_s=0.2) is not None:
                        return
                else:
                    v.poll(0.2)
                bar.update(round(clock.read(), 1) - bar.n)

        try:
            bar.set_postfix_str("waiting for the vehicle", refresh=False)
            with Vehicle.connect(url, timeout_s=START_TIMEOUT_S) as v:
                bar.set_postfix_str("waiting for a valid position and home", refresh=False)
                home = v.wait_position_ok(timeout_s=START_TIMEOUT_S)
                takeoff_alt = float(v.get_param("MIS_TAKEOFF_ALT"))
                alt_rad = float(v.get_param("NAV_MC_ALT_RAD"))
                items = mission_items(flight.mission, home.latitude * 1e-7, home.longitude * 1e-7)
                bar.set_postfix_str(f"uploading {len(items)} waypoints", refresh=False)
                v.upload_mission(items)
                v.takeoff()
                v.arm()
                wait(v, "holding after the takeoff (AUTO.LOITER)", lambda v: v.armed and v.mode == "AUTO.LOITER")
                # as a user watching the climb does: the hold settled at MIS_TAKEOFF_ALT before the mission
                if v.wait_for("ATTITUDE", timeout_s=STALL_S) is None:
                    raise FlightFailed(f"no ATTITUDE from the vehicle in {STALL_S:g} s after its takeoff")
                settled_ms = v.attitude.time_boot_ms + round(TAKEOFF_HOLD_S * 1e3)
                wait(
                    v,
                    f"holding {TAKEOFF_HOLD_S:g} s at MIS_TAKEOFF_ALT",
                    lambda v: v.attitude.time_boot_ms >= settled_ms or v.mode != "AUTO.LOITER" or not v.armed,
                )
                if v.mode != "AUTO.LOITER" or not v.armed:
                    raise FlightFailed(f"left the hold after the takeoff for {v.mode} before the mission")
                v.start_mission()
                last = items[-1].seq
                wait(
                    v,
                    f"at waypoint {last}, the last (MISSION_ITEM_REACHED)",
                    lambda v: not v.armed or v.mode != "AUTO.MISSION",
                    kind="MISSION_ITEM_REACHED",
                    cond=lambda m: m.seq == last,
                )
                if v.mode != "AUTO.MISSION" or not v.armed:
                    raise FlightFailed(
                        f"left the mission for {v.mode} ({'armed' if v.armed else 'disarmed'}) before its last waypoint"
                    )
                v.land()
                wait(v, "landed and disarmed", lambda v: not v.armed)
                v.poll(1.0)  # a second of the landed vehicle in the log
                bar.update(round(clock.read(), 1) - bar.n)
        except GcsError as exc:
            raise FlightFailed(str(exc)) from None
    return {"items": items, "takeoff_alt_m": takeoff_alt, "alt_rad_m": alt_rad}


def fly_and_analyse(
    flight: DemoFlight, out: Path, instance: int, speed: float, seconds: float | None, quiet: bool = False
) -> dict:
    from .analysis.events import REFERENCE_NOTE, check_flew, read_events
    from .analysis.figures import write_figures
    from .analysis.from_log import read_log
    from .analysis.metrics import compute_metrics, summary_table
    from .analysis.timeseries import save_timeseries
    from .config import load_scenario

    config = ROOT / flight.config if not Path(flight.config).is_absolute() else Path(flight.config)
    scenario = load_scenario(config)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "flight.tlog"
    if log_path.exists():
        log_path.unlink()
    onboard = out / "log"  # the vehicle's own ULog (PX4's logger), beside the ground's tlog
    if onboard.exists():
        shutil.rmtree(onboard)
    if flight.mission:
        extra, speed = [], mission_speed(speed)
    else:
        duration = seconds if seconds is not None else scenario.run.duration_s
        extra = ["--autostart", "mission", "--duration", str(duration)]
    with _Running(config, log_path, onboard, instance, speed, extra) as running:
        clock = _LogClock(log_path)
        if flight.mission:
            api_port = scenario.autopilot.for_instance(instance).api_remote_port
            flown = fly_mission(flight, f"udpin:127.0.0.1:{api_port}", running, clock, quiet)
        else:
            _fly_reference(flight, running, clock, duration, quiet)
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
    figures = write_figures(
        ts, out, title=flight.name, input_unit=getattr(scenario.make_model(), "input_units", "-"), steady_from_s=window
    )
    verdict = None
    if flight.mission:
        from .analysis.figures import write_mission_figures
        from .analysis.mission import judge, phases, read_track

        track = read_track(log_path)
        verdict = judge(track, events, flown["items"], flown["takeoff_alt_m"], flown["alt_rad_m"], MISSION_MODES)
        mission = {
            "speed": speed,
            "MIS_TAKEOFF_ALT": flown["takeoff_alt_m"],
            "NAV_MC_ALT_RAD": flown["alt_rad_m"],
            "claimed_modes": MISSION_MODES,
            **verdict.as_dict(),
        }
        metrics["mission"] = mission
        (out / "mission.json").write_text(json.dumps(mission, indent=2, allow_nan=False) + "\n")
        if track.home is not None and len(track.t):
            figures = (
                write_mission_figures(
                    track,
                    flown["items"],
                    out,
                    title=flight.name,
                    takeoff_alt_m=flown["takeoff_alt_m"],
                    mode_phases=phases(events),
                )
                + figures
            )
    save_timeseries(out / "timeseries.npz", ts)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    print(f"\n{flight.name}: {flight.what}")
    for line in events.lines():
        print(line)
    if verdict is not None:
        for line in verdict.lines:
            print(line)
    print(REFERENCE_NOTE)
    print(summary_table(metrics))
    if verdict is not None:
        problem = "; ".join(verdict.problems) or None
    else:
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
    # the pair's ports, the recorder's (the ground-station port the vehicle sends to) and the
    # mission client's (the offboard-API port the vehicle sends to)
    client = any(f.mission for f in flights)
    taken = clash(
        lambda i: (
            pair_ports(ap.for_instance(i))
            + [(ap.for_instance(i).gcs_remote_port, "the recorder's ground-station port")]
            + ([(ap.for_instance(i).api_remote_port, "the mission flight's ground-client port")] if client else [])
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
            f"{'mission.json, ' if 'mission' in m else ''}"
            f"timeseries.npz, {len(r['figures'])} figures (prescribed bounds {verdict})"
        )
    failed = [r for r in results if r["problem"]]
    for r in failed:
        print(f"ppc-mav demo: {r['name']} did not fly what it claims: {r['problem']}", file=sys.stderr)
    return 1 if failed else 0
