"""``ppc-mav gcs logs list|download|erase``: the vehicle's onboard logs over the MAVLink log protocol.

The ground half of :mod:`ppc_mav.autopilot.logtransfer`: LOG_REQUEST_LIST and
the LOG_ENTRY answers; LOG_REQUEST_DATA for a whole log, its LOG_DATA chunks
(90 bytes each) kept by offset, and for whatever did not arrive (UDP loses
datagrams) a new request for the first missing range after ``gap_s`` of
silence, as QGroundControl and MAVSDK do; LOG_REQUEST_END when done; and
LOG_ERASE, which the protocol does not acknowledge, so the list is read again
to tell what is left. A download goes to ``FILE.part`` and is renamed when
every byte is in: a file under the final name is always whole.

    ppc-mav gcs logs list
    ppc-mav gcs logs download 0 --out flight.ulg
    ppc-mav gcs logs download latest --out-dir logs/
    ppc-mav gcs logs erase
"""

from __future__ import annotations

import datetime as _dt
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .client import GcsError

DATA_LEN = 90
ALL = 0xFFFF
RETRY_WINDOW_BINS = 128  #: a retry asks for at most this many 90-byte bins (11.5 kB)


class LogTransferError(GcsError):
    """A list, download or erase that did not complete; says which and how far it got."""


