"""A ULog file on disk that never stalls its caller and survives a kill -9.

The caller appends whole messages to a memory buffer (a list append: no
system call, no lock held while writing); a background thread moves the
buffer to the file every ``flush_interval_s`` of wall time, as PX4's logger
hands its ring buffer to a writer thread (``src/modules/logger/log_writer_file.cpp``).

Crash safety: the definitions are written and handed to the kernel before
:meth:`UlogFile.open` returns, and the data reach the kernel at least every
``flush_interval_s``; a killed process loses at most what was buffered since
(the kernel keeps what was written; only a power loss needs the ``fsync`` on
close). The file is only ever appended with whole messages, so what is on disk
is a readable ULog, at worst with its last message cut, which readers skip.

When the buffer holds more than ``max_buffer_bytes`` (the disk cannot keep
up), further messages are refused and counted; the logger marks the gap with
a dropout message, as PX4 does when its buffer overflows.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path


class UlogFile:
    """Append-only ULog file with a writer thread. Not reusable after :meth:`close`."""

    def __init__(
        self,
        path: str | os.PathLike,
        flush_interval_s: float = 0.2,
        max_buffer_bytes: int = 16 * 1024 * 1024,
        threaded: bool = True,
    ):
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s must be > 0, got {flush_interval_s}")
        self.path = Path(path)
        self.flush_interval_s = float(flush_interval_s)
        self.max_buffer_bytes = int(max_buffer_bytes)
        self.threaded = threaded
        self._buf: list[bytes] = []
        self._buffered = 0
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closed = False
        self._fd: int | None = None
        self._thread: threading.Thread | None = None
        self.bytes_written = 0
        self.refused_messages = 0
        self.write_error: str | None = None

    def open(self, definitions: bytes) -> UlogFile:
        """Create the file (and its folder), write ``definitions`` through, start the writer."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o644)
        self._write_all(definitions)
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name=f"ulog-writer {self.path.name}", daemon=True)
            self._thread.start()
        return self

    def write(self, data: bytes) -> bool:
        """Queue whole messages; False (and counted) when the buffer is full."""
        if self._closed:
            raise ValueError(f"{self.path}: write after close")
        n = len(data)
        if self._buffered + n > self.max_buffer_bytes:
            self.refused_messages += 1
            return False
        # list.append and the integer add are each atomic under the GIL; the
        # writer swaps the list out under the lock, so nothing is lost between.
        with self._lock:
            self._buf.append(data)
            self._buffered += n
        if not self.threaded and self._buffered >= 1 << 16:
            self.flush()
        return True

    def kick(self) -> None:
        """Ask the writer to flush now (cheap: sets an event; no system call on the caller's thread)."""
        if self.threaded:
            self._wake.set()
        else:
            self.flush()

    @property
    def buffered_bytes(self) -> int:
        return self._buffered

    def flush(self) -> None:
        """Hand everything buffered to the kernel now (on the caller's thread)."""
        with self._lock:
            chunks, self._buf, self._buffered = self._buf, [], 0
        if chunks:
            self._write_all(b"".join(chunks))

    def close(self) -> None:
        """Write what is buffered, fsync, close. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        if self._thread is not None:
            self._wake.set()
            self._thread.join()
        self.flush()
        if self._fd is not None:
            try:
                os.fsync(self._fd)
            except OSError:
                pass
            os.close(self._fd)
            self._fd = None

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        try:
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
                self.bytes_written += n
        except OSError as exc:  # disk full, file gone: keep flying, say so once
            if self.write_error is None:
                self.write_error = f"{self.path}: {exc.strerror}"

    def _run(self) -> None:
        while not self._closed:
            self._wake.wait(self.flush_interval_s)
            self._wake.clear()
            self.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
