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
from .commander import Commander, reject_text
from .mission_protocol import MissionServer
from .params import ParamError, ParamTable, decode_value
from .position_loop import PositionLoop
from .setpoint import IGNORE_ATTITUDE, IGNORE_THRUST, Setpoint, setpoint_from_message
from .telemetry import Schedule
from .topics import NAN, HomePosition, MavlinkLog, PreflightState, TrajectorySetpoint, VehicleLocalPosition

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
    #: the quadrotor's position loop (None on the rig: it cannot translate) and the local position now
    position_loop: PositionLoop | None = None
    local_position: Callable[[], VehicleLocalPosition | None] = lambda: None
    mission: MissionServer | None = None
    #: the last accepted SET_POSITION_TARGET_*, and whether it is newer than the last attitude target
    trajectory_setpoint: TrajectorySetpoint | None = None
    offboard_position: bool = False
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
        result, why = _set_mode(g, int(msg.base_mode), int(msg.custom_mode))
        if why:
            g.say(_severity(result), why)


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
    g.offboard_position = False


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


# SET_POSITION_TARGET_* type_mask bits (common.xml POSITION_TARGET_TYPEMASK)
_IGNORE_POS, _IGNORE_VEL, _IGNORE_ACC = 0b111, 0b111 << 3, 0b111 << 6
_FORCE, _IGNORE_YAW, _IGNORE_YAW_RATE = 512, 1024, 2048
LOCAL_FRAMES = {
    M.MAV_FRAME_LOCAL_NED: (False, False),  # (position relative to the vehicle, vectors rotated by the heading)
    M.MAV_FRAME_LOCAL_OFFSET_NED: (True, False),
    M.MAV_FRAME_BODY_NED: (False, True),
    M.MAV_FRAME_BODY_OFFSET_NED: (True, True),
}
GLOBAL_TARGET_FRAMES = {
    M.MAV_FRAME_GLOBAL_INT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    M.MAV_FRAME_GLOBAL,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
}


def _masked(values, mask: int, bits: int):
    """The three components, NaN where ``mask`` ignores them (bit per axis from ``bits``' lowest)."""
    low = bits & -bits
    return tuple(NAN if mask & (low << i) else float(v) for i, v in enumerate(values))


def _target_common(g: Ground, msg, kind: str):
    """Checks shared by both position targets; the local position, or None (rejected)."""
    if msg.target_system != g.sysid or msg.target_component not in (0, M.MAV_COMP_ID_AUTOPILOT1):
        _reject_setpoint(g, "target", f"setpoint for system {msg.target_system}, not {g.sysid}")
        return None
    if g.position_loop is None:
        _reject_setpoint(g, "no_position", f"{kind} refused: the rig flies attitude only")
        return None
    lpos = g.local_position()
    if lpos is None:
        _reject_setpoint(g, "no_position", f"{kind} refused: no local position")
        return None
    mask = int(msg.type_mask)
    if mask & _FORCE:
        _reject_setpoint(g, "force", f"{kind}: force setpoints are not supported")
        return None
    return lpos


def _accept_trajectory(g: Ground, msg, pos, vel, acc) -> None:
    """The target's yaw and yaw rate (type_mask honoured), then accepted unless
    a value is infinite or nothing is controlled. NaN in a used component is
    "not controlled", as PX4 takes it."""
    mask = int(msg.type_mask)
    yaw = NAN if mask & _IGNORE_YAW else float(msg.yaw)
    yaw_rate = NAN if mask & _IGNORE_YAW_RATE else float(msg.yaw_rate)
    if any(math.isinf(v) for v in (*pos, *vel, *acc, yaw, yaw_rate)):
        return _reject_setpoint(g, "not_finite", "setpoint rejected: infinite value")
    if not any(math.isfinite(v) for v in (*pos, *vel, *acc)):
        return _reject_setpoint(g, "empty", "position target controls nothing (type_mask)")
    t = g.now() or 0.0
    g.commander.setpoint_received(t)
    g.trajectory_setpoint = TrajectorySetpoint(t, pos, vel, acc, yaw, yaw_rate)
    g.offboard_position = True


