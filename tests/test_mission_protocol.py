"""The MAVLink mission protocol, vehicle side, driven through real MAVLink
bytes from a pymavlink ground station, in memory."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot.mission_protocol import ITEM_TIMEOUT_S, RETRIES, MissionServer
from sitl.geo import MapProjection

GCS, VEHICLE = (255, 190), (1, 1)
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


class Link:
    """A ground station and the vehicle's server, joined by bytes."""

    def __init__(self, server=None):
        self.server = server or MissionServer()
        self.gcs = M.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])
        self.veh = M.MAVLink(None, srcSystem=VEHICLE[0], srcComponent=VEHICLE[1])
        self.gcs.robust_parsing = self.veh.robust_parsing = True
        self.now = 0.0

    def send(self, msg, mav=None):
        """Encode on the ground, decode on the vehicle, hand it over; return what the vehicle answers (decoded)."""
        data = msg.pack(mav or self.gcs)
        for m in self.veh.parse_buffer(data) or []:
            assert self.server.on_message(m, self.now)
        return self.answers()

    def answers(self):
        out = []
        for m in self.server.take_outgoing():
            out += self.gcs.parse_buffer(m.pack(self.veh)) or []
        return out

    def tick(self, dt):
        self.now += dt
        self.server.on_tick(self.now)
        return self.answers()


def items(n_points=3):
    proj = MapProjection()
    out = [
        M.MAVLink_mission_item_int_message(*VEHICLE, 0, REL, M.MAV_CMD_NAV_TAKEOFF, 0, 1, 0, 0, 0, math.nan, 0, 0, 2.5)
    ]
    for i in range(1, n_points + 1):
        lat, lon = proj.reproject(5.0 * i, 0.0)
        out.append(
            M.MAVLink_mission_item_int_message(
                *VEHICLE,
                i,
                REL,
                M.MAV_CMD_NAV_WAYPOINT,
                0,
                1,
                0,
                1.0,
                0,
                math.nan,
                round(lat * 1e7),
                round(lon * 1e7),
                2.5,
            )
        )
    out.append(
        M.MAVLink_mission_item_int_message(
            *VEHICLE, len(out), M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, 3.0, -1, 0, 0, 0, 0
        )
    )
    return out


def upload(link, msgs):
    ans = link.send(M.MAVLink_mission_count_message(*VEHICLE, len(msgs), 0))
    while ans and ans[0].get_type() == "MISSION_REQUEST_INT":
        ans = link.send(msgs[ans[0].seq])
    return ans


def test_upload_requests_every_item_in_order_then_acks_and_replaces_the_mission():
    link = Link()
    msgs = items()
    ans = link.send(M.MAVLink_mission_count_message(*VEHICLE, len(msgs), 0))
    seqs = []
    while ans[0].get_type() == "MISSION_REQUEST_INT":
        r = ans[0]
        assert (r.target_system, r.target_component, r.mission_type) == (*GCS, 0)
        seqs.append(r.seq)
        ans = link.send(msgs[r.seq])
    assert seqs == list(range(len(msgs)))
    assert ans[0].get_type() == "MISSION_ACK" and ans[0].type == M.MAV_MISSION_ACCEPTED
    m = link.server.mission
    assert [i.command for i in m] == [M.MAV_CMD_NAV_TAKEOFF] + [M.MAV_CMD_NAV_WAYPOINT] * 3 + [
        M.MAV_CMD_DO_CHANGE_SPEED
    ]
    lat, lon = MapProjection().reproject(10.0, 0.0)
    assert (m[2].lat_deg, m[2].lon_deg, m[2].alt_m, m[2].param2) == pytest.approx((lat, lon, 2.5, 1.0), abs=1e-7)
    assert [e.kind for e in link.server.take_events()] == ["uploaded"]


