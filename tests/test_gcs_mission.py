"""The ground client's mission upload against the vehicle's own mission protocol
(ppc_mav.autopilot.mission_protocol.MissionServer) over real UDP on loopback:
the client's MISSION_COUNT, the server's requests and the client's items, the
server's MISSION_ACK, with nothing in between but pymavlink's codec.

The judgement of a takeoff-mission-landing flight (ppc_mav.analysis.mission)
is tested here too, on tracks made up to break one claim at a time."""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from ppc_mav.analysis.events import FlightEvents
from ppc_mav.analysis.mission import Track, judge
from ppc_mav.autopilot.mission_protocol import MissionServer
from ppc_mav.autopilot.topics import MissionItem
from ppc_mav.demo import MISSION_MODES, Waypoint, mission_items
from ppc_mav.gcs.client import MissionRefused, Vehicle

HOME = (47.397742, 8.545594)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakeVehicle(threading.Thread):
    """A heartbeat and the vehicle's MissionServer on a UDP socket, sending to the client's port."""

    def __init__(self, client_port: int, drop_first_items: int = 0):
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{client_port}", source_system=1, source_component=1, dialect="common"
        )
        self.conn.mav.WIRE_PROTOCOL_VERSION = "2.0"
        self.server = MissionServer()
        self.drop = drop_first_items  # items from the client ignored, as a lossy link loses them
        self.stop = threading.Event()

    def run(self):
        next_hb = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.2
                self.conn.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_STANDBY)
            m = self.conn.recv_match(blocking=True, timeout=0.02)
            if m is not None and m.get_type().startswith("MISSION"):
                if m.get_type() == "MISSION_ITEM_INT" and self.drop > 0:
                    self.drop -= 1
                else:
                    self.server.on_message(m, now)
            if self.server.uploading:
                self.server.on_tick(time.monotonic())
            for out in self.server.take_outgoing():
                self.conn.mav.send(out)


@pytest.fixture
def vehicle_and_client():
    port = free_port()
    fake = FakeVehicle(port)
    client = None
    try:
        fake.start()
        client = Vehicle.connect(f"udpin:127.0.0.1:{port}", timeout_s=5.0)
        yield fake, client
    finally:
        fake.stop.set()
        fake.join(timeout=2)
        if client is not None:
            client.close()
        fake.conn.close()


SQUARE = [Waypoint(8.0, 0.0, 4.0, 1.0), Waypoint(8.0, 8.0, 4.0, 1.0), Waypoint(0.0, 8.0, 4.0, 1.0)]


def test_an_upload_leaves_the_vehicle_with_the_items_sent(vehicle_and_client):
    fake, client = vehicle_and_client
    items = mission_items(SQUARE, *HOME)
    client.upload_mission(items)
    got = fake.server.mission
    assert [(g.seq, g.command, g.frame, g.param2, g.alt_m) for g in got] == [
        (i.seq, i.command, i.frame, i.param2, i.alt_m) for i in items
    ]
    assert all(abs(g.lat_deg - i.lat_deg) < 1e-7 and abs(g.lon_deg - i.lon_deg) < 1e-7 for g, i in zip(got, items))


def test_a_lost_item_is_asked_for_again_and_the_upload_still_completes(vehicle_and_client):
    fake, client = vehicle_and_client
    fake.drop = 1
    client.upload_mission(mission_items(SQUARE, *HOME))
    assert len(fake.server.mission) == 3 and fake.drop == 0


def test_an_item_the_vehicle_cannot_fly_is_refused_by_name(vehicle_and_client):
    fake, client = vehicle_and_client
    bad = [MissionItem(0, M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, param1=0, param2=1)]
    with pytest.raises(MissionRefused, match="MAV_MISSION_UNSUPPORTED"):
        client.upload_mission(bad)
    assert fake.server.mission == []


