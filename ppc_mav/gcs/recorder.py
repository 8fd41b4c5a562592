"""``ppc-mav log``: record a vehicle's telemetry to a .tlog that pymavlink,
``mavlogdump.py``, MAVExplorer and MAVProxy read.

The recorder listens where the vehicle sends its ground link (like
``mavproxy.py --master=udpin:0.0.0.0:14550``), stamps every frame of every
datagram with its arrival wall time and appends it to the log (see
:mod:`ppc_mav.gcs.tlog` for the format and why a kill cannot garble it). At the
first HEARTBEAT of an autopilot (component 1) it sends that system a
PARAM_REQUEST_LIST, so the parameter values are in the log too; the request is
logged as well, on MAVProxy's link 3 for sent frames.
"""

from __future__ import annotations

import argparse
import select
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..mavlink.codec import Codec
from ..mavlink.udp import UdpEndpoint
from . import tlog

DEFAULT_LISTEN = ("0.0.0.0", 14550)
GCS_SYSTEM_ID = 255  # what MAVProxy and QGroundControl use
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER
MSG_HEARTBEAT = 0
MSG_PARAM_VALUE = 22
AUTOPILOT_COMPONENT = 1
PARAM_RETRY_S = 3.0  # the request is one UDP datagram: ask again if no PARAM_VALUE came
PARAM_ATTEMPTS = 3
POLL_S = 0.2  # longest wait in select, so stop() and --duration are honoured promptly


@dataclass
class RecordSummary:
    """What one recording wrote."""

    path: Path
    records: int = 0
    """records written in this run (received frames and the recorder's own requests)"""
    bytes: int = 0
    """bytes written in this run"""
    datagrams: int = 0
    kept_records: int = 0
    """whole records already in the file (``append``)"""
    truncated_bytes: int = 0
    """torn tail cut off the file before appending"""
    seconds: float = 0.0
    systems: set = field(default_factory=set)
    """system ids heard from"""
    param_requests: int = 0


@dataclass
class _ParamRequest:
    target: tuple[str, int]  # where the heartbeat came from
    sent_s: float = 0.0
    attempts: int = 0
    answered: bool = False


def record(
    url_listen: tuple[str, int],
    path,
    append: bool = False,
    duration_s: float | None = None,
    request_params: bool = True,
    stop=lambda: False,
    *,
    status_every_s: float = 5.0,
    flush_interval_s: float = 1.0,
    out=sys.stderr,
    signing_key: bytes | None = None,
) -> RecordSummary:
    """Record until ``stop()`` is true or ``duration_s`` wall seconds have passed.

    Binds UDP ``url_listen`` first (so a port in use fails before an existing
    log is touched), then opens ``path`` with :class:`~ppc_mav.gcs.tlog.TlogWriter`.
    Raises OSError (port in use, unwritable path) or ValueError (``append`` to a
    file that is not a tlog). The log is fsynced at least every
    ``flush_interval_s`` and closed complete on return, whatever the cause.
    """
    if duration_s is not None and duration_s < 0:
        raise ValueError(f"duration must be >= 0 s, got {duration_s}")
    host, port = url_listen
    link = UdpEndpoint((host, port), None, name="listen")
    try:
        writer = tlog.TlogWriter(path, append=append, flush_interval_s=flush_interval_s)
    except BaseException:
        link.close()
        raise
    summary = RecordSummary(Path(path), kept_records=writer.kept_records, truncated_bytes=writer.truncated_bytes)
    codec = Codec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, sign_key=signing_key)  # signs its parameter requests
    requests: dict[int, _ParamRequest] = {}
    kept = f", kept {writer.kept_records} records" if append else ""
    cut = f", cut a torn tail of {writer.truncated_bytes} bytes" if writer.truncated_bytes else ""
    print(f"ppc-mav log: listening on udp {host}:{port}, writing {path}{kept}{cut}", file=out, flush=True)

    start = time.monotonic()
    last_status, records_at_status = start, 0
    try:
        while not stop():
            now = time.monotonic()
            if duration_s is not None and now - start >= duration_s:
                break
            wait = POLL_S if duration_s is None else max(0.0, min(POLL_S, start + duration_s - now))
            ready, _, _ = select.select([link], [], [], wait)
            if ready:
                for data, addr in link.receive():
                    arrived_us = tlog.stamp_us(time.time())
                    summary.datagrams += 1
                    for frame in tlog.split_frames(data):
                        writer.write(arrived_us, frame)
                        sysid, compid, msgid = tlog.frame_ids(frame)
                        summary.systems.add(sysid)
                        if msgid == MSG_PARAM_VALUE and sysid in requests:
                            requests[sysid].answered = True
                        elif (
                            request_params
                            and msgid == MSG_HEARTBEAT
                            and compid == AUTOPILOT_COMPONENT
                            and sysid not in requests
                            and codec.parse_datagram(frame)
                        ):
                            # parsed only to see the CRC is good before answering
                            requests[sysid] = _ParamRequest((addr[0], addr[1]))
            now = time.monotonic()
            for sysid, req in requests.items():
                if (
                    not req.answered
                    and req.attempts < PARAM_ATTEMPTS
                    and (req.attempts == 0 or now - req.sent_s >= PARAM_RETRY_S)
                ):
                    frame = codec.encode(codec.mav.param_request_list_encode(sysid, AUTOPILOT_COMPONENT))
                    link.send(frame, to=req.target)
                    writer.write(tlog.stamp_us(time.time(), tlog.LINK_SENT), frame)
                    req.sent_s, req.attempts = now, req.attempts + 1
                    summary.param_requests += 1
            writer.maybe_flush(now)
            if now - last_status >= status_every_s:
                rate = (writer.records - records_at_status) / (now - last_status)
                print(
                    f"ppc-mav log: {writer.records} records, {writer.bytes / 1e3:.1f} kB, {rate:.0f} msg/s, "
                    f"systems {sorted(summary.systems)}",
                    file=out,
                    flush=True,
                )
                last_status, records_at_status = now, writer.records
    finally:
        summary.records, summary.bytes = writer.records, writer.bytes
        summary.seconds = time.monotonic() - start
        try:
            writer.close()
        finally:
            link.close()
    return summary


