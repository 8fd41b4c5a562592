"""A small synchronous MAVLink ground client for one PX4-style vehicle.

``Vehicle.connect(url)`` listens on a pymavlink URL (``udpin:0.0.0.0:14550``)
until a HEARTBEAT from an autopilot (component 1) arrives, then talks to that
system: commands with COMMAND_ACK and retries, flight modes by PX4 name,
the parameter protocol with PX4's byte-wise INT32 encoding, and attitude
setpoints. Failures are typed exceptions carrying the call and its
arguments (as MAVSDK-Python does), so a caller can tell "no vehicle" from
"denied" from "refused" without parsing text.

Beside another ground station: each UDP port has one listener. Binding a
port that MAVProxy or QGroundControl already holds would (with pymavlink's
SO_REUSEADDR) silently take its traffic, so :meth:`Vehicle.connect` refuses
a port in use (:class:`PortInUse`); use the offboard API port 14540 + i or
a port MAVProxy forwards to (``--out udp:127.0.0.1:14551``).

Everything is synchronous: every wait reads (and keeps track of) whatever
the vehicle sends meanwhile, so the socket never backs up while a caller
streams setpoints or waits for an answer.
"""

from __future__ import annotations

import dataclasses
import errno
import math
import socket
import struct
import time
from collections import deque
from dataclasses import dataclass

from pymavlink import mavutil

from ppc_mav.autopilot import modes
from ppc_mav.autopilot.params import INT32, REAL32, decode_value, encode_value
from ppc_mav.mavlink.wire import FORCE_ARM_MAGIC, IGNORE_THRUST, param_name
from sitl.frames import euler_to_quat

M = mavutil.mavlink

SOURCE_SYSTEM = 255  #: the ground station's system id, as QGroundControl and MAVProxy use
SOURCE_COMPONENT = M.MAV_COMP_ID_MISSIONPLANNER  #: 190, a ground station component
AUTOPILOT_COMPONENT = M.MAV_COMP_ID_AUTOPILOT1

#: the short names people type for some of them (PX4's own, as MAVProxy and QGroundControl show them)
ALIASES = {
    "HOLD": "AUTO.LOITER",
    "MISSION": "AUTO.MISSION",
    "TAKEOFF": "AUTO.TAKEOFF",
    "LAND": "AUTO.LAND",
    "RTL": "AUTO.RTL",
}
#: flight modes by the names people type, as (main, sub) of PX4's custom mode: the vehicle's own table
MODES = {name: modes.decode(custom) for name, custom in modes.MODES.items()}
MODES |= {short: MODES[name] for short, name in ALIASES.items()}

#: MAV_RESULT in words (the numbers are MAVLink's; 6 is CANCELLED in current common.xml)
RESULT_WORDS = {
    M.MAV_RESULT_ACCEPTED: "accepted",
    M.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected",
    M.MAV_RESULT_DENIED: "denied",
    M.MAV_RESULT_UNSUPPORTED: "unsupported",
    M.MAV_RESULT_FAILED: "failed",
    M.MAV_RESULT_IN_PROGRESS: "in progress",
    6: "cancelled",
    7: "accepted only as COMMAND_LONG",
    8: "accepted only as COMMAND_INT",
    9: "unsupported frame",
}

#: SYS_STATUS sensor bits that say the global and the local position are valid (PX4 sets them once they are)
POSITION_SENSORS = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL

#: SET_ATTITUDE_TARGET.type_mask bits (MAVLink ATTITUDE_TARGET_TYPEMASK)
IGNORE_BODY_RATES = 0b111


def ack_text(result: int) -> str:
    """A MAV_RESULT in words: "accepted", "denied", "temporarily rejected", ..."""
    return RESULT_WORDS.get(int(result), f"result {int(result)}")


def command_name(cmd: int) -> str:
    """MAV_CMD_COMPONENT_ARM_DISARM for 400; the number itself when MAVLink has no name for it."""
    entry = M.enums["MAV_CMD"].get(int(cmd))
    return entry.name if entry is not None else str(int(cmd))


# ---------------------------------------------------------------------- failures
GROUND_PORT = 14550  #: the vehicle sends ground-station telemetry to 127.0.0.1:14550 + N


