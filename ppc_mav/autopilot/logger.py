"""The onboard logger: the vehicle's flight as a PX4 ULog file, at the control rate.

It takes plain records (time in s on the simulation clock, numpy arrays, the
controller's :class:`~ppc_mav.control.ppc.Diagnostics` as the law returns
them) and writes them as ULog topics (:mod:`ppc_mav.ulog`). Topics and field
names follow PX4's ``msg/*.msg`` where PX4 has the same thing; the paper's
internals are our own topic ``ppc_internals`` (:func:`internals_format`).

=========================  ============================================================
topic                      fields (PX4 names; units SI, quaternions w, x, y, z)
=========================  ============================================================
vehicle_attitude           timestamp, timestamp_sample, q[4] (body FRD to NED)
vehicle_angular_velocity   timestamp, timestamp_sample, xyz[3] (body rates, rad/s)
vehicle_attitude_setpoint  timestamp, roll_body, pitch_body, yaw_body (rad), q_d[4],
                           thrust_body[3] (normalised, z up negative)
actuator_outputs           timestamp, noutputs, output[16] (the mixer's outputs)
vehicle_status             timestamp, armed_time, arming_state (1 disarmed, 2 armed),
                           nav_state (PX4 NAVIGATION_STATE_*), failsafe, system_id,
                           component_id  -- written when any of them changes
ppc_internals              see :func:`internals_format`, every control step
=========================  ============================================================

A vehicle with a position side (the quadrotor; ``position=True``) also logs, each record
the vehicle's modules publish at most every :data:`POSITION_INTERVAL_S` (PX4's logger
intervals):

=========================  ============================================================
vehicle_local_position     x, y, z, vx, vy, vz, ax, ay, az, heading, the four validity
                           flags, xy_global, z_global, ref_lat, ref_lon, ref_alt; 10 Hz
vehicle_global_position    lat, lon (deg), alt (AMSL), lat_lon_valid, alt_valid; 5 Hz
vehicle_gps_position       PX4's sensor_gps: latitude_deg, longitude_deg, altitude_msl_m,
                           fix_type, eph, epv, hdop, vdop, vel_*, cog_rad, satellites_used;
                           each fix, at most 10 Hz
vehicle_air_data           baro_alt_meter, baro_pressure_pa, ambient_temperature; 5 Hz
battery_status             connected, voltage_v, current_a, discharged_mah, remaining,
                           cell_count; 5 Hz
vehicle_land_detected      freefall, ground_contact, maybe_landed, landed; on change
home_position              lat, lon, alt, x, y, z, yaw, valid_*; on change
=========================  ============================================================

Parameters: every parameter at the start of the file ('P', with the defaults
as 'Q'), each change during the flight as a 'P' in the data section (pyulog's
``changed_parameters``). STATUSTEXTs go in as logged strings ('L') with the
MAVLink severity as the syslog level (the two scales are the same).

When logging runs is PX4's ``SDLOG_MODE`` (src/modules/logger/params.c):
-1 never, 0 from arming to disarming (the default; one file per arming), 1
from boot to the first disarming, 2 from boot to shutdown. Files go to
``<root>/YYYY-MM-DD/HH_MM_SS.ulg`` in UTC, as PX4 names them when it has a
clock; two files started in the same wall second (a lockstep flight at a
high speed-up) get ``_1``, ``_2`` ... appended, where PX4 would overwrite.

Writing never waits for the disk: a record is copied into preallocated
per-topic arrays whose rows are the 'D' messages themselves (header and
sample); every :data:`BATCH` steps, ``flush_sim_s`` of simulated or
``flush_interval_s`` of wall time they become bytes, one ``tobytes`` per
topic, and a writer thread moves them to disk (:mod:`ppc_mav.ulog.sink`).
The vehicle's step (:meth:`OnboardLogger.vehicle_step`) is cheaper still: one
float64 row per step, the PX4 topics derived from a block of rows at flush.
When the buffer overflows, samples are dropped and the gap is marked by a
dropout message ('O') with its length in ms.
"""

from __future__ import annotations

import datetime as _dt
import math
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from sitl.frames import course_over_ground, euler_to_quat, euler_to_quat_rows

from ..ulog import encoder as ul
from ..ulog.encoder import Field, Format, UlogEncoder
from ..ulog.sink import UlogFile
from . import modes
from .params import INT32, ParamSpec

#: SDLOG_MODE values, PX4's numbering
DISABLED, ARMED_TO_DISARM, BOOT_TO_DISARM, BOOT_TO_SHUTDOWN = -1, 0, 1, 2

#: SDLOG_MODE for the vehicle's parameter table (PX4's name, values and default)
SDLOG_MODE_SPEC = ParamSpec(
    "SDLOG_MODE",
    INT32,
    ARMED_TO_DISARM,
    DISABLED,
    BOOT_TO_SHUTDOWN,
    "when the onboard ULog is written: -1 never, 0 arming to disarming, 1 boot to disarming, 2 boot to shutdown",
)

