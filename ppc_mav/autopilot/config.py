"""Configuration of the autopilot process and of the SITL process.

Both are optional tables of a scenario file (``[autopilot]``, ``[sitl]``);
every field has a default, so a paper scenario flies through the pair as it
is. Ports follow PX4 SITL; instance ``i`` adds ``i`` to every port and to the
system id.
"""

from __future__ import annotations

import ipaddress
import math
import re
import socket
from dataclasses import dataclass, field
from typing import Literal

from sitl.dynamics.quadrotor import QuadrotorParams
from sitl.geo import PX4_HOME_ALT_M, MapProjection
from sitl.gnss import BaroParams, GnssParams


def _positive(name, value):
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name}: must be > 0, got {value!r}")


def _at_most(name, value, high, unit=""):
    """``value`` in (0, high] (or [0, high] for a rate where 0 means off: checked before)."""
    if not value <= high:
        raise ValueError(f"{name}: must be at most {high:g}{unit}, got {value!r}")


def _host(name, value):
    """An IPv4 address, or a host name this machine resolves (at load: a typo is an error, not silence)."""
    if not value:
        raise ValueError(f"{name}: must not be empty")
    if re.fullmatch(r"[0-9.]+", value):
        try:
            ipaddress.IPv4Address(value)
        except ValueError:
            raise ValueError(f"{name}: not an IPv4 address: {value!r}") from None
        return
    try:
        socket.getaddrinfo(value, None, socket.AF_INET, socket.SOCK_DGRAM)
    except (OSError, UnicodeError):
        raise ValueError(f"{name}: not an IPv4 address or a host name this machine resolves: {value!r}") from None


def _port(name, value):
    if not 1 <= value <= 65535:
        raise ValueError(f"{name}: must be a UDP port 1-65535, got {value!r}")


#: the largest vehicle system id (the ids above it are left to ground stations: MAVProxy and QGroundControl are 255)
MAX_SYSTEM_ID = 250
MAX_STREAM_HZ = 10000.0  # no stream faster than the fastest control rate


@dataclass(frozen=True)
class TelemetryRates:
    """Default stream rates (Hz), changeable at run time by SET_MESSAGE_INTERVAL."""

    heartbeat: float = field(default=1.0, metadata={"doc": "HEARTBEAT, as PX4 and the MAVLink spec (1 Hz)"})
    sys_status: float = 1.0
    extended_sys_state: float = 1.0
    attitude: float = field(
        default=50.0, metadata={"doc": "ATTITUDE (PX4 SITL streams 100-250 Hz on the onboard link)"}
    )
    attitude_quaternion: float = 50.0
    attitude_target: float = 10.0
    local_position_ned: float = field(
        default=30.0, metadata={"doc": "LOCAL_POSITION_NED, once the horizontal position is valid (PX4 onboard: 30 Hz)"}
    )
    global_position_int: float = field(
        default=5.0, metadata={"doc": "GLOBAL_POSITION_INT, once the global position is valid (PX4 normal link: 5 Hz)"}
    )
    gps_raw_int: float = field(default=1.0, metadata={"doc": "GPS_RAW_INT, with a GNSS (PX4 normal link: 1 Hz)"})
    home_position: float = field(default=0.5, metadata={"doc": "HOME_POSITION, once home is set (PX4: 0.5 Hz)"})
    battery_status: float = field(default=0.5, metadata={"doc": "BATTERY_STATUS (PX4: 0.5 Hz)"})
    vfr_hud: float = field(default=4.0, metadata={"doc": "VFR_HUD (PX4 normal link: 4 Hz)"})
    altitude: float = field(default=1.0, metadata={"doc": "ALTITUDE (PX4 normal link: 1 Hz)"})
    actuator_output_status: float = 10.0
    internals: float = field(default=50.0, metadata={"doc": "DEBUG_FLOAT_ARRAY 'PPC'"})
    headlines: float = field(default=10.0, metadata={"doc": "the NAMED_VALUE_FLOAT headline values"})
    system_time: float = 1.0

    def __post_init__(self):
        for f in self.__dataclass_fields__:
            v = getattr(self, f)
            if not (math.isfinite(v) and 0.0 <= v <= MAX_STREAM_HZ):
                raise ValueError(f"{f}: must be in [0, {MAX_STREAM_HZ:g}] Hz (0 = off), got {v!r}")