def test_items_out_of_order_are_a_value_error_before_anything_is_sent(vehicle_and_client):
    fake, client = vehicle_and_client
    items = mission_items(SQUARE, *HOME)
    with pytest.raises(ValueError, match="numbered"):
        client.upload_mission(items[::-1])


# ---------------------------------------------------------------------- the judgement
def flown_track(items, *, takeoff_to=2.5, skip=None, end_height=0.0, ppc=1.0):
    """A track that climbs to ``takeoff_to``, holds, visits each item's point (not ``skip``), lands."""
    from sitl.geo import MapProjection

    proj = MapProjection(*HOME)
    pts, times = [], []
    t = 10.0

    def at(n, e, h, dt=0.1):
        nonlocal t
        pts.append((n, e, -h))
        times.append(t)
        t += dt

    for k in range(21):
        at(0.0, 0.0, takeoff_to * k / 20)
    t_loiter = t
    for _ in range(10):
        at(0.0, 0.0, takeoff_to)
    t_mission = t
    prev = (0.0, 0.0)
    for item in items:
        n, e = proj.project(item.lat_deg, item.lon_deg)
        if item.seq == skip:
            n, e = n + 3.0, e + 3.0  # a corner cut wide: no point of the path within its radius
        for k in range(1, 11):
            f = k / 10
            at(prev[0] + f * (n - prev[0]), prev[1] + f * (e - prev[1]), item.alt_m)
        prev = (n, e)
    t_land = t
    for k in range(11):
        at(prev[0], prev[1], items[-1].alt_m + (end_height - items[-1].alt_m) * k / 10)
    track = Track(np.array(times), np.array(pts), (HOME[0], HOME[1], 488.0, 0.0, 0.0, 0.0))
    track.reached = [(t_mission + i, it.seq) for i, it in enumerate(items)]
    track.landed_states = [(t, M.MAV_LANDED_STATE_ON_GROUND)]
    track.ppc_active = [1.0] * 50 + [ppc]
    events = FlightEvents(
        modes=[
            (10.0, True, "AUTO.TAKEOFF"),
            (t_loiter, True, "AUTO.LOITER"),
            (t_mission, True, "AUTO.MISSION"),
            (t_land, True, "AUTO.LAND"),
            (t, False, "AUTO.LAND"),
        ]
    )
    return track, events


def verdict(track, events, items):
    return judge(track, events, items, 2.5, 0.8, MISSION_MODES)


def test_a_flight_that_did_all_it_claims_has_no_problem():
    items = mission_items(SQUARE, *HOME)
    v = verdict(*flown_track(items), items)
    assert v.problems == [], v.problems
    assert [w["passed_t_s"] is not None for w in v.waypoints] == [True, True, True]


@pytest.mark.parametrize(
    ("change", "said"),
    [
        ({"takeoff_to": 1.2}, "not at MIS_TAKEOFF_ALT"),
        ({"skip": 1}, "waypoint 1"),
        ({"end_height": 0.5}, "not on the ground"),
        ({"ppc": 0.0}, "PPC law was not engaged throughout"),
    ],
)
def test_each_claim_that_does_not_hold_is_named(change, said):
    items = mission_items(SQUARE, *HOME)
    v = verdict(*flown_track(items, **change), items)
    assert any(said in p for p in v.problems), v.problems


def test_other_modes_and_a_missing_report_are_named():
    items = mission_items(SQUARE, *HOME)
    track, events = flown_track(items)
    events.modes.insert(3, (events.modes[2][0] + 0.5, True, "AUTO.RTL"))
    track.reached = track.reached[:-1]
    v = verdict(track, events, items)
    assert any("instead of AUTO.TAKEOFF -> AUTO.LOITER -> AUTO.MISSION -> AUTO.LAND" in p for p in v.problems)
    assert any("never reported waypoint 2" in p for p in v.problems), v.problems
    assert not math.isnan(v.waypoints[0]["closest_m"])
