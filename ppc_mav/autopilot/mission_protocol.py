"""The MAVLink mission protocol, vehicle side, as a sans-I/O state machine.

Follows the MAVLink mission microservice (mavlink.io, "Mission Protocol"):

* **upload**: the ground sends MISSION_COUNT; the vehicle asks for each item
  in order with MISSION_REQUEST_INT and the ground answers MISSION_ITEM_INT
  (MISSION_ITEM, deprecated, is taken the same way); after the last the
  vehicle answers MISSION_ACK ACCEPTED and only then replaces its mission (an
  upload that fails leaves the old one). An item out of sequence is dropped
  and the expected one asked for again; an unanswered request is resent after
  the item timeout (250 ms) up to 5 times, then the upload is abandoned with
  MISSION_ACK OPERATION_CANCELLED. A count of 0 clears the mission.
* **download**: MISSION_REQUEST_LIST -> MISSION_COUNT; each MISSION_REQUEST_INT
  (or MISSION_REQUEST) -> MISSION_ITEM_INT, the current item flagged; the
  ground closes with MISSION_ACK. A request past the end -> MISSION_ACK
  INVALID_SEQUENCE.
* **clear**: MISSION_CLEAR_ALL -> MISSION_ACK ACCEPTED.
* **set current**: MISSION_SET_CURRENT -> MISSION_CURRENT broadcast; an item
  that does not exist is refused (the outer ring says so in a STATUSTEXT, the
  protocol's way: it has no ack).

Mission types: the flight plan is kept; geofence and rally point lists are
answered as empty (a download gets count 0, a clear or a count of 0 is
ACCEPTED) and an upload with items is refused with MISSION_ACK
MAV_MISSION_UNSUPPORTED: this vehicle has no geofence and no rally points, and
says so instead of pretending to store them. (PX4 stores geofences; it does
not support rally points either.)

Items are checked on upload as PX4 does: a command the navigator does not fly
(:data:`~.navigator.SUPPORTED_COMMANDS`) -> MAV_MISSION_UNSUPPORTED; a
position item in a frame that is not global -> MAV_MISSION_UNSUPPORTED_FRAME;
a latitude or longitude out of range -> MAV_MISSION_INVALID_PARAM5_X / 6_Y.

Inputs are pymavlink message objects with ``now`` (s); outputs are pulled
with :meth:`MissionServer.take_outgoing` as pymavlink messages for the outer
ring to encode; state changes as :meth:`MissionServer.take_events`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from .navigator import (
    DO_CHANGE_SPEED,
    GLOBAL_FRAMES,
    MISSION_FRAME,
    NAV_RETURN_TO_LAUNCH,
    RELATIVE_FRAMES,
    SUPPORTED_COMMANDS,
)
from .topics import MissionItem

M = mavlink
ITEM_TIMEOUT_S = 0.25  #: the protocol's recommended item timeout
RETRIES = 5  #: the protocol's recommended maximum
CAPACITY = 500  #: items; more is MAV_MISSION_NO_SPACE
TYPE_MISSION, TYPE_FENCE, TYPE_RALLY, TYPE_ALL = (
    M.MAV_MISSION_TYPE_MISSION,
    M.MAV_MISSION_TYPE_FENCE,
    M.MAV_MISSION_TYPE_RALLY,
    M.MAV_MISSION_TYPE_ALL,
)
#: items whose position fields are a position (others may use them freely): RTL's are all
#: empty in the MAVLink spec, and MAVSDK sends it in MAV_FRAME_MISSION, which PX4 takes
POSITIONAL = frozenset(SUPPORTED_COMMANDS - {DO_CHANGE_SPEED, NAV_RETURN_TO_LAUNCH})


@dataclass(frozen=True, slots=True)
class MissionEvent:
    kind: str  #: "uploaded", "cleared", "current", "refused_current", "upload_failed"
    seq: int = -1
    detail: str = ""


def item_from_message(msg) -> MissionItem:
    """A MissionItem from MISSION_ITEM_INT (lat/lon in 1e-7 deg) or MISSION_ITEM (float degrees)."""
    scaled = msg.get_type() == "MISSION_ITEM_INT"
    frame = int(msg.frame)
    x, y = float(msg.x), float(msg.y)
    if scaled and frame in GLOBAL_FRAMES | RELATIVE_FRAMES:
        x, y = x * 1e-7, y * 1e-7
    return MissionItem(
        seq=int(msg.seq),
        command=int(msg.command),
        frame=frame,
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        lat_deg=x,
        lon_deg=y,
        alt_m=float(msg.z),
        autocontinue=bool(msg.autocontinue),
    )


def check_item(item: MissionItem) -> int | None:
    """The MAV_MISSION_RESULT refusing ``item``, or None when the navigator can fly it."""
    if item.command not in SUPPORTED_COMMANDS:
        return M.MAV_MISSION_UNSUPPORTED
    if item.command in POSITIONAL:
        if item.frame not in GLOBAL_FRAMES | RELATIVE_FRAMES:
            return M.MAV_MISSION_UNSUPPORTED_FRAME
        if not (math.isfinite(item.lat_deg) and -90.0 <= item.lat_deg <= 90.0):
            return M.MAV_MISSION_INVALID_PARAM5_X
        if not (math.isfinite(item.lon_deg) and -180.0 <= item.lon_deg <= 180.0):
            return M.MAV_MISSION_INVALID_PARAM6_Y
        if not math.isfinite(item.alt_m):
            return M.MAV_MISSION_INVALID_PARAM7
    elif item.frame not in GLOBAL_FRAMES | RELATIVE_FRAMES | {MISSION_FRAME}:
        return M.MAV_MISSION_UNSUPPORTED_FRAME
    return None


def message_from_item(item: MissionItem, target_system: int, target_component: int, current: bool):
    scale = 1e7 if item.frame in GLOBAL_FRAMES | RELATIVE_FRAMES else 1.0
    x = round(item.lat_deg * scale) if math.isfinite(item.lat_deg) else 0
    y = round(item.lon_deg * scale) if math.isfinite(item.lon_deg) else 0
    return M.MAVLink_mission_item_int_message(
        target_system,
        target_component,
        item.seq,
        item.frame,
        item.command,
        int(current),
        int(item.autocontinue),
        item.param1,
        item.param2,
        item.param3,
        item.param4,
        x,
        y,
        item.alt_m,
        TYPE_MISSION,
    )


class MissionServer:
    """See the module docstring. ``mission`` is the accepted flight plan."""

    def __init__(self, capacity: int = CAPACITY):
        self.capacity = capacity
        self.mission: list[MissionItem] = []
        self.current = 0
        self.outgoing: list = []
        self.events: list[MissionEvent] = []
        self.counters: dict[str, int] = {}
        self._upload = None  # (partner sys, comp, count, items, next seq, deadline, retries)

    # ---------------------------------------------------------------- plumbing
    def take_outgoing(self) -> list:
        out, self.outgoing = self.outgoing, []
        return out

    def take_events(self) -> list[MissionEvent]:
        out, self.events = self.events, []
        return out

    def _count(self, what: str):
        self.counters[what] = self.counters.get(what, 0) + 1

    def _ack(self, msg, result: int, mission_type: int):
        self.outgoing.append(
            M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type)
        )

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` current (MISSION_SET_CURRENT, or the navigator moving on); broadcasts MISSION_CURRENT."""
        if not 0 <= seq < len(self.mission):
            self.events.append(
                MissionEvent("refused_current", seq, f"no mission item {seq} (the mission has {len(self.mission)})")
            )
            return False
        self.current = seq
        self.outgoing.append(self.mission_current())
        self.events.append(MissionEvent("current", seq))
        return True

    def mission_current(self):
        return M.MAVLink_mission_current_message(self.current, len(self.mission))

    # ---------------------------------------------------------------- input
    def on_message(self, msg, now: float) -> bool:
        """Handle one message; False when it is not a mission-protocol message."""
        kind = msg.get_type()
        handler = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_CLEAR_ALL": self._on_clear,
            "MISSION_SET_CURRENT": self._on_set_current,
            "MISSION_ACK": self._on_ack,
        }.get(kind)
        if handler is None:
            return False
        handler(msg, now)
        return True

    def on_tick(self, now: float) -> None:
        """Resend an unanswered item request; give up after the retries."""
        up = self._upload
        if up is None or now < up["deadline"]:
            return
        if up["retries"] >= RETRIES:
            self._upload = None
            self._count("upload_timeout")
            self.outgoing.append(
                M.MAVLink_mission_ack_message(up["sys"], up["comp"], M.MAV_MISSION_OPERATION_CANCELLED, TYPE_MISSION)
            )
            self.events.append(MissionEvent("upload_failed", up["next"], "no answer to item requests"))
            return
        up["retries"] += 1
        self._request_next(now)

    def _request_next(self, now: float):
        up = self._upload
        self.outgoing.append(M.MAVLink_mission_request_int_message(up["sys"], up["comp"], up["next"], TYPE_MISSION))
        up["deadline"] = now + ITEM_TIMEOUT_S

    def _on_count(self, msg, now):
        mtype = int(getattr(msg, "mission_type", TYPE_MISSION))
        count = int(msg.count)
        if mtype in (TYPE_FENCE, TYPE_RALLY):
            # nothing stored: an empty list is what we have, anything else is refused
            self._ack(msg, M.MAV_MISSION_ACCEPTED if count == 0 else M.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if mtype != TYPE_MISSION:
            self._ack(msg, M.MAV_MISSION_UNSUPPORTED, mtype)
            return
        up = self._upload
        if up is not None and (up["sys"], up["comp"]) != (msg.get_srcSystem(), msg.get_srcComponent()):
            self._ack(msg, M.MAV_MISSION_DENIED, mtype)  # another ground station is uploading
            return
        if count > self.capacity:
            self._upload = None
            self._ack(msg, M.MAV_MISSION_NO_SPACE, mtype)
            return
        if count == 0:
            self._upload = None
            self._clear()
            self._ack(msg, M.MAV_MISSION_ACCEPTED, mtype)
            return
        self._upload = {
            "sys": msg.get_srcSystem(),
            "comp": msg.get_srcComponent(),
            "count": count,
            "items": [],
            "next": 0,
            "deadline": 0.0,
            "retries": 0,
        }
        self._request_next(now)

    def _on_item(self, msg, now):
        up = self._upload
        mtype = int(getattr(msg, "mission_type", TYPE_MISSION))
        if (
            up is None
            or (up["sys"], up["comp"]) != (msg.get_srcSystem(), msg.get_srcComponent())
            or mtype != TYPE_MISSION
        ):
            self._count("item_unexpected")
            return  # not part of an upload from this sender: ignored (its sender will time out)
        if int(msg.seq) != up["next"]:
            self._count("item_out_of_sequence")
            up["retries"] = 0
            self._request_next(now)
            return
        item = item_from_message(msg)
        problem = check_item(item)
        if problem is not None:
            self._upload = None
            self._ack(msg, problem, TYPE_MISSION)
            self.events.append(
                MissionEvent(
                    "upload_failed",
                    item.seq,
                    f"item {item.seq}: command {item.command}, frame {item.frame}: result {problem}",
                )
            )
            return
        up["items"].append(item)
        up["next"] += 1
        up["retries"] = 0
        if up["next"] < up["count"]:
            self._request_next(now)
            return
        self._upload = None
        self.mission = up["items"]
        self.current = 0
        self._ack(msg, M.MAV_MISSION_ACCEPTED, TYPE_MISSION)
        self.events.append(MissionEvent("uploaded", len(self.mission)))

    def _on_request_list(self, msg, now):
        mtype = int(getattr(msg, "mission_type", TYPE_MISSION))
        count = len(self.mission) if mtype == TYPE_MISSION else 0
        if mtype not in (TYPE_MISSION, TYPE_FENCE, TYPE_RALLY):
            self._ack(msg, M.MAV_MISSION_UNSUPPORTED, mtype)
            return
        self.outgoing.append(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), count, mtype))

    def _on_request(self, msg, now):
        mtype = int(getattr(msg, "mission_type", TYPE_MISSION))
        seq = int(msg.seq)
        if mtype != TYPE_MISSION or not 0 <= seq < len(self.mission):
            self._ack(msg, M.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        self.outgoing.append(
            message_from_item(self.mission[seq], msg.get_srcSystem(), msg.get_srcComponent(), seq == self.current)
        )

    def _on_ack(self, msg, now):
        self._count("ack_received")  # the ground closing a download: nothing to undo

    def _on_clear(self, msg, now):
        mtype = int(getattr(msg, "mission_type", TYPE_MISSION))
        if mtype in (TYPE_MISSION, TYPE_ALL):
            self._upload = None
            self._clear()
        self._ack(msg, M.MAV_MISSION_ACCEPTED, mtype)

    def _clear(self):
        self.mission = []
        self.current = 0
        self.events.append(MissionEvent("cleared"))

    def _on_set_current(self, msg, now):
        self.set_current(int(msg.seq))
