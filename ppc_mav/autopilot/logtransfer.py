"""The MAVLink log protocol on the vehicle's side, sans I/O: list, download and erase the onboard logs.

Messages (MAVLink common.xml, as QGroundControl and MAVSDK's LogFiles use them):

- LOG_REQUEST_LIST (start, end) -> one LOG_ENTRY (id, num_logs, last_log_num,
  time_utc s, size bytes) per log id in [start, end] (end 0xFFFF: to the last);
- LOG_REQUEST_DATA (id, ofs, count) -> LOG_DATA (id, ofs, count, data[90])
  in order from ``ofs`` until ``count`` bytes are sent or the log ends; a
  request at or past the end gets one LOG_DATA with count 0 (the spec's "end
  of log");
- LOG_REQUEST_END stops a transfer; LOG_ERASE deletes every log.

As PX4's ``mavlink_log_handler.cpp`` does: the list is taken from the log
folder (``<root>/<date>/*.ulg``) at each LOG_REQUEST_LIST and kept until the
next, ids are 0-based positions in it, ``time_utc`` is the file's modification
time and ``size`` its size at listing time; data requests before a list, or
for an id not in it, are ignored; a transfer is sent in bursts (here at most
``burst`` messages per :meth:`LogServer.poll`, where PX4 is bounded by its
transmit buffer). Where we differ, and why: the list is sorted by path
(PX4's naming makes that oldest first; PX4 takes directory order), an empty
folder answers one LOG_ENTRY with num_logs 0 (the MAVLink spec's answer;
PX4 stays silent and MAVSDK waits for its timeout), ``last_log_num`` is the
last id (PX4 sends the count for end = 0xFFFF), and LOG_ERASE keeps the log
being written (PX4 unlinks it while its logger writes on).

A log being written is listed with its size at listing time and served up to
that size, so what is downloaded is a readable prefix of it (the logger
appends whole messages).
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

DATA_LEN = 90  #: LOG_DATA.data[90]
ALL = 0xFFFF  #: LOG_REQUEST_LIST.end for "to the last log"


@dataclass(frozen=True)
class Entry:
    id: int
    path: Path
    size: int
    time_utc: int


def scan(root: Path) -> list[Entry]:
    """The logs under ``root`` (``root/*/*.ulg``), sorted by path, with their ids."""
    root = Path(root)
    if not root.is_dir():
        return []
    files = sorted(p for p in root.glob("*/*.ulg") if p.is_file())
    out = []
    for p in files:
        try:
            st = p.stat()
        except OSError:
            continue  # erased between the glob and the stat
        out.append(Entry(len(out), p, int(st.st_size), int(st.st_mtime)))
    return out


class LogServer:
    """The vehicle's log handler. :meth:`handle` the requests, :meth:`poll` for the answers.

    ``writing()`` names the log the logger has open (or None): LOG_ERASE keeps it.
    """

    def __init__(self, root: str | os.PathLike, writing: Callable[[], Path | None] = lambda: None, burst: int = 8):
        self.root = Path(root)
        self.writing = writing
        self.burst = int(burst)
        self.entries: list[Entry] | None = None  # None until the first list request
        self._listing: list[Entry] = []
        self._send: tuple[Entry, int, int] | None = None  # (entry, next offset, end offset)
        self._fh = None
        self._fh_id = None
        self._end_of_log: tuple[int, int] | None = None
        self._empty = False  # a list request found no logs: answer num_logs 0 once
        self.ignored = Counter()  #: requests ignored, by reason

    # ------------------------------------------------------------------ requests
    def handle(self, msg) -> bool:
        """A decoded pymavlink message; True when it was one of ours."""
        kind = msg.get_type()
        if kind == "LOG_REQUEST_LIST":
            self._list(msg.start, msg.end)
        elif kind == "LOG_REQUEST_DATA":
            self._data(msg.id, msg.ofs, msg.count)
        elif kind == "LOG_REQUEST_END":
            self._stop()
        elif kind == "LOG_ERASE":
            self._erase()
        else:
            return False
        return True

    def _list(self, start: int, end: int) -> None:
        self._stop()
        self.entries = scan(self.root)
        last = len(self.entries) - 1
        hi = last if end == ALL else min(end, last)
        self._listing = [e for e in self.entries if start <= e.id <= hi]
        self._empty = not self.entries

    def _data(self, log_id: int, ofs: int, count: int) -> None:
        if self.entries is None:
            self.ignored["data before a list"] += 1
            return
        if not 0 <= log_id < len(self.entries):
            self.ignored["data for an unknown id"] += 1
            return
        self._listing = []  # as PX4: a data request ends a listing under way
        entry = self.entries[log_id]
        if ofs >= entry.size:
            self._send = None
            self._end_of_log = (log_id, min(ofs, entry.size))
            return
        if self._fh_id != log_id:
            self._close_file()
            try:
                self._fh = open(entry.path, "rb")  # noqa: SIM115 -- kept open across polls, closed in _close_file
            except OSError:
                self.ignored["data for a log that is gone"] += 1
                return
            self._fh_id = log_id
        self._send = (entry, ofs, min(entry.size, ofs + count))

    def _stop(self) -> None:
        self._send = None
        self._listing = []
        self._end_of_log = None
        self._close_file()

    def _erase(self) -> None:
        self._stop()
        keep = self.writing()
        keep = Path(keep).resolve() if keep is not None else None
        for e in scan(self.root):
            if keep is not None and e.path.resolve() == keep:
                continue
            try:
                e.path.unlink()
            except OSError:
                pass
        for d in self.root.glob("*"):
            if d.is_dir():
                try:
                    d.rmdir()  # only empty date folders go
                except OSError:
                    pass
        self.entries = None

    def _close_file(self) -> None:
        if self._fh is not None:
            self._fh.close()
        self._fh, self._fh_id = None, None

    # ------------------------------------------------------------------ answers
    @property
    def busy(self) -> bool:
        return bool(self._listing or self._send or self._end_of_log or self._empty)

    def poll(self) -> list:
        """Up to ``burst`` messages to send now (pymavlink message objects)."""
        out = []
        if self._empty:
            self._empty = False
            out.append(mavlink.MAVLink_log_entry_message(0, 0, 0, 0, 0))
        n = len(self.entries or ())
        while self._listing and len(out) < self.burst:
            e = self._listing.pop(0)
            out.append(mavlink.MAVLink_log_entry_message(e.id, n, n - 1, e.time_utc, e.size))
        if self._end_of_log is not None:
            log_id, ofs = self._end_of_log
            self._end_of_log = None
            out.append(mavlink.MAVLink_log_data_message(log_id, ofs, 0, bytes(DATA_LEN)))
        while self._send is not None and len(out) < self.burst:
            entry, ofs, end = self._send
            self._fh.seek(ofs)
            chunk = self._fh.read(min(DATA_LEN, end - ofs))
            if not chunk:  # the file shrank under us (erased and re-created): stop here
                self._send = None
                break
            out.append(mavlink.MAVLink_log_data_message(entry.id, ofs, len(chunk), chunk.ljust(DATA_LEN, b"\0")))
            ofs += len(chunk)
            self._send = (entry, ofs, end) if ofs < end else None
        return out
