"""Configuration of the autopilot process and of the SITL process.

Both are optional tables of a scenario file (``[autopilot]``, ``[sitl]``);
every field has a default, so a paper scenario flies through the pair as it
is. Ports follow PX4 SITL; instance ``i`` adds ``i`` to every port and to the
system id.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from sitl.dynamics.quadrotor import QuadrotorParams


def _positive(name, value):
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name}: must be > 0, got {value!r}")


def _port(name, value):
    if not 1 <= value <= 65535:
        raise ValueError(f"{name}: must be a UDP port 1-65535, got {value!r}")


@dataclass(frozen=True)
class TelemetryRates:
    """Default stream rates (Hz), changeable at run time by SET_MESSAGE_INTERVAL."""

    heartbeat: float = field(default=1.0, metadata={"doc": "HEARTBEAT, as PX4 and the MAVLink spec (1 Hz)"})
    sys_status: float = 1.0
    extended_sys_state: float = 1.0
    attitude: float = field(default=50.0, metadata={"doc": "ATTITUDE (PX4 SITL streams 100-250 Hz on the onboard link)"})
    attitude_quaternion: float = 50.0
    attitude_target: float = 10.0
    local_position_ned: float = 30.0
    actuator_output_status: float = 10.0
    internals: float = field(default=50.0, metadata={"doc": "DEBUG_FLOAT_ARRAY 'PPC'"})
    headlines: float = field(default=10.0, metadata={"doc": "the NAMED_VALUE_FLOAT headline values"})
    system_time: float = 1.0

    def __post_init__(self):
        for f in self.__dataclass_fields__:
            v = getattr(self, f)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{f}: must be >= 0 (0 = off), got {v!r}")


@dataclass(frozen=True)
class AutopilotConfig:
    """[autopilot]"""

    system_id: int = field(default=1, metadata={"doc": "MAVLink system id of instance 0 (PX4 MAV_SYS_ID)"})
    gcs_local_port: int = field(default=18570, metadata={"doc": "local port of the ground-station link (PX4 SITL: 18570)"})
    gcs_remote_port: int = field(default=14550, metadata={"doc": "telemetry to 127.0.0.1:14550 (QGroundControl, MAVProxy)"})
    api_local_port: int = field(default=14580, metadata={"doc": "local port of the offboard-API link (PX4 SITL: 14580)"})
    api_remote_port: int = field(default=14540, metadata={"doc": "telemetry to 127.0.0.1:14540 (MAVSDK, MAVROS)"})
    sim_local_port: int = field(default=4561, metadata={"doc": "local port of the link to the SITL"})
    sim_remote_port: int = field(default=4560, metadata={"doc": "the SITL's port"})
    sim_state_port: int = field(default=0, metadata={"doc": "the only port states are taken from (0: sim_remote_port); set it when something, such as an impairment proxy, sits on the actuator path only"})
    remote_host: str = field(default="127.0.0.1", metadata={"doc": "where telemetry goes"})
    offboard_loss_timeout_s: float = field(default=1.0, metadata={"doc": "COM_OF_LOSS_T: setpoints older than this end OFFBOARD (PX4 default 1 s)"})
    gcs_loss_timeout_s: float = field(default=5.0, metadata={"doc": "COM_DL_LOSS_T: armed and no ground-station heartbeat for this long -> HOLD (ArduPilot FS_GCS_TIMEOUT default 5 s)"})
    gcs_loss_action: int = field(default=0, metadata={"doc": "NAV_DLL_ACT: 0 warn only (PX4's default), 1 HOLD"})
    setpoint_min_rate_hz: float = field(default=2.0, metadata={"doc": "a setpoint stream slower than this does not count as running (PX4: 2 Hz)"})
    ref_filter_rad_s: float = field(default=10.0, metadata={"doc": "REF_FILT_W: bandwidth of the setpoint smoothing filter"})
    autostart: Literal["none", "mission", "stabilized"] = field(default="none", metadata={"doc": "arm and enter this mode at the first state from the SITL (for scripted runs)"})
    sim_timeout_s: float = field(default=0.2, metadata={"doc": "wall time without a state from the SITL before the link counts as lost"})
    sim_loss_action: int = field(default=1, metadata={"doc": "SIM_LOSS_ACT, when the SITL link is lost while armed: 0 warn only, 1 HOLD (level, current yaw, from the first state back), 2 disarm (flight termination)"})
    spin_us: float = field(default=300.0, metadata={"doc": "busy-poll the SITL link this long after each step when the SITL runs fast (0 = always block in select)"})
    signing_key_file: str = field(default="", metadata={"doc": "32-byte MAVLink 2 signing key for the ground links; empty = no signing"})
    signing_streams_file: str = field(default="", metadata={"doc": "where the signing stream table survives a restart, so frames signed before it stay replays (created; empty = the key file's path + '.sysN.streams', N the system id, one per vehicle)"})
    signing_required: bool = field(default=True, metadata={"doc": "with a key: reject unsigned and MAVLink 1 frames (else accept them, verify signed ones)"})
    rates: TelemetryRates = field(default_factory=TelemetryRates)

    def __post_init__(self):
        for name in ("gcs_local_port", "gcs_remote_port", "api_local_port", "api_remote_port", "sim_local_port", "sim_remote_port"):
            _port(name, getattr(self, name))
        if self.sim_state_port:
            _port("sim_state_port", self.sim_state_port)
        if self.gcs_loss_action not in (0, 1):
            raise ValueError(f"gcs_loss_action: must be 0 (warn) or 1 (HOLD), got {self.gcs_loss_action}")
        if self.sim_loss_action not in (0, 1, 2):
            raise ValueError(f"sim_loss_action: must be 0 (warn), 1 (HOLD) or 2 (disarm), got {self.sim_loss_action}")
        if not 1 <= self.system_id <= 250:
            raise ValueError(f"system_id: must be 1-250, got {self.system_id}")
        for name in ("offboard_loss_timeout_s", "gcs_loss_timeout_s", "setpoint_min_rate_hz", "ref_filter_rad_s", "sim_timeout_s"):
            _positive(name, getattr(self, name))

    def for_instance(self, i: int) -> "AutopilotConfig":
        from dataclasses import replace

        return replace(
            self, system_id=self.system_id + i, gcs_local_port=self.gcs_local_port + i,
            gcs_remote_port=self.gcs_remote_port + i, api_local_port=self.api_local_port + i,
            api_remote_port=self.api_remote_port + i, sim_local_port=self.sim_local_port + 10 * i,
            sim_remote_port=self.sim_remote_port + 10 * i,
            sim_state_port=self.sim_state_port + 10 * i if self.sim_state_port else 0,
        )


@dataclass(frozen=True)
class SitlConfig:
    """[sitl]"""

    speed: float = field(default=1.0, metadata={"doc": "pacing: simulated seconds per wall second; 0 = as fast as possible"})
    lockstep: bool = field(default=True, metadata={"doc": "advance a step only when the actuator message for it has arrived"})
    rate_noise_std_rad_s: float = field(default=0.0, metadata={"doc": "Gaussian noise on the measured body rates"})
    noise_seed: int = field(default=0, metadata={"doc": "seed of the rate noise"})
    transport_delay_steps: int = field(default=0, metadata={"doc": "delay of the state sent to the autopilot, in physics steps"})
    truth_rate_hz: float = field(default=50.0, metadata={"doc": "rate of the ground-truth messages"})
    quiet_timeout_s: float = field(default=1.0, metadata={"doc": "wall time without actuator messages before the SITL reports the autopilot quiet"})
    airframe: Literal["rig", "quadrotor"] = field(default="rig", metadata={"doc": "rig: the paper's attitude model (72), torques in; quadrotor: the 6-DOF model with four motors, normalised motor commands in"})
    quadrotor: QuadrotorParams = field(default_factory=QuadrotorParams, metadata={"doc": "the 6-DOF airframe (sitl/dynamics/quadrotor.py); the autopilot's mixer uses the same geometry"})
    initial_position_ned_m: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), metadata={"doc": "quadrotor start position; z = 0 is on the ground"})
    wind: str = field(default="none", metadata={"doc": "torque disturbance on the quadrotor: none, or a sitl.wind.WIND name with [sitl.wind_params]"})
    spin_us: float = field(default=-1.0, metadata={"doc": "busy-poll for the actuator message this long before blocking; -1 = 1000 when running as fast as possible, else 0"})
    actuator_port: int = field(default=0, metadata={"doc": "the only local port actuator commands are taken from (0: the autopilot's sim_local_port; + 10 i for instance i); set it when a proxy sits on the actuator path. Datagrams from any other address are counted and dropped"})

    def __post_init__(self):
        if self.actuator_port:
            _port("actuator_port", self.actuator_port)
        if not (math.isfinite(self.speed) and self.speed >= 0.0):
            raise ValueError(f"speed: must be >= 0 (0 = as fast as possible), got {self.speed!r}")
        if self.rate_noise_std_rad_s < 0 or not math.isfinite(self.rate_noise_std_rad_s):
            raise ValueError(f"rate_noise_std_rad_s: must be >= 0, got {self.rate_noise_std_rad_s!r}")
        if self.transport_delay_steps < 0:
            raise ValueError(f"transport_delay_steps: must be >= 0, got {self.transport_delay_steps!r}")
        _positive("truth_rate_hz", self.truth_rate_hz)
        if self.initial_position_ned_m[2] > 0.0:
            raise ValueError(f"initial_position_ned_m: z must be <= 0 (NED: up is negative), got {self.initial_position_ned_m[2]}")
        _positive("quiet_timeout_s", self.quiet_timeout_s)
