"""The records the vehicle's modules pass to each other, after PX4's uORB topics.

Each record is a frozen, slotted dataclass: a module publishes a new one each
step and never mutates one it was given, so whoever holds a record holds a
consistent snapshot. Names follow PX4's message definitions (``msg/*.msg``)
where PX4 has one, with the unit in the field name. Frames: local positions,
velocities and accelerations are NED (metres from the local origin, the home
position projected to the plane; see :mod:`sitl.geo`); attitudes are
quaternions ``(w, x, y, z)`` rotating FRD body vectors into NED, or Euler
angles ZYX in radians; thrust is normalised, 0 to 1 of the maximum collective.

NaN in a setpoint field means "not controlled" (PX4's convention for
``trajectory_setpoint``): a position setpoint with ``z = NaN`` and a
velocity ``vz`` flies a climb rate, for example.

Which module publishes what (docs/vehicle-modules.md has the wiring):

============================  ======================  =========================
record                        published by            read by
============================  ======================  =========================
VehicleLocalPosition          facade (SITL state)     navigator, posctl, land
VehicleGlobalPosition         estimator               telemetry
SensorGps                     estimator (HIL_GPS)     telemetry
VehicleAirData                estimator (HIL_SENSOR)  telemetry
BatteryStatus                 battery (simulated)     commander, telemetry
HomePosition                  commander               navigator, telemetry
TrajectorySetpoint            navigator / offboard    posctl, land detector
VehicleAttitudeSetpoint       posctl / offboard       attitude controller
VehicleLandDetected           land detector           commander, telemetry
VehicleStatus                 commander               everyone
MissionItem                   mission protocol        navigator
MissionResult                 navigator               telemetry, commander
MavlinkLog                    any module              facade (STATUSTEXT)
PreflightState                facade (SITL link)      commander (arm checks)
ModeChange, ArmingChange      commander               facade (funnel, heartbeat)
============================  ======================  =========================
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

NAN = math.nan


def _finite3(name: str, v) -> tuple[float, float, float]:
    t = tuple(float(a) for a in v)
    if len(t) != 3:
        raise ValueError(f"{name}: expected 3 components, got {len(t)}")
    return t


@dataclass(frozen=True, slots=True)
class VehicleLocalPosition:
    """PX4 ``vehicle_local_position``: the vehicle's state in the local NED frame."""

    timestamp_s: float  #: simulation time of the state, s
    position_ned_m: tuple[float, float, float]  #: x north, y east, z down, m
    velocity_ned_m_s: tuple[float, float, float]  #: m/s
    acceleration_ned_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: m/s^2 (kinematic, gravity excluded)
    heading_rad: float = 0.0  #: yaw, rad
    xy_valid: bool = True
    z_valid: bool = True
    v_xy_valid: bool = True
    v_z_valid: bool = True

    @property
    def altitude_m(self) -> float:
        """Height above the local origin (-z), m."""
        return -self.position_ned_m[2]


@dataclass(frozen=True, slots=True)
class VehicleGlobalPosition:
    """PX4 ``vehicle_global_position``: WGS84 latitude/longitude and altitude AMSL."""

    timestamp_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float  #: altitude above mean sea level, m
    relative_alt_m: float  #: above home, m


@dataclass(frozen=True, slots=True)
class SensorGps:
    """PX4 ``sensor_gps``: one receiver fix as the autopilot gets it."""

    timestamp_s: float
    fix_type: int  #: GPS_FIX_TYPE
    satellites_used: int
    lat_deg: float
    lon_deg: float
    alt_m: float  #: AMSL
    velocity_ned_m_s: tuple[float, float, float]
    eph_m: float  #: horizontal position accuracy, 1 sigma, m
    epv_m: float  #: vertical, m
    hdop: float = NAN  #: horizontal dilution of precision (unitless), NaN unknown
    vdop: float = NAN


@dataclass(frozen=True, slots=True)
class VehicleAirData:
    """PX4 ``vehicle_air_data``: the barometer's pressure altitude."""

    timestamp_s: float
    baro_alt_m: float  #: pressure altitude AMSL (ISA), m
    baro_pressure_pa: float
    baro_temp_c: float  #: degC


@dataclass(frozen=True, slots=True)
class BatteryStatus:
    """PX4 ``battery_status`` (the parts BATTERY_STATUS and SYS_STATUS carry)."""

    timestamp_s: float
    voltage_v: float
    current_a: float  #: NaN unknown
    discharged_mah: float
    remaining: float  #: 0..1, NaN unknown
    cell_count: int = 0  #: 0: the cell voltages are not known


@dataclass(frozen=True, slots=True)
class HomePosition:
    """PX4 ``home_position``: where RTL returns and the local frame's origin.

    ``position_ned_m`` is home in the local frame (the origin at boot; moved
    by DO_SET_HOME)."""

    lat_deg: float
    lon_deg: float
    alt_m: float  #: AMSL, m
    position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    valid: bool = True


@dataclass(frozen=True, slots=True)
class TrajectorySetpoint:
    """PX4 ``trajectory_setpoint``: what the position controller is asked to fly.

    Any component may be NaN (not controlled). Position and velocity both
    given means position control with velocity feed-forward."""

    timestamp_s: float
    position_ned_m: tuple[float, float, float] = (NAN, NAN, NAN)
    velocity_ned_m_s: tuple[float, float, float] = (NAN, NAN, NAN)
    acceleration_ned_m_s2: tuple[float, float, float] = (NAN, NAN, NAN)
    yaw_rad: float = NAN
    yawspeed_rad_s: float = NAN

    def __post_init__(self):
        object.__setattr__(self, "position_ned_m", _finite3("position_ned_m", self.position_ned_m))
        object.__setattr__(self, "velocity_ned_m_s", _finite3("velocity_ned_m_s", self.velocity_ned_m_s))
        object.__setattr__(self, "acceleration_ned_m_s2", _finite3("acceleration_ned_m_s2", self.acceleration_ned_m_s2))