def test_download_gives_back_what_was_uploaded():
    link = Link()
    msgs = items()
    upload(link, msgs)
    ans = link.send(M.MAVLink_mission_request_list_message(*VEHICLE, 0))
    assert ans[0].get_type() == "MISSION_COUNT" and ans[0].count == len(msgs)
    for seq, sent in enumerate(msgs):
        got = link.send(M.MAVLink_mission_request_int_message(*VEHICLE, seq, 0))[0]
        assert got.get_type() == "MISSION_ITEM_INT"
        assert (got.seq, got.command, got.frame, got.x, got.y) == (sent.seq, sent.command, sent.frame, sent.x, sent.y)
        assert got.current == (seq == 0)
    ack = link.send(M.MAVLink_mission_request_int_message(*VEHICLE, len(msgs), 0))[0]
    assert ack.get_type() == "MISSION_ACK" and ack.type == M.MAV_MISSION_INVALID_SEQUENCE
    assert link.send(M.MAVLink_mission_ack_message(*VEHICLE, M.MAV_MISSION_ACCEPTED, 0)) == []


def test_an_out_of_sequence_item_is_dropped_and_the_expected_one_asked_again():
    link = Link()
    msgs = items()
    link.send(M.MAVLink_mission_count_message(*VEHICLE, len(msgs), 0))
    ans = link.send(msgs[2])
    assert ans[0].get_type() == "MISSION_REQUEST_INT" and ans[0].seq == 0
    assert link.server.counters["item_out_of_sequence"] == 1


def test_an_unanswered_request_is_resent_then_the_upload_abandoned_and_the_old_mission_kept():
    link = Link()
    upload(link, items(1))
    old = list(link.server.mission)
    link.send(M.MAVLink_mission_count_message(*VEHICLE, 3, 0))
    resent = []
    for _ in range(RETRIES):
        ans = link.tick(ITEM_TIMEOUT_S + 1e-6)
        assert ans[0].get_type() == "MISSION_REQUEST_INT" and ans[0].seq == 0
        resent.append(ans[0])
    ans = link.tick(ITEM_TIMEOUT_S + 1e-6)
    assert ans[0].get_type() == "MISSION_ACK" and ans[0].type == M.MAV_MISSION_OPERATION_CANCELLED
    assert link.server.mission == old and not link.server.uploading
    assert link.tick(1.0) == []


@pytest.mark.parametrize(
    "bad,result",
    [
        (
            M.MAVLink_mission_item_int_message(*VEHICLE, 0, REL, M.MAV_CMD_DO_SET_SERVO, 0, 1, 1, 1500, 0, 0, 0, 0, 0),
            M.MAV_MISSION_UNSUPPORTED,
        ),
        (
            M.MAVLink_mission_item_int_message(
                *VEHICLE, 0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 0, 0, 5
            ),
            M.MAV_MISSION_UNSUPPORTED_FRAME,
        ),
        (
            M.MAVLink_mission_item_int_message(
                *VEHICLE, 0, REL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 950000000, 0, 5
            ),
            M.MAV_MISSION_INVALID_PARAM5_X,
        ),
    ],
)
def test_an_item_the_navigator_cannot_fly_is_refused_and_the_old_mission_kept(bad, result):
    link = Link()
    upload(link, items(1))
    old = list(link.server.mission)
    link.send(M.MAVLink_mission_count_message(*VEHICLE, 1, 0))
    ans = link.send(bad)
    assert ans[0].get_type() == "MISSION_ACK" and ans[0].type == result
    assert link.server.mission == old


def test_rtl_in_the_mission_frame_as_mavsdk_sends_it_is_taken():
    """MAVSDK's set_return_to_launch_after_mission(True) ends the upload with
    NAV_RETURN_TO_LAUNCH in MAV_FRAME_MISSION, x = y = z = 0: RTL has no position."""
    link = Link()
    rtl = M.MAVLink_mission_item_int_message(
        *VEHICLE, 5, M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 1, *[math.nan] * 4, 0, 0, 0
    )
    ans = upload(link, items() + [rtl])
    assert ans[0].get_type() == "MISSION_ACK" and ans[0].type == M.MAV_MISSION_ACCEPTED
    assert link.server.mission[-1].command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH


