"""The MAVLink receiver (PX4's ``mavlink_receiver.cpp``): one handler per message, one per command.

:data:`MESSAGES` maps a message type to its handler and :data:`COMMANDS` a
MAV_CMD to its handler; :func:`handle` looks the message up, and
:func:`command` answers every COMMAND_LONG/COMMAND_INT with exactly one
COMMAND_ACK, the MAV_RESULT its handler returns (UNSUPPORTED for a command
not in the table), followed by the reply the handler gives, if any.

Handlers act on the modules in :class:`Ground` (the commander, the
parameter table, the telemetry schedule) and answer through its callables;
they never see the vehicle. A bad message is answered (PARAM_ERROR, a
refusal) or counted and warned about, never raised.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as M

from ..mavlink.wire import FORCE_ARM_MAGIC, param_id_bytes, param_name
from . import modes
from .commander import Commander
from .params import ParamError, ParamTable, decode_value
from .setpoint import IGNORE_ATTITUDE, IGNORE_THRUST, Setpoint, setpoint_from_message
from .telemetry import Schedule
from .topics import MavlinkLog, PreflightState

RESULT = {
    k: getattr(M, f"MAV_RESULT_{k}") for k in ("ACCEPTED", "DENIED", "UNSUPPORTED", "FAILED", "TEMPORARILY_REJECTED")
}
PARAM_STREAM_HZ = 500.0  # PARAM_VALUEs per second per link while a whole list is streamed
PARAM_STREAM_BURST = 25  # ... and at most this many at once


@dataclass(eq=False)
class Ground:
    """What the handlers act on, and how they answer. The facade builds one."""

    sysid: int
    mav: object  #: the ground codec's encoder (``*_encode`` methods)
    commander: Commander
    params: ParamTable
    schedule: Schedule
    counters: object  #: a Counter
    send: Callable[[str, object], None]  #: a message to one link
    apply: Callable[[Iterable], str | None]  #: carry out decisions (records); an arming's refusal, if any
    warn: Callable[[str, str], None]  #: (kind, text): a STATUSTEXT warning, rate-limited per kind
    now: Callable[[], float | None]  #: the simulation time, None before the first state
    preflight: Callable[[], PreflightState]
    one_off: Callable[[int], object | None]  #: a message by id for REQUEST_MESSAGE, None if not offered
    #: link -> [index of the next parameter, tokens, wall time of the last refill]: the
    #: PARAM_REQUEST_LIST being answered there (paced by the facade on the wall clock)
    param_lists: dict = field(default_factory=dict)
    setpoint: Setpoint | None = None  #: the last accepted SET_ATTITUDE_TARGET (PX4's offboard topic)
    #: the onboard logs' protocol server (:class:`~.flightlog.FlightLog`: ``request(link, msg)``), None: no logs
    logs: object | None = None

    def say(self, severity: int, text: str) -> None:
        self.apply([MavlinkLog(severity, text)])

    def shed(self, what: str, n: int = 1) -> None:
        """Work a ground link asked for and did not get (a repeated request,
        datagrams beyond the link's budget): counted, and said at most every
        5 s of simulation time."""
        self.counters[f"shed:{what}"] += n
        total = sum(v for k, v in self.counters.items() if k.startswith("shed:"))
        self.warn("shed", f"ground link busy: {total} requests shed", every_s=5.0)


def for_us(g: Ground, msg, comp_field: str | None = "target_component") -> bool:
    target = getattr(msg, "target_system", 0)
    comp = getattr(msg, comp_field, 0) if comp_field else 0
    return target in (0, g.sysid) and comp in (0, M.MAV_COMP_ID_AUTOPILOT1)


def handle(g: Ground, link: str, msg) -> None:
    kind = msg.get_type()
    g.counters[f"rx:{kind}"] += 1
    handler = MESSAGES.get(kind)
    if handler is None:
        g.counters[f"ignored:{kind}"] += 1
        return
    handler(g, link, msg)


# ---------------------------------------------------------------------- messages
def _heartbeat(g: Ground, link: str, msg) -> None:
    if msg.type == M.MAV_TYPE_GCS:
        t = g.now()
        g.apply(g.commander.ground_station_heartbeat(msg.get_srcSystem(), t if t is not None else 0.0))


def _command_message(g: Ground, link: str, msg) -> None:
    if for_us(g, msg):
        command(g, link, msg)


def _set_mode_message(g: Ground, link: str, msg) -> None:
    if msg.target_system in (0, g.sysid):
        _result, why = _set_mode(g, int(msg.base_mode), int(msg.custom_mode))
        if why:
            g.say(M.MAV_SEVERITY_WARNING, why)


def _param_request_list(g: Ground, link: str, msg) -> None:
    if for_us(g, msg):
        if link in g.param_lists:
            # the whole list is on its way to this link's one destination already
            g.shed("PARAM_REQUEST_LIST")
        else:
            g.param_lists[link] = [0, float(PARAM_STREAM_BURST), None]


def _param_request_read(g: Ground, link: str, msg) -> None:
    if not for_us(g, msg):
        return
    params = g.params
    if msg.param_index >= 0:
        if msg.param_index >= len(params):
            g.counters["param_read_rejected"] += 1
            return
        name = params.specs[msg.param_index].name
    else:
        name = param_name(msg.param_id)
        if name not in params.index:
            g.counters["param_read_rejected"] += 1
            # PARAM_ERROR answers a get as a set ("parameter set/get error"): the
            # client can say the name is unknown instead of timing out
            g.send(
                link,
                g.mav.param_error_encode(
                    msg.get_srcSystem(),
                    msg.get_srcComponent(),
                    param_id_bytes(msg.param_id),
                    -1,
                    M.MAV_PARAM_ERROR_DOES_NOT_EXIST,
                ),
            )
            return
    g.send(link, params.value_message(g.mav, name))


def _param_set(g: Ground, link: str, msg) -> None:
    """Set a parameter; always answer. A refused set is answered with the
    unchanged PARAM_VALUE and a PARAM_ERROR saying why; an unknown name
    (no value to send) with PARAM_ERROR alone."""
    if not for_us(g, msg):
        return
    params = g.params
    raw = msg.param_id
    name = param_name(raw)
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    if name not in params.index:
        g.counters["param_set_rejected:unknown"] += 1
        g.warn("param_unknown", f"param {name[:16]!r} unknown")
        g.send(link, g.mav.param_error_encode(*src, param_id_bytes(raw), -1, M.MAV_PARAM_ERROR_DOES_NOT_EXIST))
        return
    spec = params.spec(name)
    error = None
    try:
        if name == "MAV_SYS_ID":
            error = M.MAV_PARAM_ERROR_READ_ONLY
            raise ParamError(f"{name}: read only")
        if msg.param_type != spec.param_type:
            raise ParamError(f"{name}: type {msg.param_type}, the parameter is type {spec.param_type}")
        params.set(name, decode_value(msg.param_value, spec.param_type), param_type=int(msg.param_type))
    except ParamError as exc:
        g.counters["param_set_rejected"] += 1
        g.warn("param_refused", str(exc)[:50])
        g.send(
            link,
            g.mav.param_error_encode(
                *src,
                name.encode("ascii"),
                params.index[name],
                error if error is not None else M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
            ),
        )
    g.send(link, params.value_message(g.mav, name))


def _set_attitude_target(g: Ground, link: str, msg) -> None:
    """Accept a setpoint only if it is for us and makes sense: finite,
    a unit quaternion (within 1e-3, then normalised), thrust in [0, 1].
    Anything else is counted and warned about (at most once a second)."""
    if msg.target_system != g.sysid or msg.target_component not in (0, M.MAV_COMP_ID_AUTOPILOT1):
        return _reject_setpoint(g, "target", f"setpoint for system {msg.target_system}, not {g.sysid}")
    q = [float(v) for v in msg.q]
    values = q + [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust]
    if not all(math.isfinite(v) for v in values):
        return _reject_setpoint(g, "not_finite", "setpoint rejected: NaN or infinite value")
    if not msg.type_mask & IGNORE_ATTITUDE:
        norm = math.sqrt(sum(v * v for v in q))
        if abs(norm - 1.0) > 1e-3:
            return _reject_setpoint(g, "quaternion", f"setpoint rejected: |q| = {norm:.4g}, not 1")
        msg.q = [v / norm for v in q]
    if not msg.type_mask & IGNORE_THRUST and not 0.0 <= msg.thrust <= 1.0:
        return _reject_setpoint(g, "thrust", f"setpoint rejected: thrust {msg.thrust:.4g} outside [0, 1]")
    t = g.now()
    t = t if t is not None else 0.0
    g.commander.setpoint_received(t)
    g.setpoint = setpoint_from_message(msg, t)


def _reject_setpoint(g: Ground, why: str, text: str) -> None:
    g.counters[f"setpoint_rejected:{why}"] += 1
    g.warn(f"setpoint_{why}", text[:50])


def _timesync(g: Ground, link: str, msg) -> None:
    if msg.tc1 == 0:
        now_ns = int(round((g.now() or 0.0) * 1e9))
        g.send(link, g.mav.timesync_encode(now_ns, msg.ts1))


def _ftp_nak(g: Ground, link: str, msg) -> None:
    """MAVFTP is not offered: NAK with 'unknown command' so that MAVProxy
    and QGroundControl fall back to the parameter protocol at once."""
    payload = list(msg.payload)
    reply = [0] * 251
    seq = (payload[0] | payload[1] << 8) + 1  # the client expects its sequence + 1
    reply[0], reply[1] = seq & 0xFF, (seq >> 8) & 0xFF
    reply[2] = payload[2]  # session
    reply[3] = 129  # RspNak
    reply[4] = 1  # size of data
    reply[5] = payload[3]  # the opcode refused
    reply[12] = 9  # MAV_FTP_ERR_UNKNOWNCOMMAND
    g.send(link, g.mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(), reply))


def _log_request(g: Ground, link: str, msg) -> None:
    """The log protocol (LOG_REQUEST_LIST/DATA/END, LOG_ERASE) to the onboard logs' server."""
    if g.logs is not None and for_us(g, msg):
        g.logs.request(link, msg)


def _nothing(g: Ground, link: str, msg) -> None:
    """MAVProxy asks for REQUEST_DATA_STREAM; streams are set by SET_MESSAGE_INTERVAL, as on PX4."""


MESSAGES: dict[str, Callable[[Ground, str, object], None]] = {
    "HEARTBEAT": _heartbeat,
    "COMMAND_LONG": _command_message,
    "COMMAND_INT": _command_message,
    "SET_MODE": _set_mode_message,
    "PARAM_REQUEST_LIST": _param_request_list,
    "PARAM_REQUEST_READ": _param_request_read,
    "PARAM_SET": _param_set,
    "SET_ATTITUDE_TARGET": _set_attitude_target,
    "TIMESYNC": _timesync,
    "FILE_TRANSFER_PROTOCOL": _ftp_nak,
    "REQUEST_DATA_STREAM": _nothing,
    "LOG_REQUEST_LIST": _log_request,
    "LOG_REQUEST_DATA": _log_request,
    "LOG_REQUEST_END": _log_request,
    "LOG_ERASE": _log_request,
}


# ---------------------------------------------------------------------- commands
def command(g: Ground, link: str, msg) -> None:
    """Carry out every command received, copies included, as PX4's
    commander and ArduPilot do. There is no duplicate cache: a copy
    cannot be told from a repeated request (pymavlink's arm and disarm
    helpers send confirmation 0 every time), and answering a repeated
    request from a cache would ACK what was not done. The commands here
    set a target state (armed, a mode, an interval), so a network
    duplicate carried out again changes nothing and its ACCEPTED is
    true."""
    cmd = int(msg.command)
    p = [msg.param1, msg.param2, msg.param3, msg.param4]
    handler = COMMANDS.get(cmd)
    if handler is None:
        g.counters[f"unsupported_command:{cmd}"] += 1
        result, reply = "UNSUPPORTED", None
    else:
        result, reply = handler(g, msg, p)
    g.send(link, g.mav.command_ack_encode(cmd, RESULT[result], 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
    if reply is not None:
        g.send(link, reply)


def _arm_disarm(g: Ground, msg, p):
    # a refused arm is TEMPORARILY_REJECTED, as PX4 answers it: the state may change
    if not math.isfinite(p[0]):
        g.say(M.MAV_SEVERITY_CRITICAL, "arm: param1 is NaN")
        return "DENIED", None
    ok, why = arm(g, p[0] > 0.5, force=as_int(p[1]) == FORCE_ARM_MAGIC)
    if why:
        g.say(M.MAV_SEVERITY_CRITICAL if not ok else M.MAV_SEVERITY_INFO, why)
    return ("ACCEPTED" if ok else "TEMPORARILY_REJECTED"), None


def arm(g: Ground, want: bool, force: bool = False) -> tuple[bool, str]:
    """Arm or disarm through the commander; the facade engages the law (and may refuse)."""
    ok, why, events = g.commander.arm(want, force, g.preflight() if want else None)
    refused = g.apply(events)
    return (False, refused) if refused else (ok, why)


def _do_set_mode(g: Ground, msg, p):
    base, main, sub = as_int(p[0]), as_int(p[1]), as_int(p[2])
    result, why = _set_mode(g, base, modes.custom_mode(main, sub))
    if why:
        g.say(M.MAV_SEVERITY_WARNING, why)
    return result, None


def _set_mode(g: Ground, base_mode: int, custom: int) -> tuple[str, str]:
    result, why, events = g.commander.set_mode(base_mode, custom, g.preflight())
    g.apply(events)
    return result, why


def _set_message_interval(g: Ground, msg, p):
    ok = math.isfinite(p[0]) and math.isfinite(p[1]) and g.schedule.set_interval(as_int(p[0], -1), p[1])
    return ("ACCEPTED" if ok else "DENIED"), None


def _get_message_interval(g: Ground, msg, p):
    mid = as_int(p[0], -1)
    return "ACCEPTED", g.mav.message_interval_encode(mid, int(g.schedule.interval_us(mid)))


def _request_message(g: Ground, msg, p):
    reply = g.one_off(as_int(p[0], -1))
    return ("ACCEPTED" if reply is not None else "UNSUPPORTED"), reply


def _one_off_of(mid: int):
    """A command answered by one message: ACCEPTED and the message."""
    return lambda g, msg, p: ("ACCEPTED", g.one_off(mid))


COMMANDS: dict[int, Callable] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
    M.MAV_CMD_DO_SET_MODE: _do_set_mode,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: _request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _one_off_of(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
    M.MAV_CMD_GET_HOME_POSITION: _one_off_of(M.MAVLINK_MSG_ID_HOME_POSITION),
}


def as_int(value: float, default: int = 0) -> int:
    """A command parameter as an integer; NaN (unused, per the spec) and
    absurd values give ``default``."""
    if not math.isfinite(value) or abs(value) > 2**31:
        return default
    return int(value)
