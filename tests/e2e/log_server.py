"""A stand-in vehicle that only serves its log folder over MAVLink (until the
vehicle itself wires :class:`ppc_mav.autopilot.logtransfer.LogServer`).

    python -m tests.e2e.log_server ROOT GROUND_PORT SYSID [--drop-every N] [--writing FILE]

Sends a PX4 HEARTBEAT (component 1) at 1 Hz to 127.0.0.1:GROUND_PORT, answers
the log protocol from there; ``--drop-every N`` loses every N-th LOG_DATA, as
a lossy link would; ``--writing`` names the file its logger has open.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pymavlink import mavutil

from ppc_mav.autopilot.logtransfer import LogServer

M = mavutil.mavlink


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("root")
    ap.add_argument("port", type=int)
    ap.add_argument("sysid", type=int)
    ap.add_argument("--drop-every", type=int, default=0)
    ap.add_argument("--writing")
    args = ap.parse_args()
    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{args.port}", source_system=args.sysid, source_component=1, dialect="common"
    )
    conn.mav.WIRE_PROTOCOL_VERSION = "2.0"
    writing = Path(args.writing) if args.writing else None
    server = LogServer(args.root, writing=lambda: writing)
    next_hb = 0.0
    sent_data = 0
    print("serving", flush=True)
    while True:
        now = time.monotonic()
        if now >= next_hb:
            next_hb = now + 1.0
            conn.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_STANDBY)
        m = conn.recv_match(blocking=not server.busy, timeout=0.05)
        while m is not None:
            if m.get_type() != "BAD_DATA" and getattr(m, "target_system", args.sysid) in (0, args.sysid):
                server.handle(m)
            m = conn.recv_match(blocking=False)
        for out in server.poll():
            if out.get_type() == "LOG_DATA" and out.count:
                sent_data += 1
                if args.drop_every and sent_data % args.drop_every == 0:
                    continue
            conn.mav.send(out)
        if server.busy:
            time.sleep(0.001)  # one burst per millisecond, as the vehicle polls once per 1 kHz step


if __name__ == "__main__":
    main()