def parse_listen(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> ``(host, port)``, for argparse."""
    host, sep, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not sep or not host or not 0 <= number <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT with a port 0..65535, got {text!r}")
    return host, number


def _add_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="FLIGHT.tlog", help="the telemetry log to write")
    p.add_argument(
        "--listen",
        type=parse_listen,
        default=DEFAULT_LISTEN,
        metavar="HOST:PORT",
        help="UDP address the vehicle sends to (default: 0.0.0.0:14550, MAVProxy's udpin)",
    )
    p.add_argument(
        "--instance",
        type=int,
        default=0,
        metavar="N",
        help="add N to the listen port: instance N's vehicle sends to 14550 + N",
    )
    p.add_argument(
        "--append", action="store_true", help="keep an existing log and add to it (a torn last record is cut off first)"
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S wall-clock seconds")
    p.add_argument("--no-params", action="store_true", help="do not request the parameter list")
    p.add_argument("--signing-key", metavar="FILE", help="sign the parameter requests with this 32-byte MAVLink 2 key")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``log`` subcommand to the ``ppc-mav`` parser's subparsers."""
    p = subparsers.add_parser(
        "log",
        help="record a vehicle's telemetry to a .tlog",
        description="Listen where the vehicle sends (like MAVProxy's udpin), write every "
        "frame to a .tlog that pymavlink, mavlogdump.py and MAVProxy read, and "
        "request the parameters once. Ctrl-C or SIGTERM closes the log cleanly.",
    )
    _add_options(p)
    p.set_defaults(func=_cmd_log)
    return p


def _cmd_log(args) -> int:
    host, port = args.listen
    port += args.instance
    if not 0 <= port <= 65535:
        print(f"ppc-mav log: listen port {port} (with --instance {args.instance}) is out of range", file=sys.stderr)
        return 2
    stopping = []

    def on_signal(signum, frame):
        stopping.append(signum)

    key = None
    if getattr(args, "signing_key", None):
        from ..mavlink.signing import load_key

        try:
            key = load_key(args.signing_key)
        except ValueError as exc:
            print(f"ppc-mav log: {exc}", file=sys.stderr)
            return 2
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        summary = record(
            (host, port),
            args.out,
            append=args.append,
            duration_s=args.duration,
            request_params=not args.no_params,
            stop=lambda: bool(stopping),
            signing_key=key,
        )
    except (OSError, ValueError) as exc:
        print(f"ppc-mav log: {exc}", file=sys.stderr)
        return 2
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    print(
        f"ppc-mav log: stopped, wrote {summary.records} records ({summary.bytes / 1e3:.1f} kB) from "
        f"{summary.datagrams} datagrams in {summary.seconds:.1f} s to {summary.path}",
        file=sys.stderr,
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """The same options as ``ppc-mav log``, without the subcommand word."""
    p = argparse.ArgumentParser(prog="ppc-mav log", description=__doc__.splitlines()[0])
    _add_options(p)
    return _cmd_log(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