def test_a_second_ground_station_is_denied_during_an_upload():
    link = Link()
    link.send(M.MAVLink_mission_count_message(*VEHICLE, 2, 0))
    other = M.MAVLink(None, srcSystem=254, srcComponent=190)
    ans = link.send(M.MAVLink_mission_count_message(*VEHICLE, 1, 0), mav=other)
    assert ans[0].get_type() == "MISSION_ACK" and ans[0].type == M.MAV_MISSION_DENIED
    assert link.server.uploading


def test_clear_and_count_zero_empty_the_mission():
    link = Link()
    upload(link, items())
    ans = link.send(M.MAVLink_mission_clear_all_message(*VEHICLE, 0))
    assert ans[0].type == M.MAV_MISSION_ACCEPTED and link.server.mission == []
    upload(link, items())
    ans = link.send(M.MAVLink_mission_count_message(*VEHICLE, 0, 0))
    assert ans[0].type == M.MAV_MISSION_ACCEPTED and link.server.mission == []


def test_geofence_and_rally_are_empty_lists_and_uploads_with_items_are_refused():
    link = Link()
    for mtype in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        ans = link.send(M.MAVLink_mission_request_list_message(*VEHICLE, mtype))
        assert ans[0].get_type() == "MISSION_COUNT" and (ans[0].count, ans[0].mission_type) == (0, mtype)
        ans = link.send(M.MAVLink_mission_count_message(*VEHICLE, 3, mtype))
        assert ans[0].get_type() == "MISSION_ACK" and ans[0].type == M.MAV_MISSION_UNSUPPORTED
        assert ans[0].mission_type == mtype
        ans = link.send(M.MAVLink_mission_count_message(*VEHICLE, 0, mtype))
        assert ans[0].type == M.MAV_MISSION_ACCEPTED
        ans = link.send(M.MAVLink_mission_clear_all_message(*VEHICLE, mtype))
        assert ans[0].type == M.MAV_MISSION_ACCEPTED


def test_set_current_broadcasts_mission_current_or_is_refused():
    link = Link()
    upload(link, items())
    link.server.take_events()
    ans = link.send(M.MAVLink_mission_set_current_message(*VEHICLE, 2))
    assert ans[0].get_type() == "MISSION_CURRENT" and (ans[0].seq, ans[0].total) == (2, 5)
    assert link.send(M.MAVLink_mission_set_current_message(*VEHICLE, 9)) == []
    ev = link.server.take_events()
    assert [e.kind for e in ev] == ["current", "refused_current"] and "no mission item 9" in ev[1].detail


def test_deprecated_mission_item_in_float_degrees_is_taken():
    link = Link()
    lat, lon = MapProjection().reproject(3.0, 4.0)
    link.send(M.MAVLink_mission_count_message(*VEHICLE, 1, 0))
    ans = link.send(
        M.MAVLink_mission_item_message(
            *VEHICLE, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, lat, lon, 5.0
        )
    )
    assert ans[0].type == M.MAV_MISSION_ACCEPTED
    assert link.server.mission[0].lat_deg == pytest.approx(lat, abs=1e-6)  # float32 on the wire


def test_non_mission_messages_are_not_taken():
    assert not MissionServer().on_message(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), 0.0)


def test_autopilot_version_claims_mission_int_and_position_targets_but_not_fence_or_rally():
    """MAVSDK's mission upload ends at once with INT_MESSAGES_NOT_SUPPORTED from a
    vehicle whose AUTOPILOT_VERSION does not claim MISSION_INT; this vehicle takes
    MISSION_ITEM_INT and SET_POSITION_TARGET_*, and keeps no geofence or rally points."""
    from ppc_mav.autopilot.telemetry import autopilot_version

    caps = autopilot_version(1).capabilities
    for bit in (
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
        M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
    ):
        assert caps & bit, bit
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE, M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY):
        assert not caps & bit, bit