def default_url(instance: int | None) -> str:
    """Where a ground tool listens for instance ``instance`` (PX4 SITL's ground-station port + N)."""
    return f"udpin:0.0.0.0:{GROUND_PORT + (instance or 0)}"


class GcsError(Exception):
    """Anything the vehicle or the link did not do; the message is one line for a person."""


class NoVehicle(GcsError):
    def __init__(self, url: str, timeout_s: float):
        self.url, self.timeout_s = url, timeout_s
        super().__init__(
            f"no vehicle on {url}: no HEARTBEAT from an autopilot (component 1) in {timeout_s:g} s; "
            "start one with 'ppc-mav sitl configs/paper_case1_inverse_law.toml' (instance N sends to "
            "port 14550+N: --instance N here), or point --url at where yours sends"
        )


class PortInUse(GcsError):
    def __init__(self, url: str, holder: str | None = None):
        self.url, self.holder = url, holder
        by = f" by {holder}" if holder else " (another ground station?)"
        super().__init__(
            f"{url}: the port is already in use{by}; connect to a different "
            "one: the offboard API port 14540+N, or a port MAVProxy forwards to with --out"
        )


class UnknownMode(GcsError, ValueError):
    def __init__(self, name: str):
        self.name = name
        super().__init__(f"unknown mode {name!r}: one of {', '.join(MODES)}")


class CommandDenied(GcsError):
    """A COMMAND_ACK whose result is not ACCEPTED: the command, its params (as called) and the result.

    (``params``, not ``args``: ``Exception.args`` is the message.)"""

    def __init__(self, command_name: str, result: int, params: tuple):
        self.command_name, self.result, self.result_name, self.params = command_name, result, ack_text(result), params
        super().__init__(f"{command_name}{_fmt_args(params)}: {self.result_name}")


class CommandTimeout(GcsError):
    def __init__(self, command_name: str, params: tuple, attempts: int, timeout_s: float):
        self.command_name, self.params, self.attempts, self.timeout_s = command_name, params, attempts, timeout_s
        super().__init__(
            f"{command_name}{_fmt_args(params)}: no COMMAND_ACK after {attempts} attempts of {timeout_s:g} s"
        )


class MissionRefused(GcsError):
    """The vehicle ended a mission upload with a MISSION_ACK other than ACCEPTED (``result``, a MAV_MISSION_RESULT)."""

    def __init__(self, result: int, count: int):
        self.result, self.count = result, count
        entry = M.enums["MAV_MISSION_RESULT"].get(int(result))
        self.result_name = entry.name if entry is not None else str(int(result))
        super().__init__(f"mission upload of {count} items: the vehicle answered {self.result_name}")


class MissionTimeout(GcsError):
    def __init__(self, count: int, sent: int, timeout_s: float):
        self.count, self.sent = count, sent
        what = (
            "no MISSION_REQUEST for the first item"
            if sent == 0
            else f"no request nor MISSION_ACK after item {sent - 1}"
        )
        super().__init__(f"mission upload of {count} items: {what} in {timeout_s:g} s")


class NoPosition(GcsError):
    def __init__(self, timeout_s: float, missing: list[str]):
        self.missing = missing
        super().__init__(
            f"no valid position in {timeout_s:g} s: {', '.join(missing)} (PX4 refuses takeoff and missions "
            "until its GNSS check has passed and home is set)"
        )


class ParamError(GcsError):
    """Base of the parameter failures; ``name`` is the parameter."""


class ParamTimeout(ParamError):
    def __init__(self, name: str, attempts: int):
        self.name, self.attempts = name, attempts
        super().__init__(
            f"parameter {name}: no PARAM_VALUE nor PARAM_ERROR after {attempts} requests "
            "(the link lost them, or the vehicle does not answer reads of this name)"
        )


class ParamUnknown(ParamError):
    """The vehicle answered PARAM_ERROR MAV_PARAM_ERROR_DOES_NOT_EXIST: it has no parameter ``name``."""

    def __init__(self, name: str):
        self.name = name
        super().__init__(
            f"parameter {name}: the vehicle has no such parameter (PARAM_ERROR DOES_NOT_EXIST); "
            "'ppc-mav gcs param list' prints them all"
        )