#: PX4 vehicle_status.nav_state for the modes this vehicle flies
NAV_STATE = {
    modes.MODES["STABILIZED"]: 15,
    modes.MODES["OFFBOARD"]: 14,
    modes.MODES["AUTO.LOITER"]: 4,
    modes.MODES["AUTO.MISSION"]: 3,
    modes.MODES["ALTCTL"]: 1,
    modes.MODES["POSCTL"]: 2,
    modes.MODES["AUTO.RTL"]: 5,
    modes.MODES["AUTO.TAKEOFF"]: 17,
    modes.MODES["AUTO.LAND"]: 18,
}
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
MAX_OUTPUTS = 16  #: actuator_outputs.output[16] in PX4


def _f(t, name, n=0):
    return Field(t, name, n)


TS = _f("uint64_t", "timestamp")

VEHICLE_ATTITUDE = Format("vehicle_attitude", (TS, _f("uint64_t", "timestamp_sample"), _f("float", "q", 4)))
VEHICLE_ANGULAR_VELOCITY = Format(
    "vehicle_angular_velocity", (TS, _f("uint64_t", "timestamp_sample"), _f("float", "xyz", 3))
)
VEHICLE_ATTITUDE_SETPOINT = Format(
    "vehicle_attitude_setpoint",
    (
        TS,
        _f("float", "roll_body"),
        _f("float", "pitch_body"),
        _f("float", "yaw_body"),
        _f("float", "q_d", 4),
        _f("float", "thrust_body", 3),
    ),
)
ACTUATOR_OUTPUTS = Format("actuator_outputs", (TS, _f("uint32_t", "noutputs"), _f("float", "output", MAX_OUTPUTS)))
VEHICLE_STATUS = Format(
    "vehicle_status",
    (
        TS,
        _f("uint64_t", "armed_time"),
        _f("uint8_t", "arming_state"),
        _f("uint8_t", "nav_state"),
        _f("bool", "failsafe"),
        _f("uint8_t", "system_id"),
        _f("uint8_t", "component_id"),
    ),
)

# The multicopter's position side (PX4 msg/*.msg, the fields this vehicle has, PX4's types).
# Unknown floats are NaN, except where PX4's message says another value (battery: -1).
VEHICLE_LOCAL_POSITION = Format(
    "vehicle_local_position",
    (
        TS,
        _f("uint64_t", "timestamp_sample"),
        _f("bool", "xy_valid"),
        _f("bool", "z_valid"),
        _f("bool", "v_xy_valid"),
        _f("bool", "v_z_valid"),
        *(_f("float", name) for name in ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "heading")),
        _f("bool", "xy_global"),
        _f("bool", "z_global"),
        _f("double", "ref_lat"),
        _f("double", "ref_lon"),
        _f("float", "ref_alt"),
    ),
)
VEHICLE_GLOBAL_POSITION = Format(
    "vehicle_global_position",
    (
        TS,
        _f("uint64_t", "timestamp_sample"),
        _f("double", "lat"),
        _f("double", "lon"),
        _f("float", "alt"),
        _f("bool", "lat_lon_valid"),
        _f("bool", "alt_valid"),
    ),
)
#: PX4's sensor_gps message under the topic name of the fix the vehicle uses (PX4's
#: ``vehicle_gps_position``, which Flight Review reads)
VEHICLE_GPS_POSITION = Format(
    "vehicle_gps_position",
    (
        TS,
        _f("uint64_t", "timestamp_sample"),
        _f("double", "latitude_deg"),
        _f("double", "longitude_deg"),
        _f("double", "altitude_msl_m"),
        _f("float", "s_variance_m_s"),
        _f("uint8_t", "fix_type"),
        *(_f("float", name) for name in ("eph", "epv", "hdop", "vdop")),
        *(_f("float", name) for name in ("vel_m_s", "vel_n_m_s", "vel_e_m_s", "vel_d_m_s", "cog_rad")),
        _f("bool", "vel_ned_valid"),
        _f("uint64_t", "time_utc_usec"),
        _f("uint8_t", "satellites_used"),
    ),
)
VEHICLE_AIR_DATA = Format(
    "vehicle_air_data",
    (
        TS,
        _f("uint64_t", "timestamp_sample"),
        _f("float", "baro_alt_meter"),
        _f("float", "baro_pressure_pa"),
        _f("float", "ambient_temperature"),
    ),
)
BATTERY_STATUS = Format(
    "battery_status",
    (
        TS,
        _f("bool", "connected"),
        *(_f("float", name) for name in ("voltage_v", "current_a", "discharged_mah", "remaining")),
        _f("uint8_t", "cell_count"),
    ),
)
VEHICLE_LAND_DETECTED = Format(
    "vehicle_land_detected",
    (TS, _f("bool", "freefall"), _f("bool", "ground_contact"), _f("bool", "maybe_landed"), _f("bool", "landed")),
)
HOME_POSITION = Format(
    "home_position",
    (
        TS,
        _f("double", "lat"),
        _f("double", "lon"),
        *(_f("float", name) for name in ("alt", "x", "y", "z", "yaw")),
        _f("bool", "valid_alt"),
        _f("bool", "valid_hpos"),
        _f("bool", "valid_lpos"),
    ),
)
POSITION_FORMATS = (
    VEHICLE_LOCAL_POSITION,
    VEHICLE_GLOBAL_POSITION,
    VEHICLE_GPS_POSITION,
    VEHICLE_AIR_DATA,
    BATTERY_STATUS,
    VEHICLE_LAND_DETECTED,
    HOME_POSITION,
)
#: the least time between two samples of a topic, s: PX4's logger defaults
#: (src/modules/logger/logged_topics.cpp); 0: every new record (the land
#: detector and home are written when they change)
POSITION_INTERVAL_S = {
    "vehicle_local_position": 0.1,
    "vehicle_global_position": 0.2,
    "vehicle_gps_position": 0.1,
    "vehicle_air_data": 0.2,
    "battery_status": 0.2,
    "home_position": 0.0,
}
#: how often the vehicle offers its position records (the shortest interval above)
POSITION_POLL_S = 0.1