def _set_position_target_local_ned(g: Ground, link: str, msg) -> None:
    """SET_POSITION_TARGET_LOCAL_NED into a TrajectorySetpoint, type_mask
    honoured (an ignored component is NaN: not controlled). Frames as
    common.xml defines them: LOCAL_NED absolute; LOCAL_OFFSET_NED positions
    relative to the vehicle; BODY_NED velocities and accelerations in the
    body frame; BODY_OFFSET_NED both. The body frame is taken rotated by the
    heading only (PX4 rotates by the whole attitude, and takes neither offset
    frame). Any other frame (BODY_FRD, LOCAL_FRD, LOCAL_FLU, ...) is refused,
    counted and said, as PX4 refuses it."""
    lpos = _target_common(g, msg, "LOCAL_NED target")
    if lpos is None:
        return
    frame = int(msg.coordinate_frame)
    if frame not in LOCAL_FRAMES:
        # PX4's mavlink_receiver takes LOCAL_NED and BODY_NED only: BODY_FRD, LOCAL_FRD,
        # LOCAL_FLU and the rest are dropped with a critical message (its words, in 50 characters)
        return _reject_setpoint(g, "frame", f"SET_POSITION_TARGET_LOCAL_NED frame {frame} unsupported")
    mask = int(msg.type_mask)
    pos = _masked([msg.x, msg.y, msg.z], mask, _IGNORE_POS)
    vel = _masked([msg.vx, msg.vy, msg.vz], mask, _IGNORE_VEL)
    acc = _masked([msg.afx, msg.afy, msg.afz], mask, _IGNORE_ACC)
    relative, rotated = LOCAL_FRAMES[frame]
    yaw_now = lpos.heading_rad
    c, s_ = math.cos(yaw_now), math.sin(yaw_now)
    rot = (lambda v: (c * v[0] - s_ * v[1], s_ * v[0] + c * v[1], v[2])) if rotated else (lambda v: v)
    if relative:
        off = rot(pos)
        pos = tuple(p + o for p, o in zip(lpos.position_ned_m, off))
    _accept_trajectory(g, msg, pos, rot(vel), rot(acc))


def _set_position_target_global_int(g: Ground, link: str, msg) -> None:
    """SET_POSITION_TARGET_GLOBAL_INT: lat/lon (degE7) projected into the local
    frame about its origin, the altitude AMSL (GLOBAL_INT) or above home
    (GLOBAL_RELATIVE_ALT_INT); velocities and accelerations NED."""
    lpos = _target_common(g, msg, "GLOBAL_INT target")
    if lpos is None:
        return
    frame = int(msg.coordinate_frame)
    if frame not in GLOBAL_TARGET_FRAMES:
        return _reject_setpoint(g, "frame", f"global target frame {frame} not supported")
    if not g.preflight().global_position_valid:  # PX4 ignores it without the estimator's global reference
        return _reject_setpoint(g, "no_global", "GLOBAL_INT target: no valid global position")
    mask = int(msg.type_mask)
    nav = g.position_loop.nav
    x = y = z = NAN
    if not mask & 0b11:
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        try:
            x, y = nav.projection.project(lat, lon)
        except ValueError as exc:
            return _reject_setpoint(g, "latlon", f"global target: {exc}"[:50])
    if not mask & 0b100:
        rel = frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT)
        z = (nav.home.position_ned_m[2] if rel else nav.projection.alt0_m) - float(msg.alt)
    vel = _masked([msg.vx, msg.vy, msg.vz], mask, _IGNORE_VEL)
    acc = _masked([msg.afx, msg.afy, msg.afz], mask, _IGNORE_ACC)
    _accept_trajectory(g, msg, (x, y, z), vel, acc)


