"""A UDP endpoint: one bound socket that sends to one configured address.

Replies and telemetry go to the configured remote only; a datagram from any
other address is read but never makes that address a destination.
"""

from __future__ import annotations

import socket


class UdpEndpoint:
    def __init__(self, local: tuple[str, int], remote: tuple[str, int] | None, *, name: str = ""):
        self.name = name or f"{local[0]}:{local[1]}"
        self.remote = remote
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
            out.append((data, addr))
        return out

    def close(self) -> None:
        self.sock.close()
