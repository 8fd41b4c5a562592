"""Telemetry: which messages stream, how often, and the controller's internals.

Streams run on the simulation clock: a stream with interval ``T`` is sent at
the first state update at or after its due time, then is due ``T`` later.
SET_MESSAGE_INTERVAL changes an interval at run time (-1 stops a stream, 0
restores the default).

The controller's internals go out as ``DEBUG_FLOAT_ARRAY`` named ``PPC``
(array_id 0), which MAVProxy graphs as ``DEBUG_FLOAT_ARRAY.data[i]``; the
layout is :data:`ppc_mav.mavlink.wire.INTERNALS` (per axis roll, pitch, yaw). A few headline
values also go as ``NAMED_VALUE_FLOAT``: ``PPC_MARGIN`` (min over axes of
1 - |z1|), ``PPC_SAT`` (fraction of channels at the bound), ``PPC_ACTIVE``
(1 while the PPC law flies, 0 when the fallback does), ``PPC_RHO_R/P/Y``.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from ..mavlink.wire import INTERNALS, INTERNALS_SIZE  # noqa: F401 - the layout lives with the wire facts

MSG = {
    "HEARTBEAT": mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    "SYS_STATUS": mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    "EXTENDED_SYS_STATE": mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    "ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
    "ATTITUDE_QUATERNION": mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    "ATTITUDE_TARGET": mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET,
    "LOCAL_POSITION_NED": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "ACTUATOR_OUTPUT_STATUS": mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS,
    "DEBUG_FLOAT_ARRAY": mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY,
    "SYSTEM_TIME": mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
    "NAMED_VALUE_FLOAT": mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
}


def default_intervals(rates, has_position: bool) -> dict[int, float]:
    """{message id: interval s} from the configured rates (0 Hz = off)."""
    by_name = {
        "HEARTBEAT": rates.heartbeat,
        "SYS_STATUS": rates.sys_status,
        "EXTENDED_SYS_STATE": rates.extended_sys_state,
        "ATTITUDE": rates.attitude,
        "ATTITUDE_QUATERNION": rates.attitude_quaternion,
        "ATTITUDE_TARGET": rates.attitude_target,
        "LOCAL_POSITION_NED": rates.local_position_ned if has_position else 0.0,
        "ACTUATOR_OUTPUT_STATUS": rates.actuator_output_status,
        "DEBUG_FLOAT_ARRAY": rates.internals,
        "SYSTEM_TIME": rates.system_time,
        "NAMED_VALUE_FLOAT": rates.headlines,
    }
    return {MSG[k]: (1.0 / hz if hz > 0 else math.inf) for k, hz in by_name.items()}


class Schedule:
    """Due times of the streams on the simulation clock.

    :meth:`take_due` runs every control step and finds nothing due in nearly
    all of them, so the earliest due time of a running stream is kept and
    checked first. Change ``interval`` and ``due`` through :meth:`set_interval`.
    """

    def __init__(self, defaults: dict[int, float]):
        self.defaults = dict(defaults)
        self.interval = dict(defaults)
        self.due = {k: 0.0 for k in defaults}
        self._update_next()

    def _update_next(self) -> None:
        self._next = min((self.due[k] for k, i in self.interval.items() if i != math.inf), default=math.inf)

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics; False for a message we cannot stream."""
        if msg_id not in self.defaults:
            return False
        if interval_us == -1:
            self.interval[msg_id] = math.inf
        elif interval_us == 0:
            self.interval[msg_id] = self.defaults[msg_id]
        elif interval_us > 0:
            self.interval[msg_id] = interval_us * 1e-6
        else:
            return False
        self.due[msg_id] = 0.0
        self._update_next()
        return True

    def take_due(self, t: float) -> list[int]:
        """The streams due at ``t`` (s), each moved on to its next due time."""
        if t + 1e-9 < self._next:
            return []
        out = []
        for k, interval in self.interval.items():
            if interval != math.inf and t + 1e-9 >= self.due[k]:
                out.append(k)
                # Stay on the interval's grid; after a gap, restart from now.
                nxt = self.due[k] + interval
                self.due[k] = nxt if nxt > t else t + interval
        self._update_next()
        return out

    def interval_us(self, msg_id: int) -> float:
        i = self.interval.get(msg_id, math.inf)
        return -1.0 if i == math.inf else i * 1e6


def statustext_chunks(text: str) -> list[bytes]:
    """STATUSTEXT carries 50 characters; longer texts are cut at 50 here
    (ground tools show the first chunk; chunking is optional in the spec)."""
    raw = text.encode("ascii", "replace")
    return [raw[:50]]