class ParamListIncomplete(ParamError):
    def __init__(self, received: int, count: int | None, timeout_s: float):
        self.name, self.received, self.count = "", received, count
        of = f"{count}" if count is not None else "an unknown number"
        super().__init__(f"parameter list: {received} of {of} parameters in {timeout_s:g} s")


class ParamRefused(ParamError):
    """The vehicle answered a PARAM_SET with a value other than the one set: it kept ``kept``."""

    def __init__(self, name: str, requested, kept, reason: str = ""):
        self.name, self.requested, self.kept, self.reason = name, requested, kept, reason
        why = f" ({reason})" if reason else ""
        super().__init__(
            f"parameter {name}: the vehicle refused {_fmt_value(requested)} and kept {_fmt_value(kept)}{why}"
        )


def _fmt_value(v) -> str:
    return f"{v:.7g}" if isinstance(v, float) else str(v)


def _fmt_args(args) -> str:
    return "(" + ", ".join(_fmt_value(a) for a in args) + ")"


def _port_in_use(url: str) -> bool:
    """For ``udpin:HOST:PORT``: is a socket already bound there? pymavlink binds
    with SO_REUSEADDR, which lets two listeners share a port while only one of
    them gets the datagrams; a probe bind without it fails if anyone is there."""
    if not url.startswith("udpin:"):
        return False
    host, _, port = url[len("udpin:") :].rpartition(":")
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host, int(port)))
        return False
    except ValueError:
        return False  # not HOST:PORT; pymavlink says so when it opens the URL
    except OSError as exc:
        return exc.errno == errno.EADDRINUSE
    finally:
        probe.close()


def _float32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", float(value)))[0]