def _mission_message(g: Ground, link: str, msg) -> None:
    """The mission protocol (MissionServer); its replies go back on the link asked on."""
    if g.mission is None or not for_us(g, msg):
        return
    now = g.now() or 0.0
    g.mission.link = link
    g.mission.on_message(msg, now)
    for reply in g.mission.take_outgoing():
        g.send(link, reply)
    nav = g.position_loop.nav if g.position_loop is not None else None
    for ev in g.mission.take_events():
        if ev.kind in ("uploaded", "cleared") and nav is not None:
            nav.set_mission(g.mission.mission)
        elif ev.kind == "current" and nav is not None and nav.mission:
            nav.set_current(ev.seq)
        elif ev.kind in ("refused_current", "upload_failed"):
            g.warn(f"mission_{ev.kind}", f"mission: {ev.detail}"[:50])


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
    "SET_POSITION_TARGET_LOCAL_NED": _set_position_target_local_ned,
    "SET_POSITION_TARGET_GLOBAL_INT": _set_position_target_global_int,
    **dict.fromkeys(
        (
            "MISSION_COUNT",
            "MISSION_ITEM_INT",
            "MISSION_ITEM",
            "MISSION_REQUEST_LIST",
            "MISSION_REQUEST_INT",
            "MISSION_REQUEST",
            "MISSION_CLEAR_ALL",
            "MISSION_SET_CURRENT",
            "MISSION_ACK",
        ),
        _mission_message,
    ),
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
        g.say(_severity(result), why)
    return result, None


def _severity(result: str) -> int:
    """A mode the state does not allow yet is said as PX4's commander says it (critical)."""
    return M.MAV_SEVERITY_CRITICAL if result == "TEMPORARILY_REJECTED" else M.MAV_SEVERITY_WARNING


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
    """ACCEPTED and the message; FAILED for one this vehicle has but cannot
    say now (HOME_POSITION before home has coordinates, a position stream
    before the estimate is valid); UNSUPPORTED for any other."""
    mid = as_int(p[0], -1)
    reply = g.one_off(mid)
    if reply is not None:
        return "ACCEPTED", reply
    known = mid in g.schedule.defaults or mid == M.MAVLINK_MSG_ID_HOME_POSITION
    return ("FAILED" if known else "UNSUPPORTED"), None


def _one_off_of(mid: int):
    """A command answered by one message: ACCEPTED and the message, FAILED when there is none to give."""

    def handler(g, msg, p):
        reply = g.one_off(mid)
        return ("ACCEPTED" if reply is not None else "FAILED"), reply

    return handler


# ---------------------------------------------------------------------- flight commands
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def _no_position(g: Ground, what: str) -> str | None:
    """Why ``what`` cannot be done: the rig has no position; the quadrotor none yet."""
    if g.position_loop is None:
        return f"{what} refused: the rig flies attitude only"[:50]
    if g.local_position() is None:
        return f"{what} refused: no local position"[:50]
    return None


def _no_global_position(g: Ground, custom: int) -> tuple | None:
    """A command given in global coordinates needs the local frame's place on the Earth
    (PX4: the estimator's global reference): TEMPORARILY_REJECTED until it is valid."""
    if g.preflight().global_position_valid:
        return None
    g.say(M.MAV_SEVERITY_CRITICAL, "No valid global position estimate")
    return _refuse(g, "TEMPORARILY_REJECTED", reject_text(custom))


def _refuse(g: Ground, result: str, why: str):
    g.say(M.MAV_SEVERITY_CRITICAL, why)
    return result, None


def _enter(g: Ground, name: str, what: str):
    """Switch to mode ``name`` for a command, PX4's way: refused -> TEMPORARILY_REJECTED
    (the state may change), the rig -> DENIED (it never will)."""
    why = _no_position(g, what)
    if why is not None:
        return _refuse(g, "DENIED" if g.position_loop is None else "TEMPORARILY_REJECTED", why)
    result, why = _set_mode(g, CUSTOM, modes.MODES[name])
    if result != "ACCEPTED":
        return _refuse(g, "TEMPORARILY_REJECTED", why or f"{what} refused")
    return "ACCEPTED", None


def _global_param(msg, i: int) -> float:
    """param5/6 as degrees from COMMAND_LONG (float) or COMMAND_INT (x, y in degE7); param7 as is."""
    if msg.get_type() == "COMMAND_INT":
        raw = (msg.x, msg.y, msg.z)[i - 5]
        if i < 7:
            return NAN if raw == 2**31 - 1 else raw * 1e-7  # INT32_MAX: not given
        return float(raw)
    return float((msg.param5, msg.param6, msg.param7)[i - 5])