@dataclass(frozen=True)
class AutopilotConfig:
    """[autopilot]"""

    system_id: int = field(default=1, metadata={"doc": "MAVLink system id of instance 0 (PX4 MAV_SYS_ID)"})
    gcs_local_port: int = field(
        default=18570, metadata={"doc": "local port of the ground-station link (PX4 SITL: 18570)"}
    )
    gcs_remote_port: int = field(
        default=14550, metadata={"doc": "telemetry to 127.0.0.1:14550 (QGroundControl, MAVProxy)"}
    )
    api_local_port: int = field(
        default=14580, metadata={"doc": "local port of the offboard-API link (PX4 SITL: 14580)"}
    )
    api_remote_port: int = field(default=14540, metadata={"doc": "telemetry to 127.0.0.1:14540 (MAVSDK, MAVROS)"})
    sim_local_port: int = field(default=4561, metadata={"doc": "local port of the link to the SITL"})
    sim_remote_port: int = field(default=4560, metadata={"doc": "the SITL's port"})
    sim_state_port: int = field(
        default=0,
        metadata={
            "doc": "the only port states are taken from (0: sim_remote_port); set it when something, such as an impairment proxy, sits on the actuator path only"
        },
    )
    remote_host: str = field(
        default="127.0.0.1",
        metadata={"doc": "where telemetry goes: an IPv4 address or a host name that resolves, checked at load"},
    )
    offboard_loss_timeout_s: float = field(
        default=1.0, metadata={"doc": "COM_OF_LOSS_T: setpoints older than this end OFFBOARD (PX4 default 1 s)"}
    )
    gcs_loss_timeout_s: float = field(
        default=5.0,
        metadata={
            "doc": "COM_DL_LOSS_T: armed and no ground-station heartbeat for this long -> HOLD (ArduPilot FS_GCS_TIMEOUT default 5 s)"
        },
    )
    gcs_loss_action: int = field(default=0, metadata={"doc": "NAV_DLL_ACT: 0 warn only (PX4's default), 1 HOLD"})
    setpoint_min_rate_hz: float = field(
        default=2.0, metadata={"doc": "a setpoint stream slower than this does not count as running (PX4: 2 Hz)"}
    )
    offboard_stream_s: float = field(
        default=0.0,
        metadata={
            "doc": "how long the setpoint stream must have run before OFFBOARD is entered: 0 follows PX4's code (one fresh setpoint, so MAVSDK's set-once-then-start() works), 1.0 PX4's documented rule (more than a second); 0-10 s"
        },
    )
    ref_filter_rad_s: float = field(
        default=10.0, metadata={"doc": "REF_FILT_W: bandwidth of the setpoint smoothing filter"}
    )
    autostart: Literal["none", "mission", "stabilized"] = field(
        default="none", metadata={"doc": "arm and enter this mode at the first state from the SITL (for scripted runs)"}
    )
    sim_timeout_s: float = field(
        default=0.2, metadata={"doc": "wall time without a state from the SITL before the link counts as lost"}
    )
    sim_loss_action: int = field(
        default=1,
        metadata={
            "doc": "SIM_LOSS_ACT, when the SITL link is lost while armed: 0 warn only, 1 HOLD (level, current yaw, from the first state back), 2 disarm (flight termination)"
        },
    )
    spin_us: float = field(
        default=300.0,
        metadata={
            "doc": "busy-poll the SITL link this long after each step when the SITL runs fast (0 = always block in select)"
        },
    )
    signing_key_file: str = field(
        default="", metadata={"doc": "32-byte MAVLink 2 signing key for the ground links; empty = no signing"}
    )
    signing_streams_file: str = field(
        default="",
        metadata={
            "doc": "where the signing stream table survives a restart, so frames signed before it stay replays (created; empty = the key file's path + '.sysN.streams', N the system id, one per vehicle)"
        },
    )
    signing_required: bool = field(
        default=True,
        metadata={"doc": "with a key: reject unsigned and MAVLink 1 frames (else accept them, verify signed ones)"},
    )
    log_dir: str = field(
        default="log",
        metadata={"doc": "onboard ULog folder: files go to LOG_DIR/YYYY-MM-DD/HH_MM_SS.ulg (UTC), as PX4 names them"},
    )
    sdlog_mode: int = field(
        default=0,
        metadata={
            "doc": "SDLOG_MODE at boot: -1 never log, 0 from arming to disarming (PX4's default), 1 from boot to the first disarming, 2 from boot to shutdown"
        },
    )
    rates: TelemetryRates = field(default_factory=TelemetryRates)

    def __post_init__(self):
        for name in (
            "gcs_local_port",
            "gcs_remote_port",
            "api_local_port",
            "api_remote_port",
            "sim_local_port",
            "sim_remote_port",
        ):
            _port(name, getattr(self, name))
        if self.sim_state_port:
            _port("sim_state_port", self.sim_state_port)
        if self.gcs_loss_action not in (0, 1):
            raise ValueError(f"gcs_loss_action: must be 0 (warn) or 1 (HOLD), got {self.gcs_loss_action}")
        if self.sim_loss_action not in (0, 1, 2):
            raise ValueError(f"sim_loss_action: must be 0 (warn), 1 (HOLD) or 2 (disarm), got {self.sim_loss_action}")
        if self.sdlog_mode not in (-1, 0, 1, 2):
            raise ValueError(f"sdlog_mode: must be -1, 0, 1 or 2 (PX4's SDLOG_MODE), got {self.sdlog_mode}")
        if not self.log_dir:
            raise ValueError("log_dir: must not be empty (sdlog_mode = -1 turns logging off)")
        if not 1 <= self.system_id <= MAX_SYSTEM_ID:
            raise ValueError(f"system_id: must be 1-{MAX_SYSTEM_ID}, got {self.system_id}")
        for name in (
            "offboard_loss_timeout_s",
            "gcs_loss_timeout_s",
            "setpoint_min_rate_hz",
            "ref_filter_rad_s",
            "sim_timeout_s",
        ):
            _positive(name, getattr(self, name))
        # the same ranges as the parameters they start (COM_OF_LOSS_T, COM_DL_LOSS_T, REF_FILT_W)
        for name, low, high in (
            ("offboard_loss_timeout_s", 0.05, 60.0),
            ("gcs_loss_timeout_s", 0.5, 300.0),
            ("ref_filter_rad_s", 0.1, 500.0),
            ("setpoint_min_rate_hz", 0.1, 1000.0),
            ("sim_timeout_s", 0.01, 60.0),
            ("spin_us", 0.0, 1e6),
            ("offboard_stream_s", 0.0, 10.0),
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and low <= v <= high):
                raise ValueError(f"{name}: must be in [{low:g}, {high:g}], got {v!r}")
        _host("remote_host", self.remote_host)
        if self.signing_key_file:
            from ..mavlink.signing import load_key

            try:
                load_key(self.signing_key_file)
            except ValueError as exc:
                raise ValueError(f"signing_key_file: {exc}") from None

    def last_instance(self) -> int:
        """The largest instance :meth:`for_instance` can make: its system id
        ``system_id + i`` must stay within 1-:data:`MAX_SYSTEM_ID`."""
        return MAX_SYSTEM_ID - self.system_id

    def for_instance(self, i: int) -> AutopilotConfig:
        from dataclasses import replace

        return replace(
            self,
            system_id=self.system_id + i,
            gcs_local_port=self.gcs_local_port + i,
            gcs_remote_port=self.gcs_remote_port + i,
            api_local_port=self.api_local_port + i,
            api_remote_port=self.api_remote_port + i,
            sim_local_port=self.sim_local_port + 10 * i,
            sim_remote_port=self.sim_remote_port + 10 * i,
            sim_state_port=self.sim_state_port + 10 * i if self.sim_state_port else 0,
        )