@dataclass(frozen=True)
class Attitude:
    """The vehicle's last ATTITUDE: Euler angles in rad (MAVLink's, roll and yaw wrapped to +-pi)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    time_boot_ms: int


# ---------------------------------------------------------------------- the vehicle
class Vehicle:
    """One vehicle seen through one pymavlink connection. Use :meth:`connect`."""

    def __init__(self, conn, url: str, heartbeat):
        self.conn = conn
        self.url = url
        self.system_id = heartbeat.get_srcSystem()
        self.component_id = heartbeat.get_srcComponent()
        self.heartbeat = heartbeat
        self.attitude: Attitude | None = None
        self.statustexts: deque[str] = deque(maxlen=50)  #: the vehicle's recent STATUSTEXTs
        self._param_types: dict[str, int] = {}
        self._next_gcs_heartbeat = 0.0
        self.statustexts_received = 0  #: STATUSTEXTs from the vehicle since connect
        self.heartbeats_received = 0  #: HEARTBEATs from the vehicle since connect
        self._stream = None  # (send, period_s, next_t) while a setpoint stream runs

    # -------------------------------------------------------------- connection
    @classmethod
    def connect(cls, url: str, timeout_s: float = 10.0, signing_key: bytes | None = None, waiting=None) -> Vehicle:
        """Listen on ``url`` until an autopilot's HEARTBEAT arrives; :class:`NoVehicle` after ``timeout_s``.

        With ``signing_key`` (32 bytes) everything sent is MAVLink 2 signed, as
        a vehicle that requires signing expects, and frames received unsigned
        or signed with another key are ignored. Signing is switched on once
        the heartbeat is in: pymavlink starts a connection as MAVLink 1 and
        replaces its protocol object at the first MAVLink 2 frame, settings
        and all."""
        if _port_in_use(url):
            from ..ports import holder

            raise PortInUse(url, holder(int(url.rpartition(":")[2])))
        try:
            conn = mavutil.mavlink_connection(
                url, source_system=SOURCE_SYSTEM, source_component=SOURCE_COMPONENT, dialect="common"
            )
        except (OSError, ValueError) as exc:
            raise GcsError(f"cannot open {url}: {exc}") from None
        end = time.monotonic() + timeout_s
        say_at = time.monotonic() + 1.0  # ``waiting(url)`` once after 1 s without a vehicle
        while True:
            left = end - time.monotonic()
            if waiting is not None and say_at is not None and time.monotonic() >= say_at:
                waiting(url, left)
                say_at = None
            if left <= 0:
                conn.close()
                raise NoVehicle(url, timeout_s)
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=min(left, 0.5))
            if (
                hb is not None
                and hb.get_srcComponent() == AUTOPILOT_COMPONENT
                and hb.autopilot != M.MAV_AUTOPILOT_INVALID
            ):
                conn.target_system, conn.target_component = hb.get_srcSystem(), hb.get_srcComponent()
                if signing_key is not None:
                    from ..mavlink.signing import enable_signing

                    if conn.WIRE_PROTOCOL_VERSION != "2.0":
                        conn.close()
                        raise GcsError(f"{url}: the vehicle speaks MAVLink 1, which cannot be signed")
                    enable_signing(conn.mav, signing_key)
                return cls(conn, url, hb)

    def close(self) -> None:
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -------------------------------------------------------------- state from telemetry
    @property
    def armed(self) -> bool:
        return bool(self.heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def custom_mode(self) -> int:
        return int(self.heartbeat.custom_mode)

    @property
    def mode(self) -> str:
        """The flight mode by PX4 name (AUTO.LOITER, OFFBOARD, ...), from the last HEARTBEAT."""
        return (
            "AUTO.MISSION"
            if self.custom_mode == modes.custom_mode(*MODES["AUTO.MISSION"])
            else modes.name(self.custom_mode)
        )

    def _recv(self, deadline: float):
        """The next message from the vehicle, waiting until ``deadline`` (monotonic) at most; None
        when nothing came. Keeps :attr:`heartbeat`, :attr:`attitude` and :attr:`statustexts`."""
        while True:
            now = time.monotonic()
            if now >= self._next_gcs_heartbeat:
                # PX4 counts a ground station as present while its heartbeats arrive
                self._next_gcs_heartbeat = now + 1.0
                self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
            wake = deadline
            if self._stream is not None:
                send, period, next_t = self._stream
                if now >= next_t:
                    send()
                    # on schedule, but never a burst to catch up after a stall
                    next_t = max(next_t + period, now)
                    self._stream = (send, period, next_t)
                wake = min(wake, next_t)
            m = self.conn.recv_match(blocking=False)
            if m is None:
                left = deadline - now
                if left <= 0:
                    return None
                m = self.conn.recv_match(blocking=True, timeout=max(0.0, min(wake - now, 0.5)))
                if m is None:
                    continue
            if m.get_type() == "BAD_DATA" or m.get_srcSystem() != self.system_id:
                continue
            kind = m.get_type()
            if m.get_srcComponent() == self.component_id:
                if kind == "HEARTBEAT":
                    self.heartbeat = m
                    self.heartbeats_received += 1
                elif kind == "ATTITUDE":
                    self.attitude = Attitude(m.roll, m.pitch, m.yaw, m.time_boot_ms)
                elif kind == "STATUSTEXT":
                    self.statustexts.append(m.text)
                    self.statustexts_received += 1
            return m

    def statustexts_since(self, count: int) -> list[str]:
        """The STATUSTEXTs that arrived after the ``count``-th (of :attr:`statustexts_received`)."""
        new = min(self.statustexts_received - count, len(self.statustexts))
        return list(self.statustexts)[len(self.statustexts) - new :] if new > 0 else []

    def poll(self, seconds: float) -> None:
        """Read what the vehicle sends for ``seconds`` (keeps :attr:`attitude`, :attr:`mode`, ... fresh)."""
        deadline = time.monotonic() + seconds
        while self._recv(deadline) is not None:
            pass

    def wait_for(self, kind, cond=lambda m: True, timeout_s: float = 3.0):
        """The next message of type ``kind`` (a name or a list of names) from
        the vehicle satisfying ``cond``, or None after ``timeout_s``."""
        kinds = {kind} if isinstance(kind, str) else set(kind)
        deadline = time.monotonic() + timeout_s
        while (m := self._recv(deadline)) is not None:
            if m.get_type() in kinds and cond(m):
                return m
        return None

    def _drain(self) -> None:
        """Read what is already queued, so that an answer waited for next is a fresh one."""
        self.poll(0.0)

    # -------------------------------------------------------------- commands
    def command(self, cmd: int, *params: float, retries: int = 3, timeout_s: float = 1.0):
        """COMMAND_LONG ``cmd`` with up to 7 params; the COMMAND_ACK.

        MAVLink's command protocol: without an ACK within ``timeout_s`` the
        command is sent again with ``confirmation`` incremented, ``retries``
        times in all; MAV_RESULT_IN_PROGRESS extends the wait.

        Raises:
            CommandDenied: the result is not ACCEPTED.
            CommandTimeout: no ACK after ``retries`` attempts.
        """
        name = command_name(cmd)
        if len(params) > 7:
            raise ValueError(f"{name}: at most 7 parameters, got {len(params)}")
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self._drain()
        for confirmation in range(max(retries, 1)):
            self.conn.mav.command_long_send(self.system_id, self.component_id, cmd, confirmation, *p)
            deadline = time.monotonic() + timeout_s
            while (m := self._recv(deadline)) is not None:
                if (
                    m.get_type() != "COMMAND_ACK"
                    or m.command != cmd
                    or m.get_srcComponent() != self.component_id
                    or m.target_system not in (0, SOURCE_SYSTEM)
                    or m.target_component not in (0, SOURCE_COMPONENT)
                ):
                    continue
                if m.result == M.MAV_RESULT_IN_PROGRESS:
                    deadline = time.monotonic() + timeout_s
                    continue
                if m.result != M.MAV_RESULT_ACCEPTED:
                    raise CommandDenied(name, int(m.result), tuple(params))
                return m
        raise CommandTimeout(name, tuple(params), max(retries, 1), timeout_s)

    def arm(self, force: bool = False):
        """MAV_CMD_COMPONENT_ARM_DISARM(1); ``force`` skips the pre-arm checks (param2 = 21196)."""
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE_ARM_MAGIC if force else 0)

    def disarm(self, force: bool = False):
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_ARM_MAGIC if force else 0)

    def set_mode(self, name: str):
        """MAV_CMD_DO_SET_MODE to a PX4 mode by name (STABILIZED, OFFBOARD, HOLD/AUTO.LOITER,
        MISSION/AUTO.MISSION; any case).

        param1 is the base mode: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, plus
        SAFETY_ARMED while armed (129, as MAVSDK sends); param2/3 PX4's main
        and sub mode. OFFBOARD is accepted only while setpoints stream
        (PX4: at 2 Hz or more, started before the switch).
        """
        key = name.strip().upper()
        if key not in MODES:
            raise UnknownMode(name)
        main, sub = MODES[key]
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        return self.command(M.MAV_CMD_DO_SET_MODE, base, main, sub)

    # -------------------------------------------------------------- parameters
    def _value_of(self, m):
        self._param_types[m.param_id] = int(m.param_type)
        return decode_value(m.param_value, m.param_type)

    def _read(self, name: str, retries: int, timeout_s: float):
        for _ in range(max(retries, 1)):
            self.conn.mav.param_request_read_send(self.system_id, self.component_id, name.encode("ascii"), -1)
            m = self.wait_for(["PARAM_VALUE", "PARAM_ERROR"], lambda m: _param_id(m) == name, timeout_s)
            if m is not None and m.get_type() == "PARAM_ERROR":
                if m.error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST:
                    raise ParamUnknown(name)
                continue
            if m is not None:
                return m
        raise ParamTimeout(name, max(retries, 1))

    def get_param(self, name: str, retries: int = 3, timeout_s: float = 1.0):
        """The value of parameter ``name``: an int for INT32 (byte-wise decoded), else a float."""
        _check_name(name)
        return self._value_of(self._read(name, retries, timeout_s))

    def param_type(self, name: str) -> int:
        """MAV_PARAM_TYPE the vehicle reports for ``name`` (read once, then remembered)."""
        if name not in self._param_types:
            self.get_param(name)
        return self._param_types[name]

    def set_param(self, name: str, value, retries: int = 3, timeout_s: float = 1.0):
        """Set ``name`` to ``value`` in the type the vehicle reports for it; returns the value it now holds.

        Sent until a PARAM_VALUE for ``name`` answers (the parameter protocol
        has no ACK; the answer is the value the vehicle kept).

        Raises:
            ParamRefused: the answer holds another value (``kept``), e.g. out of range.
            ParamTimeout: no answer after ``retries`` sends.
            ValueError: ``value`` is not an integer for an INT32 parameter.
        """
        _check_name(name)
        ptype = self.param_type(name)
        if ptype == INT32:
            if float(value) != int(float(value)):
                raise ValueError(f"parameter {name} is an integer (INT32), got {value!r}")
            value = int(float(value))
        elif ptype == REAL32:
            value = float(value)
        else:
            raise ParamError(f"parameter {name}: type {ptype} is not supported (only INT32 and REAL32)")
        self._drain()
        seen = self.statustexts_received
        wanted = value if ptype == INT32 else _float32(value)
        answer = None
        refused = False
        for _ in range(max(retries, 1)):
            self.conn.mav.param_set_send(
                self.system_id, self.component_id, name.encode("ascii"), encode_value(value, ptype), ptype
            )
            # PARAM_VALUE is the answer; PARAM_ERROR for this name, where the
            # vehicle sends it, is a definite refusal. On a link that reorders,
            # an older PARAM_VALUE can arrive first: a mismatch is only final
            # once retried, or once the vehicle said PARAM_ERROR.
            m = self.wait_for(["PARAM_VALUE", "PARAM_ERROR"], lambda m: _param_id(m) == name, timeout_s)
            if m is None:
                continue
            if m.get_type() == "PARAM_ERROR":
                refused = True
                answer = self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, timeout_s) or answer
                break
            answer = m
            if self._value_of(answer) == wanted:
                break
        if answer is None and not refused:
            raise ParamTimeout(name, max(retries, 1))
        kept = self._value_of(answer) if answer is not None else None
        if refused or kept != wanted:
            # the vehicle says why in a STATUSTEXT sent just before the PARAM_VALUE
            reason = next((t for t in reversed(self.statustexts_since(seen)) if t.startswith(name)), "")
            raise ParamRefused(name, value, kept, reason)
        return kept

    def list_params(self, timeout_s: float = 10.0, gap_s: float = 0.5) -> dict:
        """Every parameter, name -> value (ints for INT32), in the vehicle's index order.

        PARAM_REQUEST_LIST, then PARAM_VALUEs are collected until
        ``param_count`` are in; after a silence of ``gap_s`` the missing
        indices are requested one by one (PARAM_REQUEST_READ by index).

        Raises:
            ParamTimeout: not all arrived within ``timeout_s`` (``name`` says how many).
        """
        self._drain()
        self.conn.mav.param_request_list_send(self.system_id, self.component_id)
        got: dict[int, tuple[str, object]] = {}
        count = None
        end = time.monotonic() + timeout_s
        while count is None or len(got) < count:
            now = time.monotonic()
            if now >= end:
                raise ParamListIncomplete(len(got), count, timeout_s)
            m = self.wait_for("PARAM_VALUE", timeout_s=min(gap_s, end - now))
            if m is not None:
                count = int(m.param_count)
                if 0 <= m.param_index < count:
                    got[int(m.param_index)] = (m.param_id, self._value_of(m))
                continue
            if count is None:
                self.conn.mav.param_request_list_send(self.system_id, self.component_id)
            else:
                for i in sorted(set(range(count)) - set(got)):
                    self.conn.mav.param_request_read_send(self.system_id, self.component_id, b"", i)
        return dict(got[i] for i in sorted(got))

    # -------------------------------------------------------------- position and flight commands
    def wait_position_ok(self, timeout_s: float = 30.0):
        """Wait as a PX4 user does before a takeoff or a mission (MAVSDK's health
        ``is_global_position_ok``, ``is_local_position_ok`` and ``is_home_position_ok``):
        until SYS_STATUS says the GNSS and the horizontal position are present,
        enabled and healthy, and a HOME_POSITION has come. Returns that
        HOME_POSITION; :class:`NoPosition`, naming what is missing, after ``timeout_s``."""
        wanted = POSITION_SENSORS
        ok = False
        home = None
        deadline = time.monotonic() + timeout_s
        while not (ok and home is not None):
            m = self.wait_for(["SYS_STATUS", "HOME_POSITION"], timeout_s=max(0.0, deadline - time.monotonic()))
            if m is None:
                missing = ([] if ok else ["SYS_STATUS: GNSS / horizontal position not yet valid"]) + (
                    [] if home is not None else ["no HOME_POSITION"]
                )
                raise NoPosition(timeout_s, missing)
            if m.get_srcComponent() != self.component_id:
                continue
            if m.get_type() == "HOME_POSITION":
                home = m
            else:
                ok = all(
                    getattr(m, f) & wanted == wanted
                    for f in (
                        "onboard_control_sensors_present",
                        "onboard_control_sensors_enabled",
                        "onboard_control_sensors_health",
                    )
                )
        return home

    def takeoff(self):
        """MAV_CMD_NAV_TAKEOFF with every parameter NaN: to MIS_TAKEOFF_ALT above home, here (PX4's AUTO.TAKEOFF)."""
        return self.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)

    def land(self):
        """MAV_CMD_NAV_LAND, here (PX4's AUTO.LAND)."""
        return self.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def start_mission(self, first: int = 0):
        """MAV_CMD_MISSION_START from item ``first`` (AUTO.MISSION; PX4 also arms)."""
        return self.command(M.MAV_CMD_MISSION_START, first, 0)

    def upload_mission(self, items, timeout_s: float = 2.0, retries: int = 3) -> None:
        """Upload ``items`` (:class:`ppc_mav.autopilot.topics.MissionItem`, ``seq`` 0..n-1
        in order) as the flight plan, by the mission protocol (mavlink.io):
        MISSION_COUNT, then each MISSION_REQUEST_INT (or MISSION_REQUEST) the
        vehicle sends answered with that item as MISSION_ITEM_INT, until its
        MISSION_ACK. The vehicle re-asks for an item it did not get; this side
        resends MISSION_COUNT when no first request comes within ``timeout_s``
        (``retries`` times in all) and gives up when the vehicle falls silent
        mid-upload for ``timeout_s``.

        Raises:
            MissionRefused: the MISSION_ACK is not ACCEPTED (an item the vehicle cannot fly, no space, ...).
            MissionTimeout: no answer.
            ValueError: the items are not numbered 0..n-1 in order.
        """
        from ppc_mav.autopilot.mission_protocol import TYPE_MISSION, message_from_item

        items = list(items)
        if [it.seq for it in items] != list(range(len(items))):
            raise ValueError(f"mission items must be numbered 0..{len(items) - 1} in order")
        count = len(items)
        for_us = self._mission_answer
        self._drain()
        sent = 0  # items sent at least once
        for _ in range(max(retries, 1)):
            self.conn.mav.mission_count_send(self.system_id, self.component_id, count, TYPE_MISSION)
            deadline = time.monotonic() + timeout_s
            while (m := self._recv(deadline)) is not None:
                kind = m.get_type()
                if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and for_us(m) and 0 <= m.seq < count:
                    self.conn.mav.send(message_from_item(items[m.seq], self.system_id, self.component_id, m.seq == 0))
                    sent = max(sent, m.seq + 1)
                    deadline = time.monotonic() + timeout_s
                elif kind == "MISSION_ACK" and for_us(m):
                    if m.type != M.MAV_MISSION_ACCEPTED:
                        raise MissionRefused(int(m.type), count)
                    return
            if sent:
                break  # the vehicle went quiet mid-upload: a new count would restart it, the caller decides
        raise MissionTimeout(count, sent, timeout_s)

    def clear_mission(self, timeout_s: float = 2.0, retries: int = 3) -> None:
        """MISSION_CLEAR_ALL of the flight plan, until the vehicle's MISSION_ACK
        (:class:`MissionRefused` when it is not ACCEPTED, :class:`MissionTimeout` without one)."""
        from ppc_mav.autopilot.mission_protocol import TYPE_MISSION

        self._drain()
        for _ in range(max(retries, 1)):
            self.conn.mav.mission_clear_all_send(self.system_id, self.component_id, TYPE_MISSION)
            m = self.wait_for("MISSION_ACK", self._mission_answer, timeout_s)
            if m is not None:
                if m.type != M.MAV_MISSION_ACCEPTED:
                    raise MissionRefused(int(m.type), 0)
                return
        raise MissionTimeout(0, 0, timeout_s)

    def _mission_answer(self, m) -> bool:
        """A mission-protocol message from this vehicle's autopilot to this ground station, about the flight plan."""
        from ppc_mav.autopilot.mission_protocol import TYPE_MISSION

        return (
            m.get_srcComponent() == self.component_id
            and m.target_system in (0, SOURCE_SYSTEM)
            and m.target_component in (0, SOURCE_COMPONENT)
            and getattr(m, "mission_type", TYPE_MISSION) == TYPE_MISSION
        )

    # -------------------------------------------------------------- setpoints
    def start_stream(self, send, rate_hz: float) -> None:
        """Call ``send()`` (which sends one setpoint) every 1 / ``rate_hz`` s from now on, during every
        wait of this client -- also while a command waits for its ACK, so a mode change does not
        interrupt the stream OFFBOARD depends on. MAVLink's rule: at least 2 Hz."""
        if not (math.isfinite(rate_hz) and rate_hz >= 2.0):
            raise ValueError(f"rate_hz: setpoints must stream at 2 Hz or more to keep OFFBOARD, got {rate_hz!r}")
        self._stream = (send, 1.0 / rate_hz, time.monotonic())

    def stop_stream(self) -> None:
        self._stream = None

    def send_attitude(
        self, roll_rad: float, pitch_rad: float, yaw_rad: float, thrust: float | None = None, body_rates_rad_s=None
    ) -> None:
        """One SET_ATTITUDE_TARGET: the attitude as Euler angles (rad, 3-2-1), thrust normalised [0, 1].

        ``thrust=None`` sets the ignore-thrust bit (the vehicle applies its
        hover thrust); ``body_rates_rad_s`` (FRD, rad/s) are sent when given,
        otherwise ignored (type_mask 7). MAVLink's rule: stream setpoints at
        2 Hz or more, or the vehicle leaves OFFBOARD (PX4's COM_OF_LOSS_T).
        """
        q = [float(v) for v in euler_to_quat(roll_rad, pitch_rad, yaw_rad)]
        mask = 0
        rates = [0.0, 0.0, 0.0]
        if body_rates_rad_s is None:
            mask |= IGNORE_BODY_RATES
        else:
            rates = [float(v) for v in body_rates_rad_s]
            if len(rates) != 3:
                raise ValueError(f"body_rates_rad_s: needs 3 values, got {len(rates)}")
        if thrust is None:
            mask |= IGNORE_THRUST
        elif not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            raise ValueError(f"thrust must be in [0, 1], got {thrust!r}")
        ms = int(time.monotonic() * 1000) & 0xFFFFFFFF
        self.conn.mav.set_attitude_target_send(
            ms, self.system_id, self.component_id, mask, q, *rates, 0.0 if thrust is None else float(thrust)
        )


