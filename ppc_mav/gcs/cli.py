"""``ppc-mav gcs``: arm, change modes, set parameters and fly attitude setpoints from a shell.

It only wires :mod:`ppc_mav.gcs.client` (the MAVLink) to
:mod:`ppc_mav.gcs.streams` (the trajectories); degrees are converted to
radians here, once. Failures end with exit code 1 and one line on stderr.

    ppc-mav gcs arm
    ppc-mav gcs mode HOLD
    ppc-mav gcs --url udpin:0.0.0.0:14540 hold --roll 10 --seconds 5
    ppc-mav gcs fly csv --file attitude.csv
    ppc-mav gcs param set PPC_K1_R 55
    ppc-mav gcs mission upload square.waypoints

Beside MAVProxy or QGroundControl, connect to another port than theirs: the
offboard API port (``--url udpin:0.0.0.0:14540``) or one MAVProxy forwards to
(``mavproxy.py --out udp:127.0.0.1:14551`` and ``--url udpin:0.0.0.0:14551``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

PRESTREAM_S = 2.0  #: setpoints streamed before the switch to OFFBOARD: enough for offboard_stream_s = 1 (PX4's documented rule) on a slowed sim clock
BAR_ABOVE_S = 3.0  #: flights longer than this get a progress bar
DEFAULT_SECONDS = 10.0

_DESCRIPTION = "Ground client for the SITL vehicle: arm, change modes, set parameters, fly attitude setpoints."
_EPILOG = """examples:
  ppc-mav gcs arm
  ppc-mav gcs mode HOLD
  ppc-mav gcs --url udpin:0.0.0.0:14540 hold --roll 10 --seconds 5
  ppc-mav gcs fly sine --amplitude-deg 10 --frequency-hz 0.5 --seconds 20
  ppc-mav gcs fly csv --file attitude.csv
  ppc-mav gcs param set PPC_K1_R 55
  ppc-mav gcs mission upload square.waypoints

Beside MAVProxy or QGroundControl, listen on another port than theirs: the
offboard API port (--url udpin:0.0.0.0:14540+N) or one MAVProxy forwards to
(mavproxy.py --out udp:127.0.0.1:14551, then --url udpin:0.0.0.0:14551).
Exit codes: 0 done, 1 the vehicle or the link failed, 2 bad options."""


class UsageError(Exception):
    """Options that do not go together; exit code 2, as argparse's own errors."""


def _positive(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return v


def _rate(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v >= 2.0):
        raise argparse.ArgumentTypeError(f"setpoints must stream at 2 Hz or more to keep OFFBOARD, got {text}")
    return v


def _thrust(text: str) -> float:
    v = float(text)
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"normalised thrust in [0, 1], got {text}")
    return v


def _add_flight_options(p, seconds_help: str) -> None:
    p.add_argument("--seconds", type=_positive, help=seconds_help)
    p.add_argument("--rate-hz", type=_rate, default=20.0, help="setpoint rate, >= 2 (MAVLink's minimum); default 20")
    p.add_argument(
        "--thrust",
        type=_thrust,
        help="collective thrust, normalised [0, 1] (default: none sent, the vehicle's hover thrust; "
        "the quadrotor sits on the ground and cannot tilt without more, e.g. 0.6)",
    )
    p.add_argument("--no-arm", action="store_true", help="do not arm before nor disarm after (already armed)")