BATCH = 200  #: control steps kept in memory at most before they become bytes (0.2 s at 1 kHz)
_NAN3 = (math.nan, math.nan, math.nan)
_NAN16 = np.full(MAX_OUTPUTS, math.nan)
_concatenate = np.concatenate


def internals_format(order: int, width: int) -> Format:
    """``ppc_internals`` for a law of ``order`` n and ``width`` m (the attitude law: 2, 3).

    Every field is ``double[m]`` (per axis roll, pitch, yaw) except
    ``timestamp`` (us) and ``active``; doubles, not PX4's usual floats,
    because the analysis recomputes ``e = y - yd`` and ``z1`` from them and a
    float32 attitude would lose the small steady-state error to cancellation.

    ``t_s`` (double) is the time the law was given, s; ``active`` 1 while the
    PPC law flies, 0 while the baseline does (the funnel fields are NaN then);
    ``y``, ``yd``, ``e`` output, reference, error (rad); ``chi_lower``,
    ``chi_upper`` the prescribed bounds (25); ``z1``..``zn`` the transformed
    errors (26); ``x2``..``xn`` the rest of the state the law read (x2: Euler
    rates, rad/s); ``delta_hat1``..``n`` the observer's estimates and
    ``w_norm1``..``n`` the NN weight norms (NaN for a subsystem not
    observed); ``v`` the commanded and ``u`` the applied input; ``gamma`` the
    saturation compensator (61).
    """
    d = "double"
    fields = [
        TS,
        _f(d, "t_s"),
        _f("uint8_t", "active"),
        _f(d, "y", width),
        _f(d, "yd", width),
        _f(d, "e", width),
        _f(d, "chi_lower", width),
        _f(d, "chi_upper", width),
    ]
    fields += [_f(d, f"z{k}", width) for k in range(1, order + 1)]
    fields += [_f(d, f"x{k}", width) for k in range(2, order + 1)]
    fields += [_f(d, f"delta_hat{k}", width) for k in range(1, order + 1)]
    fields += [_f(d, f"w_norm{k}", width) for k in range(1, order + 1)]
    fields += [_f(d, "v", width), _f(d, "u", width), _f(d, "gamma", width)]
    return Format("ppc_internals", tuple(fields))