def load_mission_file(path: str) -> list:
    """The items of a waypoint file in the QGC WPL format (110, 100 or PB 110: what
    MAVProxy's ``wp save`` and QGroundControl's ``.waypoints`` export write), read by
    pymavlink's loader, as :class:`ppc_mav.autopilot.topics.MissionItem` numbered
    0..n-1 in the file's order. Every line is an item, the first too (PX4 keeps home
    apart from the mission). :class:`GcsError`, one line, for a file that cannot be read."""
    from pymavlink import mavwp

    from ppc_mav.autopilot.mission_protocol import item_from_message

    loader = mavwp.MAVWPLoader()
    try:
        loader.load(path)
    except (OSError, UnicodeDecodeError) as exc:
        raise GcsError(f"{path}: cannot read it: {exc.strerror if isinstance(exc, OSError) else exc}") from None
    except (mavwp.MAVWPError, ValueError, IndexError) as exc:
        raise GcsError(f"{path}: not a QGC WPL waypoint file: {exc}") from None
    items = [item_from_message(loader.wp(i)) for i in range(loader.count())]
    return [dataclasses.replace(it, seq=i) for i, it in enumerate(items)]


def _param_id(m) -> str:
    return param_name(m.param_id)


def _check_name(name: str) -> None:
    if not 1 <= len(name) <= 16 or not name.isascii():
        raise ValueError(f"parameter name {name!r}: 1-16 ASCII characters")