def _add_attitude_options(p) -> None:
    p.add_argument("--roll", type=float, help="roll, deg (default 0)")
    p.add_argument("--pitch", type=float, help="pitch, deg (default 0)")
    p.add_argument("--yaw", type=float, help="yaw, deg (default: the heading when the command starts)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options and actions of ``gcs`` on ``p`` (its own parser, or the subcommand's)."""
    p.add_argument("--url", help="pymavlink URL to listen on (default: udpin:0.0.0.0:14550+N)")
    p.add_argument("--instance", type=int, help="vehicle instance N: listen on the ground port 14550+N (default 0)")
    p.add_argument("--timeout", type=_positive, default=10.0, help="seconds to wait for the vehicle's heartbeat")
    p.add_argument("--signing-key", metavar="FILE", help="sign everything sent with this 32-byte MAVLink 2 key")
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    actions.add_parser("arm", help="arm (MAV_CMD_COMPONENT_ARM_DISARM 1)")
    actions.add_parser("disarm", help="disarm")
    mode = actions.add_parser(
        "mode",
        help="change flight mode: STABILIZED, OFFBOARD, HOLD (AUTO.LOITER), MISSION (AUTO.MISSION), "
        "TAKEOFF, LAND, RTL (AUTO.*), POSCTL, ALTCTL",
    )
    mode.add_argument("name")

    hold = actions.add_parser(
        "hold",
        help="fly OFFBOARD to one attitude and hold it",
        description="Arm, stream the attitude for 2 s, switch to OFFBOARD, hold it for "
        "--seconds, then HOLD and disarm.",
    )
    _add_attitude_options(hold)
    _add_flight_options(hold, "how long to hold, s (default 5)")

    fly = actions.add_parser(
        "fly",
        help="fly a trajectory OFFBOARD: paper, step, sine or csv",
        description="Arm, stream the trajectory's first setpoint for 2 s, switch to "
        "OFFBOARD, fly it for --seconds (t = 0 at the switch), then HOLD "
        "and disarm. csv: columns t_s,roll_deg,pitch_deg,yaw_deg[,thrust], "
        "linearly interpolated.",
    )
    fly.add_argument("kind", choices=("paper", "step", "sine", "csv"))
    fly.add_argument("--file", help="csv: the trajectory file")
    _add_attitude_options(fly)
    fly.add_argument("--step-at", type=float, help="step: seconds after the switch to step (default 1); level before")
    fly.add_argument(
        "--amplitude-deg",
        type=float,
        nargs="+",
        help="sine: amplitude, deg; one value for roll and pitch, or three (roll pitch yaw); default 10",
    )
    fly.add_argument(
        "--frequency-hz",
        type=float,
        nargs="+",
        help="sine: frequency, Hz; one value for all axes or three; default 0.5",
    )
    _add_flight_options(
        fly, f"how long to fly, s (default: the file's last time for csv, {DEFAULT_SECONDS:g} otherwise)"
    )

    mission = actions.add_parser("mission", help="the flight plan: upload a waypoint file, or clear it")
    ma = mission.add_subparsers(dest="mission_action", required=True, metavar="upload|clear")
    up = ma.add_parser(
        "upload",
        help="upload FILE by the mission protocol (QGC WPL 110, as MAVProxy's 'wp save' writes it)",
        description="Upload every item of FILE, the first line's too, as the vehicle's flight plan "
        "(MISSION_COUNT, MISSION_ITEM_INT per request, MISSION_ACK). Fly it with 'mode MISSION' once armed.",
    )
    up.add_argument("file")
    ma.add_parser("clear", help="clear the flight plan (MISSION_CLEAR_ALL)")

    param = actions.add_parser("param", help="read, set or list parameters")
    pa = param.add_subparsers(dest="param_action", required=True, metavar="get|set|list")
    get = pa.add_parser("get", help="print one parameter")
    get.add_argument("name")
    put = pa.add_parser("set", help="set one parameter (in the type the vehicle reports for it)")
    put.add_argument("name")
    put.add_argument("value")
    pa.add_parser("list", help="print every parameter")

    from .logs import add_parser as add_logs_parser

    add_logs_parser(actions)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``gcs`` subcommand to ``ppc-mav``'s subparsers; it runs :func:`run`."""
    p = subparsers.add_parser(
        "gcs",
        help="ground client: arm, modes, parameters, fly attitude setpoints",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(p)
    p.set_defaults(func=run)
    return p


# ---------------------------------------------------------------------- streams from the options
def _three(name: str, values, default: list[float]) -> list[float]:
    if values is None:
        return default
    if len(values) == 1:
        return [values[0]] * 3
    if len(values) == 3:
        return list(values)
    raise UsageError(f"{name}: one value or three (roll pitch yaw), got {len(values)}")


def build_stream(args, heading_rad: float = 0.0):
    """The setpoint stream ``args`` ask for, in radians; ``heading_rad`` is the yaw where none is given."""
    from . import streams

    def given(*names):
        return [n for n in names if getattr(args, n, None) is not None]

    def attitude():
        return (
            math.radians(args.roll or 0.0),
            math.radians(args.pitch or 0.0),
            heading_rad if args.yaw is None else math.radians(args.yaw),
        )

    level = (0.0, 0.0, heading_rad)
    if args.action == "hold":
        return streams.Step(attitude(), 0.0, level, args.thrust)
    kind = args.kind
    allowed = {
        "paper": set(),
        "step": {"roll", "pitch", "yaw", "step_at"},
        "sine": {"amplitude_deg", "frequency_hz"},
        "csv": {"file"},
    }[kind]
    stray = [
        n for n in given("file", "roll", "pitch", "yaw", "step_at", "amplitude_deg", "frequency_hz") if n not in allowed
    ]
    if stray:
        raise UsageError(f"fly {kind}: --{stray[0].replace('_', '-')} is not an option of {kind}")
    if kind == "paper":
        return streams.paper(args.thrust)
    if kind == "step":
        t0 = 1.0 if args.step_at is None else args.step_at
        if not (math.isfinite(t0) and t0 >= 0):
            raise UsageError(f"--step-at: must be >= 0, got {t0}")
        return streams.Step(attitude(), t0, level, args.thrust)
    if kind == "sine":
        amp_deg = args.amplitude_deg
        amp = _three("--amplitude-deg", amp_deg, [10.0, 10.0, 0.0])
        if amp_deg is not None and len(amp_deg) == 1:
            amp[2] = 0.0  # one value: roll and pitch; the heading stays
        freq = _three("--frequency-hz", args.frequency_hz, [0.5, 0.5, 0.5])
        return streams.sine([math.radians(a) for a in amp], freq, args.thrust, offset_rad=level)
    if args.file is None:
        raise UsageError("fly csv: needs --file FILE")
    return streams.WithThrust(streams.load_csv(args.file), args.thrust)


# ---------------------------------------------------------------------- running
def _deg(rad: float) -> str:
    return f"{math.degrees(rad):.1f}"


def _fmt_value(v) -> str:
    return str(v) if isinstance(v, int) else f"{v:.7g}"


class _Session:
    """One vehicle; commands print their ACK in words, and a denial what the vehicle said about it."""

    def __init__(self, vehicle):
        self.vehicle = vehicle

    def do(self, label: str, call, *args):
        """``call(*args)``; prints ``label: accepted``; a denial names the vehicle's reason if it sent one."""
        from .client import CommandDenied, GcsError, ack_text

        before = self.vehicle.statustexts_received
        try:
            ack = call(*args)
        except CommandDenied as exc:
            said = self.vehicle.statustexts_since(before)
            why = f" ({'; '.join(said)})" if said else ""
            err = GcsError(f"{label}: {exc.result_name}{why}")
            err.result = exc.result  # the MAV_RESULT, for a caller with a fallback
            raise err from None
        print(f"{label}: {ack_text(ack.result)}", flush=True)
        return ack

    def leave_offboard(self) -> None:
        """HOLD after a stream. PX4 refuses HOLD (TEMPORARILY_REJECTED) while the vehicle has no
        valid position, as a quadrotor in its first seconds after boot has none yet: then
        STABILIZED, which needs none, so the vehicle leaves OFFBOARD either way."""
        from .client import GcsError, M

        try:
            self.do("mode HOLD", self.vehicle.set_mode, "HOLD")
        except GcsError as exc:
            if getattr(exc, "result", None) != M.MAV_RESULT_TEMPORARILY_REJECTED:
                raise
            print(f"{exc}; STABILIZED instead", flush=True)
            self.do("mode STABILIZED", self.vehicle.set_mode, "STABILIZED")


def _fly(
    session: _Session,
    stream,
    seconds: float,
    rate_hz: float,
    arm: bool,
    hold_tolerance_deg: float | None = None,
    stream_thrust: float | None = None,
) -> None:
    """Arm, pre-stream, OFFBOARD, stream for ``seconds``, HOLD, disarm (see the ``fly`` help).

    With ``hold_tolerance_deg`` (``hold``: one constant attitude) the attitude
    at the end must be that close to the setpoint on every axis, or this
    raises GcsError after the vehicle is back in HOLD (and disarmed)."""
    missed = None
    from tqdm import tqdm

    from .client import CommandDenied, GcsError

    v = session.vehicle
    started = [None]  # monotonic time of the switch to OFFBOARD: t = 0 of the stream

    def send():
        t = 0.0 if started[0] is None else time.monotonic() - started[0]
        sp = stream.at(t)
        v.send_attitude(sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust)

    if arm:
        session.do("arm", v.arm)
    v.start_stream(send, rate_hz)
    stage = "before"  # -> "offboard" once it flies, -> "done" once in HOLD
    try:
        v.poll(PRESTREAM_S)
        session.do("mode OFFBOARD", v.set_mode, "OFFBOARD")
        stage = "offboard"
        started[0] = time.monotonic()
        heartbeats = v.heartbeats_received
        end = started[0] + seconds
        with tqdm(
            total=round(seconds, 1),
            unit="s",
            desc="offboard",
            file=sys.stderr,
            mininterval=0.5,
            disable=True if seconds <= BAR_ABOVE_S else None,
            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s{postfix}",
        ) as bar:
            while (now := time.monotonic()) < end:
                v.poll(min(0.1, end - now))
                if v.heartbeats_received > heartbeats and v.mode != "OFFBOARD":
                    raise GcsError(
                        f"the vehicle left OFFBOARD for {v.mode} after {time.monotonic() - started[0]:.1f} s "
                        "(setpoints lost, or another ground station changed the mode)"
                    )
                bar.update(round(min(time.monotonic(), end) - started[0], 1) - bar.n)
                if v.attitude is not None:
                    a = v.attitude
                    bar.set_postfix_str(
                        f"roll {_deg(a.roll_rad)} pitch {_deg(a.pitch_rad)} yaw {_deg(a.yaw_rad)} deg", refresh=False
                    )
        sp = stream.at(seconds)
        a = v.attitude
        if a is not None:
            print(
                f"final attitude: roll {_deg(a.roll_rad)} pitch {_deg(a.pitch_rad)} yaw {_deg(a.yaw_rad)} deg "
                f"(setpoint roll {_deg(sp.roll_rad)} pitch {_deg(sp.pitch_rad)} yaw {_deg(sp.yaw_rad)} deg "
                "as streamed; the law tracks it through the vehicle's REF_FILT_W filter, so the two differ while "
                "it moves; 'ppc-mav analyze' measures against the filtered reference)",
                flush=True,
            )
            if hold_tolerance_deg is not None:
                missed = _missed(a, sp, hold_tolerance_deg)
        session.leave_offboard()
        stage = "done"
    finally:
        v.stop_stream()
        # Stopped early (a failure or Ctrl-C), best effort and quietly, so the error stays the one line
        # on stderr: never flown, disarm again; flying, HOLD now rather than after the setpoint-loss
        # timeout, and stay armed, as PX4's failsafe leaves it.
        try:
            if stage == "before" and arm:
                v.disarm()
                print("disarm: accepted (not flown)", flush=True)
            elif stage == "offboard":
                try:
                    v.set_mode("HOLD")
                    print("mode HOLD: accepted (stopped early; still armed)", flush=True)
                except CommandDenied:  # no valid position yet: see leave_offboard
                    v.set_mode("STABILIZED")
                    print("mode STABILIZED: accepted (stopped early, HOLD refused; still armed)", flush=True)
        except Exception:
            pass
    if arm:
        session.do("disarm", v.disarm)
    if missed:
        hint = (
            "; a quadrotor sitting on the ground cannot tilt: give --thrust (e.g. 0.6)" if stream_thrust is None else ""
        )
        raise GcsError(f"the vehicle did not reach the attitude held: {missed}{hint}")


HOLD_TOLERANCE_DEG = 2.0  #: hold: the attitude at the end may differ from the setpoint by this much per axis


def _missed(a, sp, tolerance_deg: float) -> str | None:
    """ "roll 0.5 deg against 10.0 deg" for each axis further than ``tolerance_deg`` from the setpoint."""
    from sitl.frames import wrap_pi

    out = []
    for axis, got, want in (
        ("roll", a.roll_rad, sp.roll_rad),
        ("pitch", a.pitch_rad, sp.pitch_rad),
        ("yaw", a.yaw_rad, sp.yaw_rad),
    ):
        if abs(math.degrees(wrap_pi(got - want))) > tolerance_deg:
            out.append(f"{axis} {_deg(got)} deg against {_deg(want)} deg")
    return ", ".join(out) or None


def _run(args) -> int:
    from .client import GcsError, Vehicle, default_url

    if args.url is not None and args.instance is not None:
        raise UsageError("give --url or --instance, not both")
    url = args.url or default_url(args.instance)
    if args.action == "mode":
        from .client import MODES, UnknownMode

        if args.name.strip().upper() not in MODES:
            raise UnknownMode(args.name)  # a bad option: said before waiting for any vehicle
    if args.action in ("hold", "fly"):
        stream = build_stream(args)  # a malformed file or option is reported before any MAVLink
    if args.action == "mission" and args.mission_action == "upload":
        from .client import load_mission_file

        items = load_mission_file(args.file)  # likewise
    key = None
    if getattr(args, "signing_key", None):
        from ..mavlink.signing import load_key

        try:
            key = load_key(args.signing_key)
        except ValueError as exc:
            raise GcsError(str(exc)) from None

    def waiting(where, left):  # progress for a person at a terminal; a failure stays one line in a script
        print(f"waiting for a vehicle on {where} (up to {left:.0f} s more)...", file=sys.stderr, flush=True)

    with Vehicle.connect(url, args.timeout, signing_key=key, waiting=waiting if sys.stderr.isatty() else None) as v:
        s = _Session(v)
        if args.action == "arm":
            s.do("arm", v.arm)
        elif args.action == "disarm":
            s.do("disarm", v.disarm)
        elif args.action == "mode":
            s.do(f"mode {args.name.upper()}", v.set_mode, args.name)
        elif args.action in ("hold", "fly"):
            if args.action == "hold" or args.kind in ("step", "sine"):
                # these keep the heading the vehicle has now where no yaw is given
                att = v.wait_for("ATTITUDE", timeout_s=1.0)
                stream = build_stream(args, att.yaw if att is not None else 0.0)
            seconds = args.seconds
            if seconds is None:
                duration = getattr(stream, "duration_s", None)
                seconds = duration if duration else (5.0 if args.action == "hold" else DEFAULT_SECONDS)
            _fly(
                s,
                stream,
                seconds,
                args.rate_hz,
                arm=not args.no_arm,
                hold_tolerance_deg=HOLD_TOLERANCE_DEG if args.action == "hold" else None,
                stream_thrust=args.thrust,
            )
        elif args.action == "mission":
            if args.mission_action == "upload":
                v.upload_mission(items)
                print(f"mission upload: {len(items)} items accepted", flush=True)
            else:
                v.clear_mission()
                print("mission clear: accepted", flush=True)
        elif args.action == "logs":
            from .logs import run as run_logs

            return run_logs(v, args)
        elif args.action == "param":
            if args.param_action == "get":
                print(f"{args.name} = {_fmt_value(v.get_param(args.name))}")
            elif args.param_action == "set":
                try:
                    value = float(args.value)
                except ValueError:
                    raise UsageError(f"param set {args.name}: {args.value!r} is not a number") from None
                old = v.get_param(args.name)
                kept = v.set_param(args.name, value)
                print(f"{args.name} = {_fmt_value(kept)} (was {_fmt_value(old)})")
            else:
                values = v.list_params()
                width = max((len(n) for n in values), default=0)
                for name, value in values.items():
                    print(f"{name:<{width}}  {_fmt_value(value)}")
                print(f"{len(values)} parameters", file=sys.stderr)
    return 0


def run(args) -> int:
    """The ``gcs`` subcommand on parsed ``args``; 0, or 1 with one line on stderr."""
    from .client import GcsError, UnknownMode
    from .streams import TrajectoryFileError

    try:
        return _run(args)
    except (UsageError, UnknownMode) as exc:  # a mode name that does not exist is a bad option
        print(f"ppc-mav gcs: {exc}", file=sys.stderr)
        return 2
    except (GcsError, TrajectoryFileError, ValueError) as exc:
        print(f"ppc-mav gcs: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("ppc-mav gcs: interrupted", file=sys.stderr)
        return 130


def build_parser() -> argparse.ArgumentParser:
    """``gcs`` as a parser of its own."""
    parser = argparse.ArgumentParser(
        prog="ppc-mav gcs",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """``ppc-mav gcs ARGS`` as a function (tests, ``python -m ppc_mav.gcs.cli``); a leading "gcs" is optional."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["gcs"]:
        argv = argv[1:]
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse's usage errors and --help
        return int(exc.code or 0)
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