@dataclass(frozen=True)
class LoggerConfig:
    """Where and when the onboard log is written."""

    root: Path = Path("log")
    """the log folder; files go to ``root/YYYY-MM-DD/HH_MM_SS.ulg`` (PX4: ``<sd>/log``)"""
    mode: int = ARMED_TO_DISARM
    """SDLOG_MODE: -1 never, 0 arming to disarming, 1 boot to disarming, 2 boot to shutdown"""
    flush_interval_s: float = 0.2
    """wall time between hand-overs of the buffer to the kernel: what a kill -9 can lose"""
    flush_sim_s: float = 0.2
    """simulated time between hand-overs too, so a lockstep flight faster than real time
    loses no more than this of simulated time either"""
    max_buffer_bytes: int = 16 * 1024 * 1024
    """beyond this the disk is not keeping up: samples are dropped and a dropout marked"""
    threaded: bool = True
    """a writer thread (the vehicle); False writes on the caller's thread (offline tools)"""

    def __post_init__(self):
        for name in ("flush_interval_s", "flush_sim_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.mode not in (DISABLED, ARMED_TO_DISARM, BOOT_TO_DISARM, BOOT_TO_SHUTDOWN):
            raise ValueError(f"SDLOG_MODE must be -1, 0, 1 or 2, got {self.mode!r}")


@dataclass(frozen=True)
class ControlRecord:
    """What one control step hands the logger (the vehicle's or an offline loop's).

    ``x`` (n, m) the state the law read (x[0] the Euler angles, rad), ``yd``
    (m,) the reference, ``u`` (m,) the applied input, ``diag`` the law's
    Diagnostics or None when the baseline flies. The PX4 topics take ``q``
    (4,) the attitude (derived from x[0] when None), ``body_rates`` (3,)
    rad/s, ``q_d`` (4,) the attitude setpoint (derived from yd when None),
    ``thrust_body`` (3,), ``outputs`` the mixer's outputs; any of these may be
    None and its topic is then skipped for the step.
    """

    t: float
    x: np.ndarray
    yd: np.ndarray
    u: np.ndarray
    diag: object | None = None
    gamma: np.ndarray | None = None
    q: np.ndarray | None = None
    body_rates: np.ndarray | None = None
    q_d: np.ndarray | None = None
    thrust_body: np.ndarray | None = None
    outputs: np.ndarray | None = None


def _version() -> str:
    try:
        return metadata.version("ppc-mav")
    except metadata.PackageNotFoundError:
        return "unknown"


def _us(t: float) -> int:
    return round(t * 1e6)


OPEN_TRIES = 1000  #: names tried for one log before giving up (the ``_1``, ``_2`` ... suffixes)


def log_path(root: Path, utc: _dt.datetime) -> Path:
    """PX4's name for a log started at ``utc``, made unique with ``_1``, ``_2`` ..."""
    folder = Path(root) / utc.strftime("%Y-%m-%d")
    base = utc.strftime("%H_%M_%S")
    path = folder / f"{base}.ulg"
    k = 1
    while path.exists():
        path = folder / f"{base}_{k}.ulg"
        k += 1
    return path


class OnboardLogger:
    """One vehicle's logger. Feed it events and records; it opens and closes files per SDLOG_MODE.

    ``params`` the parameter table's current values (name -> int or float),
    ``defaults`` their defaults, ``info`` extra 'I' values (e.g. the scenario
    name), ``texts`` long texts as multi-part info 'M' (e.g. ``scenario_toml``,
    the configuration that flew, so the log alone says how to fly it again). ``wall_utc`` gives the wall clock for file names and
    ``time_ref_utc`` (injectable for tests).
    """

    def __init__(
        self,
        config: LoggerConfig,
        order: int,
        width: int,
        params: dict,
        defaults: dict | None = None,
        info: dict | None = None,
        system_id: int = 1,
        component_id: int = 1,
        wall_utc=time.time,
        texts: dict | None = None,
        position: bool = False,
    ):
        self.config = config
        self.position = position  #: the vehicle has a position side: its PX4 topics are in the file
        self.order, self.width = order, width
        self.params = dict(params)
        self.defaults = dict(defaults or {})
        self.extra_info = dict(info or {})
        self.texts = dict(texts or {})
        self.system_id, self.component_id = system_id, component_id
        self.wall_utc = wall_utc
        self.internals = internals_format(order, width)
        self._nan_m = np.full(width, math.nan)
        self._nan_nm = np.full(order * width, math.nan)
        self.file: UlogFile | None = None
        self.files: list[Path] = []
        #: why the last log could not be opened (None: it opened, or none was due)
        self.open_error: str | None = None
        self.armed = False
        self.armed_time_us = 0
        self.nav_state = 0
        self.failsafe = False
        self.has_disarmed = False
        self._status_key = None
        self._dropped_since: float | None = None
        self.dropped_samples = 0
        self._next_kick = math.inf
        self._next_wall = math.inf
        self._batch = _Batch({})
        self._steps: _Steps | None = None
        self.t = 0.0
        #: simulation time the vehicle next offers its position records (:meth:`position_records`);
        #: inf while no file is open or the vehicle has no position
        self.position_due = math.inf
        self._last = {}  # topic -> (the record last written, its time)
        self._landed_key = None

    # ------------------------------------------------------------------ lifecycle
    @property
    def logging(self) -> bool:
        return self.file is not None

    def boot(self, t: float) -> None:
        """The vehicle's first state: SDLOG_MODE 1 and 2 start here."""
        self.t = t
        if self.config.mode in (BOOT_TO_DISARM, BOOT_TO_SHUTDOWN):
            self._start(t)

    def arming(self, t: float, armed: bool) -> None:
        """An arming or disarming at ``t``: starts or stops the file per SDLOG_MODE."""
        self.t = t
        if armed and not self.armed:
            self.armed_time_us = _us(t)
        self.armed = armed
        mode = self.config.mode
        if armed and mode == ARMED_TO_DISARM and not self.logging:
            self._start(t)
        self._status(t)
        if not armed:
            if mode == ARMED_TO_DISARM or (mode == BOOT_TO_DISARM and not self.has_disarmed):
                self._stop()
            self.has_disarmed = True

    def vehicle_status(self, t: float, custom_mode: int, failsafe: bool = False) -> None:
        """Mode and failsafe as the vehicle reports them; written when they change."""
        self.t = t
        self.nav_state = NAV_STATE.get(custom_mode, 0)
        self.failsafe = bool(failsafe)
        self._status(t)

    def shutdown(self) -> None:
        self._stop()

    close = shutdown

    # ------------------------------------------------------------------ records
    def control_step(self, rec: ControlRecord) -> None:
        """One control step: ppc_internals and the PX4 topics, at ``rec.t``.

        The step's values are copied into preallocated per-topic arrays; every
        ``BATCH`` steps, ``flush_sim_s`` of simulated or ``flush_interval_s``
        of wall time (whichever comes first) they become ULog bytes in one
        ``tobytes`` per topic: a pack per sample and topic costs three times
        as much on the control thread.
        """
        if self.file is None:
            return
        if self._steps is not None:
            self._steps.move(self._batch)  # the cheaper path's steps first: the file stays in time order
        ts = _us(rec.t)
        self.t = rec.t
        b = self._batch
        n, m = self.order, self.width
        x = np.asarray(rec.x, dtype=float).reshape(n, m)
        yd = np.asarray(rec.yd, dtype=float)
        y = x[0]
        d = rec.diag
        k = b.n["ppc_internals"]
        b.head_ts[k] = ts
        b.head_t[k] = rec.t
        if d is not None:
            b.head_active[k] = 1
            # a new array then one copy: concatenate's out= into the unaligned row is slower
            b.body[k] = np.concatenate(
                (
                    y,
                    yd,
                    y - yd,
                    d.lower,
                    d.upper,
                    d.z.ravel(),
                    x[1:].ravel(),
                    d.delta_hat.ravel(),
                    d.w_norm.ravel(),
                    d.v,
                    rec.u,
                    d.gamma,
                )
            )
        else:
            b.head_active[k] = 0
            nan_m, nan_nm = self._nan_m, self._nan_nm
            b.body[k] = np.concatenate(
                (y, yd, y - yd, nan_m, nan_m, nan_nm, x[1:].ravel(), nan_nm, nan_nm, rec.u, rec.u, nan_m)
            )
        b.n["ppc_internals"] = k + 1
        if m == 3:
            q = rec.q if rec.q is not None else euler_to_quat(*y.tolist())
            b.add("vehicle_attitude", ts, ts, q)
            q_d = rec.q_d if rec.q_d is not None else euler_to_quat(*yd.tolist())
            b.add(
                "vehicle_attitude_setpoint",
                ts,
                yd[0],
                yd[1],
                yd[2],
                q_d,
                _NAN3 if rec.thrust_body is None else rec.thrust_body,
            )
        if rec.body_rates is not None:
            b.add("vehicle_angular_velocity", ts, ts, rec.body_rates)
        if rec.outputs is not None:
            used = min(len(rec.outputs), MAX_OUTPUTS)
            b.add(
                "actuator_outputs",
                ts,
                used,
                rec.outputs[:used] if used == MAX_OUTPUTS else np.concatenate((rec.outputs[:used], _NAN16[used:])),
            )
        if k + 1 >= BATCH or rec.t >= self._next_kick or time.monotonic() >= self._next_wall:
            self._flush_batch(rec.t)

    def vehicle_step(self, t: float, x, yd, u, diag, body_rates, outputs, thrust: float) -> None:
        """The vehicle's control step, as :meth:`control_step` of the same :class:`ControlRecord`
        (q, q_d derived, thrust_body = (0, 0, -thrust)) writes it, byte for byte, but cheaper.

        The step costs one ``np.concatenate`` into a row of a preallocated float64 array
        (:class:`_Steps`; ``x`` an ndarray, the diagnostics' fields too); the derived values (e, quaternions, the float32 casts) are
        computed a block at a time when the block becomes bytes (:meth:`_Steps.move`).
        A step this path cannot take (another width, no body rates or outputs, more than
        :data:`MAX_OUTPUTS` outputs) goes the :meth:`control_step` way.
        """
        if self.file is None:
            return
        s = self._steps
        if s is None or body_rates is None or outputs is None or len(outputs) != s.n_out:
            s = self._steps_for(outputs, body_rates)
            if s is None:
                self.control_step(
                    ControlRecord(
                        t=t,
                        x=x,
                        yd=yd,
                        u=u,
                        diag=diag,
                        body_rates=body_rates,
                        outputs=outputs,
                        thrust_body=np.array((0.0, 0.0, -thrust)),
                    )
                )
                return
        s.add(t, x, yd, u, diag, body_rates, outputs, thrust)
        self.t = t
        if self._batch.n["ppc_internals"] + s.k >= BATCH or t >= self._next_kick or time.monotonic() >= self._next_wall:
            self._flush_batch(t)

    def _steps_for(self, outputs, body_rates):
        """The row buffer for steps with ``len(outputs)`` outputs (None when this path does not fit)."""
        if self.width != 3 or body_rates is None or outputs is None or len(outputs) > MAX_OUTPUTS:
            return None
        if self._steps is not None:
            self._steps.move(self._batch)  # the steps so far keep their place in the file
        self._steps = _Steps(self.order, self.width, len(outputs))
        return self._steps

    def parameter(self, t: float, name: str, value) -> None:
        """A parameter changed (logged while a file is open; the table is kept for the next file)."""
        self.params[name] = value
        if self.file is not None:
            self.t = t
            self._write(ul.parameter(name, value), t)

    def statustext(self, t: float, severity: int, text: str) -> None:
        """A STATUSTEXT (MAV_SEVERITY 0..7) as a logged string."""
        if self.file is not None:
            self._write(ul.logging(int(severity), _us(t), text), t)

    def position_records(self, t: float, local, global_position, gps, air_data, battery, home, origin=None) -> None:
        """The vehicle's position-side records at ``t`` (:mod:`.topics`; any may be None) and
        ``origin``, the local frame's (lat, lon, alt AMSL) once known: each
        one not written yet goes to its PX4 topic, when :data:`POSITION_INTERVAL_S` has passed
        since that topic's last sample. The vehicle calls this when ``t >= position_due``
        (every :data:`POSITION_POLL_S`), so a step costs one comparison."""
        if self.file is None:
            return
        self.position_due = t + POSITION_POLL_S
        nan = math.nan
        if local is not None and self._due("vehicle_local_position", local, local.timestamp_s):
            ts = _us(local.timestamp_s)
            ref = origin
            self._add(
                "vehicle_local_position",
                t,
                ts,
                ts,
                local.xy_valid,
                local.z_valid,
                local.v_xy_valid,
                local.v_z_valid,
                *local.position_ned_m,
                *local.velocity_ned_m_s,
                *local.acceleration_ned_m_s2,
                local.heading_rad,
                ref is not None,
                ref is not None,
                nan if ref is None else ref[0],
                nan if ref is None else ref[1],
                nan if ref is None else ref[2],
            )
        if global_position is not None and self._due(
            "vehicle_global_position", global_position, global_position.timestamp_s
        ):
            g = global_position
            ts = _us(g.timestamp_s)
            self._add("vehicle_global_position", t, ts, ts, g.lat_deg, g.lon_deg, g.alt_m, True, True)
        if gps is not None and self._due("vehicle_gps_position", gps, gps.timestamp_s):
            ts = _us(gps.timestamp_s)
            vn, ve, vd = gps.velocity_ned_m_s
            valid = math.isfinite(vn) and math.isfinite(ve) and math.isfinite(vd)
            speed = math.hypot(vn, ve)
            self._add(
                "vehicle_gps_position",
                t,
                ts,
                ts,
                gps.lat_deg,
                gps.lon_deg,
                gps.alt_m,
                nan,  # HIL_GPS carries no speed accuracy
                gps.fix_type,
                gps.eph_m,
                gps.epv_m,
                gps.hdop,
                gps.vdop,
                speed,
                vn,
                ve,
                vd,
                course_over_ground(vn, ve) if valid else nan,
                valid,
                0,  # the SITL's receiver has no UTC time: PX4's "unavailable"
                gps.satellites_used,
            )
        if air_data is not None and self._due("vehicle_air_data", air_data, air_data.timestamp_s):
            a = air_data
            ts = _us(a.timestamp_s)
            self._add("vehicle_air_data", t, ts, ts, a.baro_alt_m, a.baro_pressure_pa, a.baro_temp_c)
        if battery is not None and self._due("battery_status", battery, battery.timestamp_s):
            b = battery
            self._add(
                "battery_status",
                t,
                _us(b.timestamp_s),
                True,
                b.voltage_v,
                -1.0 if math.isnan(b.current_a) else b.current_a,  # PX4: -1 if unknown
                b.discharged_mah,
                -1.0 if math.isnan(b.remaining) else b.remaining,
                b.cell_count,
            )
        if home is not None and self._due("home_position", home, t):
            self._add(
                "home_position", t, _us(t), home.lat_deg, home.lon_deg, home.alt_m, *home.position_ned_m,
                home.yaw_rad, home.valid, home.valid, home.valid,
            )  # fmt: skip

    def land_detected(self, detected) -> None:
        """The land detector's stages (:class:`~.topics.VehicleLandDetected`); written when they change."""
        if self.file is None:
            return
        d = detected
        key = (d.freefall, d.ground_contact, d.maybe_landed, d.landed)
        if key != self._landed_key:
            self._landed_key = key
            self._add("vehicle_land_detected", d.timestamp_s, _us(d.timestamp_s), *key)

    def _due(self, topic: str, record, t: float) -> bool:
        last = self._last.get(topic)
        if last is not None and (record is last[0] or t - last[1] < POSITION_INTERVAL_S[topic] - 1e-9):
            return False
        self._last[topic] = (record, t)
        return True

    def _add(self, topic: str, t: float, *values) -> None:
        """One sample into the batch of ``topic``, written with the next block of steps."""
        if self._batch.n[topic] >= BATCH:
            self._flush_batch(t)
        self._batch.add(topic, *values)

    # ------------------------------------------------------------------ inside
    def _flush_batch(self, t: float) -> None:
        """The batched samples to the file (before anything else is written, so the file stays in time order)."""
        b = self._batch
        if self._steps is not None:
            self._steps.move(b)
        first_t = float(b.head_t[0]) if b.n.get("ppc_internals") else t
        data = b.take()
        self._next_kick = t + self.config.flush_sim_s
        self._next_wall = time.monotonic() + self.config.flush_interval_s
        if data:
            self._write(data, t, samples=b.last_count, since=first_t)
            self.file.kick()

    def _write(self, data: bytes, t: float, samples: int = 1, since: float | None = None) -> None:
        """Hand ``data`` (``samples`` control steps' worth, the first at ``since``) to the file; when
        the file refuses it, count the samples and mark the gap from ``since`` with a dropout."""
        if samples == 1 and (self._batch.pending or (self._steps is not None and self._steps.k)):
            self._flush_batch(t)
        f = self.file
        if self._dropped_since is not None:
            gap = ul.dropout(round((t - self._dropped_since) * 1000.0))
            if f.write(gap):
                self._dropped_since = None
            else:
                self.dropped_samples += samples
                return
        if not f.write(data):
            self.dropped_samples += samples
            if self._dropped_since is None:
                self._dropped_since = t if since is None else since

    def _status(self, t: float) -> None:
        if self.file is None:
            return
        key = (self.armed, self.nav_state, self.failsafe)
        if key == self._status_key:
            return
        self._status_key = key
        self._write(
            self._enc.data(
                self._ids["vehicle_status"],
                _us(t),
                self.armed_time_us,
                ARMING_STATE_ARMED if self.armed else ARMING_STATE_DISARMED,
                self.nav_state,
                self.failsafe,
                self.system_id,
                self.component_id,
            ),
            t,
        )

    def _start(self, t: float) -> None:
        if self.config.mode == DISABLED or self.file is not None:
            return
        self.open_error = None
        wall = self.wall_utc()
        utc = _dt.datetime.fromtimestamp(wall, tz=_dt.UTC)
        path = log_path(self.config.root, utc)
        enc = UlogEncoder()
        formats = [
            VEHICLE_ATTITUDE,
            VEHICLE_ANGULAR_VELOCITY,
            VEHICLE_ATTITUDE_SETPOINT,
            ACTUATOR_OUTPUTS,
            VEHICLE_STATUS,
            self.internals,
        ]
        if self.position:
            formats += POSITION_FORMATS
        info = {
            "sys_name": "PX4",
            "ver_hw": "PPC_MAV_SITL",
            "ver_sw": f"ppc-mav {_version()}",
            "sys_os_name": "Linux",
            "sys_toolchain": "CPython",
            "time_ref_utc": 0,
            "ppc_order": self.order,
            "ppc_width": self.width,
            "log_start_utc_s": int(wall),
            # PX4's data format 2: sensor_gps positions as degrees and metres in doubles
            # (Flight Review reads latitude_deg/longitude_deg/altitude_msl_m from 2 on)
            "ver_data_format": 2,
        }
        info.update(self.extra_info)
        head = enc.begin(_us(t), formats, info, self.params, self.defaults, multi_info=self.texts)
        ids = {}
        subs = []
        for fmt in formats:
            ids[fmt.name], a = enc.subscribe(fmt.name)
            subs.append(a)
        self._enc, self._ids = enc, ids
        definitions = head + b"".join(subs)
        for _ in range(OPEN_TRIES):
            try:
                self.file = UlogFile(
                    path,
                    flush_interval_s=self.config.flush_interval_s,
                    max_buffer_bytes=self.config.max_buffer_bytes,
                    threaded=self.config.threaded,
                ).open(definitions)
                break
            except FileExistsError:
                # another vehicle logging into the same folder (a swarm, a second pair) took this
                # name between log_path's look and the exclusive create: the next free name
                path = log_path(self.config.root, utc)
            except OSError as exc:  # a folder that cannot be made or written: fly on, unlogged, and say so
                self.open_error = f"logger: cannot open {path}: {exc.strerror or exc}"
                return
        else:
            self.open_error = f"logger: no free log name in {path.parent} after {OPEN_TRIES} tries"
            return
        self.files.append(path)
        self._batch = _Batch({f.name: f for f in formats}, ids)
        self._steps = None
        self._next_kick = t + self.config.flush_sim_s
        self._next_wall = time.monotonic() + self.config.flush_interval_s
        self._status_key = None
        self._last, self._landed_key = {}, None
        self.position_due = t if self.position else math.inf
        self._status(t)

    def _stop(self) -> None:
        self.position_due = math.inf
        if self.file is not None:
            self._flush_batch(self.t)
            self.file.write(ul.sync())
            self.file.close()
            self.file = None


#: a 'D' message's header before the sample (ULog: uint16 msg_size, uint8 'D', uint16 msg_id)
_D_HEADER = [("ulog_msg_size", "<u2"), ("ulog_msg_type", "u1"), ("ulog_msg_id", "<u2")]


class _Batch:
    """Preallocated 'D' messages per topic, header and sample, turned into bytes a block at a time.

    A row's dtype is the whole message as the file holds it (:data:`_D_HEADER`, then the
    format's fields packed, little-endian), its header written once here: a block is
    ``rows[:k].tobytes()``, the same bytes as :meth:`UlogEncoder.data_block` without its copy.
    ``ppc_internals`` is also seen as (header, timestamp, t_s, active, body[...]): its doubles
    are contiguous in the format, so one array assignment fills a step's row.
    """

    def __init__(self, formats: dict, ids: dict | None = None):
        self.formats = formats
        self.rows = {}
        for name, f in formats.items():
            sample = f.dtype
            rows = np.zeros(BATCH, dtype=np.dtype(_D_HEADER + sample.descr))
            assert rows.dtype.itemsize == 5 + sample.itemsize  # packed: no gap anywhere
            rows["ulog_msg_size"] = sample.itemsize + 2  # msg_size counts msg_id, not itself or 'D'
            rows["ulog_msg_type"] = ord("D")
            rows["ulog_msg_id"] = ids[name]
            self.rows[name] = rows
        self.n = dict.fromkeys(formats, 0)
        self.last_count = 0
        internals = formats.get("ppc_internals")
        if internals is not None:
            doubles = sum(f.count for f in internals.fields[3:])
            alt = np.dtype(
                _D_HEADER + [("timestamp", "<u8"), ("t_s", "<f8"), ("active", "u1"), ("body", "<f8", (doubles,))]
            )
            assert alt.itemsize == self.rows["ppc_internals"].dtype.itemsize
            view = self.rows["ppc_internals"].view(alt)
            self.head_ts, self.head_t, self.head_active, self.body = (
                view["timestamp"],
                view["t_s"],
                view["active"],
                view["body"],
            )
        # a field view of a structured array is made once: making it each step costs more than the copy
        self._cols = {name: [self.rows[name][fl.name] for fl in f.fields] for name, f in formats.items()}

    @property
    def pending(self) -> bool:
        return any(self.n.values())

    def add(self, topic: str, *values) -> None:
        k = self.n[topic]
        for col, v in zip(self._cols[topic], values):
            col[k] = v
        self.n[topic] = k + 1

    def take(self) -> bytes:
        out = []
        self.last_count = self.n.get("ppc_internals", 0)
        for topic, k in self.n.items():
            if k:
                out.append(self.rows[topic][:k].tobytes())
                self.n[topic] = 0
        return b"".join(out)


class _Steps:
    """The vehicle's control steps as they come, one float64 row each, moved into the
    :class:`_Batch` topics a block at a time (:meth:`move`).

    A row is ``x (n m), yd, lower, upper, z (n m), delta_hat (n m), w_norm (n m), v, u,
    gamma, body_rates (3), outputs (n_out)``, filled by one ``np.concatenate`` into a row
    view made once; the step's time, whether the law's diagnostics came (``active``) and the
    thrust, plain floats, go to lists. While the baseline flies the funnel fields are NaN
    and ``v`` is ``u``, as :meth:`OnboardLogger.control_step` writes them.
    """

    def __init__(self, order: int, width: int, n_out: int):
        n, m = order, width
        self.n, self.m, self.n_out = n, m, n_out
        self.width_row = n * m + m + 2 * m + 3 * n * m + 3 * m + 3 + n_out
        self.rows = np.empty((BATCH, self.width_row))
        self._row = list(self.rows)  # a view per row, made once: indexing the array each step costs more
        self.k = 0
        self.t: list[float] = []
        self.active: list[float] = []
        self.thrust: list[float] = []
        self._nans = np.full(2 * m + 3 * n * m, math.nan)  # lower, upper, z, delta_hat, w_norm
        self._nan_m = np.full(m, math.nan)

    def add(self, t, x, yd, u, diag, body_rates, outputs, thrust) -> None:
        """One step; ``x`` an ndarray (n, m), the rest as :meth:`OnboardLogger.vehicle_step` takes them."""
        self.t.append(t)
        self.thrust.append(thrust)
        if diag is not None:
            self.active.append(1.0)
            d = diag
            _concatenate(
                (
                    x.ravel(),
                    yd,
                    d.lower,
                    d.upper,
                    d.z.ravel(),
                    d.delta_hat.ravel(),
                    d.w_norm.ravel(),
                    d.v,
                    u,
                    d.gamma,
                    body_rates,
                    outputs,
                ),
                out=self._row[self.k],
            )
        else:
            self.active.append(0.0)
            _concatenate((x.ravel(), yd, self._nans, u, u, self._nan_m, body_rates, outputs), out=self._row[self.k])
        self.k += 1

    def move(self, b: _Batch) -> None:
        """The rows so far into ``b``'s topics (after what they hold), and empty."""
        k = self.k
        if not k:
            return
        n, m = self.n, self.m
        rows = self.rows[:k]
        t = np.array(self.t)
        ts = np.rint(t * 1e6)
        o = 0
        x = rows[:, o : o + n * m]
        o += n * m
        y, yd = x[:, :m], rows[:, o : o + m]
        o += m
        funnel = rows[:, o : o + 2 * m + n * m]  # lower, upper, z
        o += 2 * m + n * m
        rest = rows[:, o : o + 2 * n * m + 3 * m]  # delta_hat, w_norm, v, u, gamma
        o += 2 * n * m + 3 * m
        rates = rows[:, o : o + 3]
        o += 3
        outs = rows[:, o : o + self.n_out]

        j = b.n["ppc_internals"]
        sl = slice(j, j + k)
        b.head_ts[sl] = ts
        b.head_t[sl] = t
        b.head_active[sl] = self.active
        body = b.body[sl]
        c = 0
        for part in (y, yd, y - yd, funnel, x[:, m:], rest):
            w = part.shape[1]
            body[:, c : c + w] = part
            c += w
        b.n["ppc_internals"] = j + k

        def put(topic, *values):
            j = b.n[topic]
            for col, v in zip(b._cols[topic], values):
                col[j : j + k] = v
            b.n[topic] = j + k

        q = euler_to_quat_rows(
            np.concatenate((y, yd))
        )  # the attitude's, then the setpoint's: one pass of the libm calls
        put("vehicle_attitude", ts, ts, q[:k])
        thrust = np.zeros((k, 3))
        thrust[:, 2] = np.negative(self.thrust)
        put("vehicle_attitude_setpoint", ts, yd[:, 0], yd[:, 1], yd[:, 2], q[k:], thrust)
        put("vehicle_angular_velocity", ts, ts, rates)
        padded = np.full((k, MAX_OUTPUTS), math.nan)
        padded[:, : self.n_out] = outs
        put("actuator_outputs", ts, self.n_out, padded)
        self.k = 0
        self.t.clear()
        self.active.clear()
        self.thrust.clear()