def _relative_alt(msg) -> bool:
    return msg.get_type() == "COMMAND_INT" and int(msg.frame) in (
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    )


def _nav_takeoff(g: Ground, msg, p):
    """NAV_TAKEOFF: AUTO.TAKEOFF to param7 (altitude AMSL; NaN: MIS_TAKEOFF_ALT above home).
    An altitude below MIS_TAKEOFF_ALT above home is raised to it, as PX4's navigator does
    (and says so when it is more than 10 cm below): MAVProxy's ``takeoff 5`` sends 5 m AMSL."""
    why = _no_position(g, "takeoff")
    if why is not None:
        return _refuse(g, "DENIED" if g.position_loop is None else "TEMPORARILY_REJECTED", why)
    loop = g.position_loop
    alt = _global_param(msg, 7)
    above_home = None
    if math.isfinite(alt) and not _relative_alt(msg):
        refused = _no_global_position(g, modes.MODES["AUTO.TAKEOFF"])  # an AMSL altitude
        if refused is not None:
            return refused
    if math.isfinite(alt):
        home = loop.nav.home
        above_home = alt if _relative_alt(msg) else alt - (loop.nav.projection.alt0_m - home.position_ned_m[2])
        minimum = loop.nav.params.takeoff_alt_m
        if above_home < minimum:
            if above_home < minimum - 0.1:
                g.say(M.MAV_SEVERITY_CRITICAL, f"Using minimum takeoff altitude: {minimum:.2f} m")
            above_home = None
    loop.takeoff_alt_m = above_home
    return _enter(g, "AUTO.TAKEOFF", "takeoff")


def _reposition(g: Ground, msg, p):
    """DO_REPOSITION: hold at lat/lon/alt (NaN: where the vehicle is) in
    AUTO.LOITER; param2 bit MAV_DO_REPOSITION_FLAGS_CHANGE_MODE switches to it,
    without it only a vehicle already holding moves; param4 the yaw (NaN: kept)."""
    why = _no_position(g, "reposition")
    if why is not None:
        return _refuse(g, "DENIED" if g.position_loop is None else "TEMPORARILY_REJECTED", why)
    refused = _no_global_position(g, modes.MODES["AUTO.LOITER"])
    if refused is not None:
        return refused
    loop, lpos = g.position_loop, g.local_position()
    nav = loop.nav
    lat, lon, alt = _global_param(msg, 5), _global_param(msg, 6), _global_param(msg, 7)
    x, y, z = lpos.position_ned_m
    if math.isfinite(lat) and math.isfinite(lon):
        try:
            x, y = nav.projection.project(lat, lon)
        except ValueError as exc:
            return _refuse(g, "DENIED", f"reposition: {exc}"[:50])
    if math.isfinite(alt):
        z = (nav.home.position_ned_m[2] if _relative_alt(msg) else nav.projection.alt0_m) - alt
    change_mode = as_int(p[1]) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    hold = modes.MODES["AUTO.LOITER"]
    if not change_mode and g.commander.mode != hold:
        return _refuse(g, "DENIED", "reposition outside HOLD needs the change-mode flag")
    if math.isfinite(p[0]) and p[0] > 0.0:
        nav.cruise_m_s = min(float(p[0]), loop.pos_params.xy_vel_max_m_s)
    yaw = float(p[3]) if math.isfinite(p[3]) else NAN
    if g.commander.mode == hold:
        nav.loiter(lpos, (x, y, z), yaw)
        return "ACCEPTED", None
    loop.reposition = (x, y, z)
    return _enter(g, "AUTO.LOITER", "reposition")


def _mission_start(g: Ground, msg, p):
    """MISSION_START: AUTO.MISSION from item param1 (PX4: and arm)."""
    why = _no_position(g, "mission")
    if why is not None:
        return _refuse(g, "DENIED" if g.position_loop is None else "TEMPORARILY_REJECTED", why)
    nav = g.position_loop.nav
    if not nav.mission:
        return _refuse(g, "DENIED", "mission start refused: no mission uploaded")
    first = as_int(p[0], -1)
    if math.isfinite(p[0]) and 0 <= first < len(nav.mission):
        nav.set_current(first)
        if g.mission is not None:
            g.mission.current = first
    result, reply = _enter(g, "AUTO.MISSION", "mission")
    if result != "ACCEPTED" or g.commander.armed:
        return result, reply
    ok, why = arm(g, True)
    if not ok:
        g.say(M.MAV_SEVERITY_CRITICAL, why)
        return _refuse(g, "TEMPORARILY_REJECTED", reject_text(modes.MODES["AUTO.MISSION"]))
    return "ACCEPTED", None


