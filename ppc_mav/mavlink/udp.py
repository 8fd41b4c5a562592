"""A UDP endpoint: one bound socket that sends to one configured address.

Replies and telemetry go to the configured remote only; a datagram from any
other address is read but never makes that address a destination. With
``accept_from`` the endpoint also takes datagrams from that one address only
(the others are read, counted in ``foreign`` and dropped): the SITL link,
where a stranger's states would otherwise fly the vehicle.
"""

from __future__ import annotations

import os
import socket
import time


class UdpEndpoint:
    def __init__(
        self,
        local: tuple[str, int],
        remote: tuple[str, int] | None,
        *,
        name: str = "",
        accept_from: tuple[str, int] | None = None,
    ):
        self.name = name or f"{local[0]}:{local[1]}"
        self.remote = remote
        self.accept_from = accept_from
        self.foreign = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            self.sock.bind(local)
        except OSError as exc:
            self.sock.close()
            raise OSError(f"{self.name}: cannot bind UDP {local[0]}:{local[1]}: {exc.strerror}") from None
        self.sock.setblocking(False)
        self.sent = self.received = self.send_errors = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes, to: tuple[str, int] | None = None) -> None:
        target = to or self.remote
        if target is None:
            return
        try:
            self.sock.sendto(data, target)
            self.sent += 1
        except OSError:
            # Nobody listening (ICMP port unreachable) or a full buffer: UDP
            # drops, and so do we; the counter says how often.
            self.send_errors += 1

    def receive(self, limit: int = 256) -> list[tuple[bytes, tuple]]:
        out = []
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue  # an earlier send bounced; nothing to read
            self.received += 1
            if self.accept_from is not None and addr != self.accept_from:
                self.foreign += 1
                continue
            out.append((data, addr))
        return out

    def spin_receive(self, spin_s: float, give_way: bool = True) -> bytes | None:
        """Busy-poll up to ``spin_s`` for the next datagram (from
        ``accept_from`` when set); None when none came. With ``give_way`` the
        process yields its core after each empty poll: within a few percent
        of plain polling on an idle machine, close to blocking on a loaded
        one (``ppc-mav bench`` measures the three)."""
        recv = self.sock.recvfrom
        clock = time.perf_counter
        yield_core = os.sched_yield if give_way else None
        end = clock() + spin_s
        while clock() < end:
            try:
                data, addr = recv(65535)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                if yield_core is not None:
                    yield_core()
                continue
            self.received += 1
            if self.accept_from is not None and addr != self.accept_from:
                self.foreign += 1
                continue
            return data
        return None

    def close(self) -> None:
        self.sock.close()


def packed(frames, limit: int) -> list[bytes]:
    """``frames`` joined, in order, into datagrams of at most ``limit`` bytes
    (a frame longer than that goes alone)."""
    out, buf = [], bytearray()
    for data in frames:
        if buf and len(buf) + len(data) > limit:
            out.append(bytes(buf))
            buf.clear()
        buf += data
    if buf:
        out.append(bytes(buf))
    return out


def port_owner_uid(port: int, path: str = "/proc/net/udp") -> int | None:
    """The user id owning the IPv4 UDP socket bound to ``port`` on loopback
    or any address, from the kernel's socket table (Linux); None when no
    such socket is listed or the table cannot be read (other systems)."""
    try:
        with open(path) as fh:
            lines = fh.read().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        f = line.split()  # sl local rem st tx:rx tr:when retrnsmt uid ...
        if len(f) < 8:
            continue
        addr, _, port_hex = f[1].partition(":")
        if int(port_hex, 16) == port and addr in ("0100007F", "00000000"):
            return int(f[7])
    return None