MAX_DELAY_STEPS = 10000  # 10 s at 1 kHz; the delay line holds this many states


@dataclass(frozen=True)
class SitlConfig:
    """[sitl]"""

    speed: float = field(
        default=1.0, metadata={"doc": "pacing: simulated seconds per wall second; 0 = as fast as possible"}
    )
    lockstep: bool = field(
        default=True, metadata={"doc": "advance a step only when the actuator message for it has arrived"}
    )
    rate_noise_std_rad_s: float = field(default=0.0, metadata={"doc": "Gaussian noise on the measured body rates"})
    noise_seed: int = field(default=0, metadata={"doc": "seed of the rate noise"})
    transport_delay_steps: int = field(
        default=0, metadata={"doc": "delay of the state sent to the autopilot, in physics steps, 0-10000"}
    )
    truth_rate_hz: float = field(default=50.0, metadata={"doc": "rate of the ground-truth messages"})
    quiet_timeout_s: float = field(
        default=1.0, metadata={"doc": "wall time without actuator messages before the SITL reports the autopilot quiet"}
    )
    airframe: Literal["rig", "quadrotor"] = field(
        default="rig",
        metadata={
            "doc": "rig: the paper's attitude model (72), torques in; quadrotor: the 6-DOF model with four motors, normalised motor commands in"
        },
    )
    quadrotor: QuadrotorParams = field(
        default_factory=QuadrotorParams,
        metadata={
            "doc": "the 6-DOF airframe (sitl/dynamics/quadrotor.py); the autopilot's mixer uses the same geometry"
        },
    )
    initial_position_ned_m: tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0), metadata={"doc": "quadrotor start position; z = 0 is on the ground"}
    )
    home: MapProjection = field(
        default_factory=MapProjection,
        metadata={
            "doc": "where the quadrotor's NED origin is on the Earth: lat0_deg, lon0_deg (deg), alt0_m (m AMSL); PX4 SITL's default home (PX4_HOME_LAT/LON/ALT: 47.397742, 8.545594, 488 m)"
        },
    )
    gnss: GnssParams = field(
        default_factory=GnssParams,
        metadata={
            "doc": "the quadrotor's GNSS receiver (sitl/gnss.py): rate_hz, satellites, horizontal/vertical/velocity noise std, time_to_fix_s, hdop, vdop, seed; its home is [sitl.home]. Sent as HIL_GPS; the rig has none"
        },
    )
    baro: BaroParams = field(
        default_factory=BaroParams,
        metadata={
            "doc": "the quadrotor's barometer (ISA, sitl/gnss.py): noise_std_m, bias_m, seed; its home altitude is [sitl.home] alt0_m. Sent as HIL_SENSOR; the rig has none"
        },
    )
    baro_rate_hz: float = field(default=50.0, metadata={"doc": "rate of the barometer samples (HIL_SENSOR), Hz"})
    wind: str = field(
        default="none",
        metadata={"doc": "torque disturbance on the quadrotor: none, or a sitl.wind.WIND name with [sitl.wind_params]"},
    )
    spin_us: float = field(
        default=-1.0,
        metadata={
            "doc": "busy-poll for the actuator message this long before blocking; -1 = 1000 when running as fast as possible, else 0"
        },
    )
    actuator_port: int = field(
        default=0,
        metadata={
            "doc": "the only local port actuator commands are taken from (0: the autopilot's sim_local_port; + 10 i for instance i); set it when a proxy sits on the actuator path. Datagrams from any other address are counted and dropped"
        },
    )

    def __post_init__(self):
        if self.actuator_port:
            _port("actuator_port", self.actuator_port)
        if not (math.isfinite(self.speed) and self.speed >= 0.0):
            raise ValueError(f"speed: must be >= 0 (0 = as fast as possible), got {self.speed!r}")
        if self.rate_noise_std_rad_s < 0 or not math.isfinite(self.rate_noise_std_rad_s):
            raise ValueError(f"rate_noise_std_rad_s: must be >= 0, got {self.rate_noise_std_rad_s!r}")
        if not 0 <= self.transport_delay_steps <= MAX_DELAY_STEPS:
            raise ValueError(
                f"transport_delay_steps: must be in [0, {MAX_DELAY_STEPS}], got {self.transport_delay_steps!r}"
            )
        _positive("truth_rate_hz", self.truth_rate_hz)
        _at_most("truth_rate_hz", self.truth_rate_hz, MAX_STREAM_HZ, " Hz")
        _at_most("speed", self.speed, 1000.0, "x real time")
        _at_most("rate_noise_std_rad_s", self.rate_noise_std_rad_s, 100.0, " rad/s")
        if not (math.isfinite(self.spin_us) and -1.0 <= self.spin_us <= 1e6):
            raise ValueError(f"spin_us: must be -1 (automatic) or in [0, 1e6], got {self.spin_us!r}")
        if self.initial_position_ned_m[2] > 0.0:
            raise ValueError(
                f"initial_position_ned_m: z must be <= 0 (NED: up is negative), got {self.initial_position_ned_m[2]}"
            )
        _positive("quiet_timeout_s", self.quiet_timeout_s)
        _at_most("quiet_timeout_s", self.quiet_timeout_s, 3600.0, " s")
        # one home: the receiver's and the barometer's come from [sitl.home]
        if self.gnss.home != MapProjection():
            raise ValueError("gnss.home: the GNSS's home is [sitl.home] (lat0_deg, lon0_deg, alt0_m)")
        if self.baro.home_alt_m != PX4_HOME_ALT_M:
            raise ValueError("baro.home_alt_m: the barometer's home altitude is [sitl.home] alt0_m")
        _at_most("gnss.rate_hz", self.gnss.rate_hz, MAX_STREAM_HZ, " Hz")
        _positive("baro_rate_hz", self.baro_rate_hz)
        _at_most("baro_rate_hz", self.baro_rate_hz, MAX_STREAM_HZ, " Hz")