@dataclass(frozen=True)
class LogEntry:
    id: int
    size_bytes: int
    time_utc: int

    @property
    def date(self) -> str:
        if not self.time_utc:
            return "-"
        return _dt.datetime.fromtimestamp(self.time_utc, tz=_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _target(v):
    return v.system_id, v.component_id


def list_logs(v, timeout_s: float = 5.0, retries: int = 3) -> list[LogEntry]:
    """Every log on the vehicle, by id; :class:`LogTransferError` when the list stays incomplete."""
    entries: dict[int, LogEntry] = {}
    total = None
    start, end = 0, ALL
    for _ in range(retries + 1):
        v.conn.mav.log_request_list_send(*_target(v), start, end)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = v.wait_for("LOG_ENTRY", timeout_s=min(0.5, max(0.0, deadline - time.monotonic())))
            if m is None:
                if total is not None:
                    break  # a pause after some entries: ask again for what is missing
                continue
            total = m.num_logs
            if total == 0:
                return []
            if m.id < total:
                entries[m.id] = LogEntry(m.id, m.size, m.time_utc)
            if len(entries) >= total:
                return [entries[i] for i in sorted(entries)]
        if total is None:
            continue
        missing = [i for i in range(total) if i not in entries]
        start, end = missing[0], missing[-1]
    got = "no answer" if total is None else f"{len(entries)} of {total} entries"
    raise LogTransferError(f"logs list: {got} after {retries + 1} requests of {timeout_s:g} s")


def download_log(
    v, entry: LogEntry, path: str | os.PathLike, gap_s: float = 0.15, timeout_s: float = 30.0, progress=None
) -> Path:
    """Download ``entry`` to ``path`` (whole or not at all); returns ``path``.

    The whole log is requested at once; the bins that did not arrive are then
    asked for one range at a time, from the first missing bin to the last one
    within :data:`RETRY_WINDOW_BINS` (the vehicle serves one request at a
    time: a new one replaces the last, as PX4's handler does), the next as
    soon as the last bin of the previous arrives, or after ``gap_s`` of
    silence when that one was lost. ``timeout_s`` bounds the time without any
    new byte. ``progress(received_bytes, size_bytes)`` is called now and then.
    """
    path = Path(path)
    size = entry.size_bytes
    data = bytearray(size)
    bins = -(-size // DATA_LEN)
    have = bytearray(bins)  # 1 where the 90-byte bin at that index arrived
    got = 0
    part = path.with_name(path.name + ".part")
    v.conn.mav.log_request_data_send(*_target(v), entry.id, 0, size)
    last_bin = bins - 1  # the last bin the request under way asks for
    last_new = time.monotonic()
    reported = 0.0
    search = 0  # no bin before this one is missing

    def next_request():
        nonlocal search, last_bin
        first = have.index(0, search)
        search = first
        # to the last missing bin within RETRY_WINDOW_BINS: one round trip for
        # a cluster of holes, at the price of re-sending what lies between
        window = have[first : first + RETRY_WINDOW_BINS]
        last = first + len(window) - 1 - window[::-1].index(0)
        v.conn.mav.log_request_data_send(*_target(v), entry.id, first * DATA_LEN, (last + 1 - first) * DATA_LEN)
        last_bin = last

    while got < bins:
        m = v.wait_for("LOG_DATA", cond=lambda m: m.id == entry.id, timeout_s=gap_s)
        now = time.monotonic()
        if m is None:
            if now - last_new > timeout_s:
                v.conn.mav.log_request_end_send(*_target(v))
                raise LogTransferError(
                    f"logs download {entry.id}: {got * DATA_LEN} of {size} bytes, then nothing for {timeout_s:g} s"
                )
            next_request()
            continue
        if m.count == 0 or m.ofs % DATA_LEN or m.ofs >= size:
            continue
        k = m.ofs // DATA_LEN
        n = min(m.count, size - m.ofs)
        if not have[k]:
            data[m.ofs : m.ofs + n] = bytes(m.data[:n])
            have[k] = 1
            got += 1
            last_new = now
        if k == last_bin and got < bins:
            next_request()
        if progress is not None and now - reported > 0.25:
            reported = now
            progress(min(got * DATA_LEN, size), size)
    v.conn.mav.log_request_end_send(*_target(v))
    path.parent.mkdir(parents=True, exist_ok=True)
    part.write_bytes(bytes(data))
    os.replace(part, path)
    if progress is not None:
        progress(size, size)
    return path


def erase_logs(v, timeout_s: float = 5.0) -> tuple[int, list[LogEntry]]:
    """LOG_ERASE; (how many were there, what is left) from a list before and after."""
    before = list_logs(v, timeout_s)
    v.conn.mav.log_erase_send(*_target(v))
    v.poll(0.3)
    return len(before), list_logs(v, timeout_s)


# ---------------------------------------------------------------------- the command line
def add_parser(actions) -> None:
    """``logs`` under ``ppc-mav gcs``."""
    logs = actions.add_parser(
        "logs",
        help="list, download or erase the vehicle's onboard logs (.ulg)",
        description="The MAVLink log protocol (LOG_REQUEST_LIST/DATA/END, LOG_ERASE).",
    )
    la = logs.add_subparsers(dest="logs_action", required=True, metavar="list|download|erase")
    la.add_parser("list", help="print id, date (UTC), size of every log")
    dl = la.add_parser("download", help="download one log ('latest' for the last)")
    dl.add_argument("id", help="log id from 'logs list', or 'latest'")
    dl.add_argument("--out", help="file to write (default: <out-dir>/log_<id>_<date>.ulg)")
    dl.add_argument("--out-dir", default=".", help="folder for the default name (default: .)")
    la.add_parser("erase", help="erase every log on the vehicle (LOG_ERASE; the one being written stays)")


def run(v, args) -> int:
    if args.logs_action == "list":
        entries = list_logs(v)
        for e in entries:
            print(f"{e.id:>4}  {e.date}  {e.size_bytes:>10} bytes")
        print(f"{len(entries)} logs", file=sys.stderr)
        return 0
    if args.logs_action == "download":
        entries = list_logs(v)
        if not entries:
            raise LogTransferError("logs download: the vehicle has no logs")
        if args.id == "latest":
            entry = entries[-1]
        else:
            try:
                entry = entries[int(args.id)]
            except (ValueError, IndexError):
                raise LogTransferError(
                    f"logs download: no log {args.id!r} (ids 0..{len(entries) - 1}, or latest)"
                ) from None
        stamp = entry.date.replace(":", "-") if entry.time_utc else "nodate"
        out = Path(args.out) if args.out else Path(args.out_dir) / f"log_{entry.id}_{stamp}.ulg"
        t0 = time.monotonic()
        show = sys.stderr.isatty()

        def progress(done, total):
            if show:
                print(f"\r{done}/{total} bytes", end="", file=sys.stderr, flush=True)

        download_log(v, entry, out, progress=progress)
        dt = max(time.monotonic() - t0, 1e-9)
        if show:
            print(file=sys.stderr)
        print(
            f"log {entry.id}: {entry.size_bytes} bytes to {out} in {dt:.1f} s ({entry.size_bytes / dt / 1e3:.0f} kB/s)"
        )
        return 0
    had, left = erase_logs(v)
    kept = f"; kept {len(left)} (the log being written)" if left else ""
    print(f"erased {had - len(left)} of {had} logs{kept}")
    return 0
