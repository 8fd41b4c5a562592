"""Which UDP ports a vehicle instance needs, and who holds one that is taken.

A second ``ppc-mav sitl`` (or a demo while a pair runs) would otherwise fail
deep inside a child process; :func:`clash` finds the clash before anything
starts and says it in one line, with the process holding the port where
Linux tells (``/proc/net/udp`` gives the socket's inode, ``/proc/PID/fd`` the
process that has it open; processes of other users stay unnamed).
"""

from __future__ import annotations

import errno
import os
import socket
from pathlib import Path


def pair_ports(ap_cfg) -> list[tuple[int, str]]:
    """The local UDP ports one autopilot/SITL pair binds, with what each is for
    (``ap_cfg``: the instance's :class:`~ppc_mav.autopilot.config.AutopilotConfig`)."""
    return [
        (ap_cfg.gcs_local_port, "the autopilot's ground-station link"),
        (ap_cfg.api_local_port, "the autopilot's offboard-API link"),
        (ap_cfg.sim_local_port, "the autopilot's SITL link"),
        (ap_cfg.sim_remote_port, "the SITL's link"),
    ]


def in_use(port: int, host: str = "127.0.0.1") -> bool:
    """Is a UDP socket bound to ``port`` (on ``host`` or on all addresses)? A probe bind, without SO_REUSEADDR."""
    for h in (host, "0.0.0.0"):
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind((h, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return True
        finally:
            probe.close()
    return False


def holder(port: int) -> str | None:
    """``"pid 1234 (ppc-mav sim configs/x.toml ...)"`` for the process holding UDP ``port``, or None
    when it cannot be found (not Linux, another user's process)."""
    inodes = set()
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if len(f) > 9 and int(f[1].rsplit(":", 1)[1], 16) == port:
                inodes.add(f[9])
    if not inodes:
        return None
    wanted = {f"socket:[{i}]" for i in inodes}
    for pid in (p for p in os.listdir("/proc") if p.isdigit()):
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
            if any(os.readlink(f"/proc/{pid}/fd/{fd}") in wanted for fd in fds):
                raw = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                cmd = " ".join(a.decode(errors="replace") for a in raw if a)
                if "ppc_mav.cli" in cmd:  # python -m ppc_mav.cli sim ...: show it as the user typed it
                    cmd = "ppc-mav" + cmd.split("ppc_mav.cli", 1)[1]
                return f"pid {pid} ({cmd[:80]})"
        except OSError:
            continue
    return None


def clash(ports_of, instance: int, count: int = 1) -> str | None:
    """One line for the first taken port of instances ``instance .. instance + count - 1``
    (``ports_of(i)``: that instance's ``[(port, what), ...]``), naming its holder and the
    first instance whose ports are all free; None when all are free."""
    for i in range(instance, instance + count):
        for port, what in ports_of(i):
            if in_use(port):
                who = holder(port)
                by = f" by {who}" if who else " (by another process)"
                free = free_instance(ports_of, instance + 1, count)
                hint = f"; stop that, or use --instance {free}" if free is not None else "; stop that"
                return f"UDP port {port} ({what}, instance {i}) is in use{by}{hint}"
    return None


def free_instance(ports_of, start: int, count: int = 1, span: int = 64) -> int | None:
    """The first instance ``i`` in ``start .. start + span - 1`` whose ``count``
    instances ``i .. i + count - 1`` have every port free; None when there is
    none. ``ports_of`` raising ValueError ends the search: an instance past
    the last one a configuration allows (its system id), and all after it."""
    for j in range(start, start + span):
        try:
            ports = [p for k in range(j, j + count) for p, _ in ports_of(k)]
        except ValueError:
            return None
        if not any(in_use(p) for p in ports):
            return j
    return None