def _change_speed(g: Ground, msg, p):
    """DO_CHANGE_SPEED: param1 0/1 (air/ground speed) sets the horizontal
    cruise speed of the auto modes to param2 (m/s, at most MPC_XY_VEL_MAX);
    -1 leaves it, -2 restores MPC_XY_CRUISE. Climb and descent speeds
    (param1 2/3) are not changed by this vehicle: DENIED, said why."""
    why = _no_position(g, "change speed")
    if why is not None:
        return _refuse(g, "DENIED" if g.position_loop is None else "TEMPORARILY_REJECTED", why)
    loop = g.position_loop
    kind, speed = as_int(p[0], -1), p[1]
    if kind not in (0, 1):
        return _refuse(g, "DENIED", f"change speed: type {kind} not supported")
    if not math.isfinite(speed) or (speed <= 0.0 and speed not in (-1.0, -2.0)):
        return _refuse(g, "DENIED", f"change speed: {speed:g} m/s is not a speed")
    if speed == -2.0:
        loop.nav.cruise_m_s = loop.nav.params.xy_cruise_m_s
    elif speed > 0.0:
        loop.nav.cruise_m_s = min(float(speed), loop.pos_params.xy_vel_max_m_s)
    return "ACCEPTED", None


def _set_home(g: Ground, msg, p):
    """DO_SET_HOME: param1 = 1 here, else lat/lon/alt (AMSL). The local
    frame's origin does not move; home's place in it does (RTL returns there)."""
    why = _no_position(g, "set home")
    if why is not None:
        return _refuse(g, "DENIED" if g.position_loop is None else "TEMPORARILY_REJECTED", why)
    if not g.preflight().global_position_valid:  # PX4's home needs the global position
        return _refuse(g, "TEMPORARILY_REJECTED", "set home refused: no valid global position")
    loop, lpos = g.position_loop, g.local_position()
    proj = loop.nav.projection
    if as_int(p[0]) == 1:
        x, y, z = lpos.position_ned_m
    else:
        lat, lon, alt = _global_param(msg, 5), _global_param(msg, 6), _global_param(msg, 7)
        if not all(math.isfinite(v) for v in (lat, lon, alt)):
            return _refuse(g, "DENIED", "set home: latitude, longitude and altitude needed")
        try:
            x, y, z = proj.to_local(lat, lon, alt)
        except ValueError as exc:
            return _refuse(g, "DENIED", f"set home: {exc}"[:50])
    lat, lon, alt = proj.to_global((x, y, z))
    home = HomePosition(lat, lon, alt, (x, y, z), lpos.heading_rad)
    loop.nav.home = g.commander.home = home
    return "ACCEPTED", None


COMMANDS: dict[int, Callable] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
    M.MAV_CMD_DO_SET_MODE: _do_set_mode,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: _request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _one_off_of(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
    M.MAV_CMD_GET_HOME_POSITION: _one_off_of(M.MAVLINK_MSG_ID_HOME_POSITION),
    M.MAV_CMD_NAV_TAKEOFF: _nav_takeoff,
    M.MAV_CMD_NAV_LAND: lambda g, msg, p: _enter(g, "AUTO.LAND", "land"),
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda g, msg, p: _enter(g, "AUTO.RTL", "return"),
    M.MAV_CMD_DO_REPOSITION: _reposition,
    M.MAV_CMD_MISSION_START: _mission_start,
    M.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    M.MAV_CMD_DO_SET_HOME: _set_home,
}


def as_int(value: float, default: int = 0) -> int:
    """A command parameter as an integer; NaN (unused, per the spec) and
    absurd values give ``default``."""
    if not math.isfinite(value) or abs(value) > 2**31:
        return default
    return int(value)