@dataclass(frozen=True, slots=True)
class VehicleAttitudeSetpoint:
    """PX4 ``vehicle_attitude_setpoint``: what the attitude loop (the paper's law) tracks."""

    timestamp_s: float
    q_d: tuple[float, float, float, float]  #: desired attitude, (w, x, y, z), FRD -> NED
    roll_rad: float  #: the same attitude as ZYX Euler angles (the PPC law's reference)
    pitch_rad: float
    yaw_rad: float
    thrust_body: tuple[float, float, float]  #: normalised, FRD (z negative is up thrust)
    yaw_sp_move_rate_rad_s: float = 0.0

    @property
    def collective_thrust(self) -> float:
        """Normalised collective thrust, 0..1 (-thrust_body z)."""
        return -self.thrust_body[2]


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE (MAVLink common.xml), as EXTENDED_SYS_STATE carries it."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True, slots=True)
class VehicleLandDetected:
    """PX4 ``vehicle_land_detected``: the three stages of the multicopter land detector."""

    timestamp_s: float
    ground_contact: bool
    maybe_landed: bool
    landed: bool
    freefall: bool = False


class NavState(enum.Enum):
    """What the navigator flies (PX4's ``vehicle_status.nav_state``, the modes this vehicle has)."""

    OFFBOARD = "OFFBOARD"
    POSCTL = "POSCTL"
    ALTCTL = "ALTCTL"
    STABILIZED = "STABILIZED"
    AUTO_TAKEOFF = "AUTO.TAKEOFF"
    AUTO_LOITER = "AUTO.LOITER"
    AUTO_MISSION = "AUTO.MISSION"
    AUTO_RTL = "AUTO.RTL"
    AUTO_LAND = "AUTO.LAND"


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """PX4 ``vehicle_status`` (the parts the modules read)."""

    timestamp_s: float
    armed: bool
    nav_state: NavState
    landed_state: LandedState = LandedState.ON_GROUND


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One mission item as the navigator flies it (PX4 ``mission_item_s``).

    Built from a MISSION_ITEM_INT by :mod:`.mission_protocol` and projected to
    the local frame by :func:`ppc_mav.autopilot.navigator.local_item`;
    ``command`` is the MAV_CMD number. Latitude/longitude in degrees, altitude
    in metres in the item's frame (``relative_alt``: above home, else AMSL).
    """

    seq: int
    command: int
    frame: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = NAN
    lat_deg: float = NAN
    lon_deg: float = NAN
    alt_m: float = NAN
    autocontinue: bool = True


@dataclass(frozen=True, slots=True)
class MissionResult:
    """PX4 ``mission_result``: where the mission executor stands."""

    timestamp_s: float
    seq_current: int
    seq_reached: int  #: -1 before the first item is reached
    finished: bool
    count: int


@dataclass(frozen=True, slots=True)
class MavlinkLog:
    """PX4 ``mavlink_log``: a text a module has to say to the ground.

    Modules return these instead of sending: the facade turns each into a
    STATUSTEXT, and counts ``counter`` (when not empty) in its counters.
    ``severity`` is a MAV_SEVERITY value (0 emergency .. 7 debug)."""

    severity: int
    text: str
    counter: str = ""


@dataclass(frozen=True, slots=True)
class PreflightState:
    """What the commander's arming checks read (PX4's ``failsafe_flags`` and
    health report, the parts this vehicle has), gathered by the facade from
    the SITL link when a check is asked for, not every step."""

    timestamp_s: float | None  #: simulation time of the last state, None before the first
    sim_link_lost: bool  #: no new state for the SITL timeout (wall clock)
    sim_fault: str | None  #: the SITL said its physics broke
    attitude_finite: bool  #: the angles and their rates are finite
    pitch_rad: float  #: wrapped to (-pi, pi]
    config_problem: str | None  #: a broken rule between controller parameters
    sitl_has_position: bool  #: the SITL sends a local position (the quadrotor does, the rig does not)
    sim_rate_hz: float | None  #: the SITL's fastest recent step rate, None before two states
    # the estimate's validity (PX4's failsafe_flags), which the position modes need
    local_position_valid: bool = False  #: horizontal position (vehicle_local_position.xy_valid)
    local_velocity_valid: bool = False  #: horizontal velocity (v_xy_valid)
    local_alt_valid: bool = False  #: height (z_valid)
    global_position_valid: bool = False  #: the local frame has a place on the Earth
    home_valid: bool = False  #: home has been set
    mission_available: bool = False  #: a mission is uploaded (AUTO.MISSION flies it, not the paper's reference)
    #: what the last offboard setpoint controls: position, velocity (then OFFBOARD needs them valid)
    offboard_position: bool = False
    offboard_velocity: bool = False


@dataclass(frozen=True, slots=True)
class ModeChange:
    """The commander entered a new mode (custom-mode numbers, :mod:`.modes`):
    the reference starts again from here and the funnel with it."""

    previous: int
    current: int


@dataclass(frozen=True, slots=True)
class ArmingChange:
    """The commander armed or disarmed: the attitude law is engaged or released."""

    armed: bool
