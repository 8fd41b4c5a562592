"""The position estimate the ground tools read, from the SITL's state and sensors.

PX4 SITL runs EKF2 on the simulated IMU, GNSS and barometer. Here the SITL
sends the true local state (LOCAL_POSITION_NED, NED metres from its origin)
and the GNSS fixes (HIL_GPS) and barometer samples (HIL_SENSOR) besides; this
module turns them into the records PX4's estimator and sensor modules
publish (:mod:`.topics`), with PX4's gating of when a position counts as valid:

* **vertical** (``z_valid``, ``v_z_valid``): from the first barometer sample
  (PX4 fuses baro height from the start, EKF2_HGT_REF = baro);
* **horizontal** (``xy_valid``, ``v_xy_valid``) and the **global position**:
  once the GNSS has passed PX4's quality checks without a break for
  EKF2_REQ_GPS_H (10 s): a 3D fix, at least EKF2_REQ_NSATS (6) satellites,
  eph <= EKF2_REQ_EPH (3 m), epv <= EKF2_REQ_EPV (5 m). A failing fix
  restarts the wait; once valid, a lost fix makes xy invalid again after
  EKF2_NOAID_TOUT (5 s, PX4's dead-reckoning time).

The local frame's origin on the Earth (PX4's EKF origin) is not configured in
the autopilot: it is learnt from the fixes taken during the wait, each one
mapped back through the local position it was taken at (origin = fix
projected by minus the local position, :mod:`sitl.geo`), averaged. With n
fixes of horizontal noise sigma the origin is off by about sigma / sqrt(n)
(3 cm with the defaults). The global position is then the local position
projected from that origin: latitude/longitude from PX4's azimuthal
equidistant map, altitude AMSL = origin altitude - z.

Home (PX4 commander, ``home_position``): set at the first valid global
position while disarmed, and again at each arming with a valid global
position (PX4's COM_HOME_EN behaviour); its local ``position_ned_m`` is the
local position it was set at.

Not modelled: EKF2's filter dynamics, innovations and resets (the local
state is the SITL's truth), the height reference switching, the GNSS yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from sitl.geo import MapProjection

from .topics import HomePosition, SensorGps, VehicleAirData, VehicleGlobalPosition, VehicleLocalPosition

FIX_3D = 3  # GPS_FIX_TYPE_3D_FIX
#: EKF2_GPS_CHECK bits this estimator honours (PX4's ``params_gnss.yaml``); PDOP, speed
#: accuracy, drift and spoofing (bits 1, 4-9) are accepted in the mask and not modelled
CHECK_NSATS, CHECK_EPH, CHECK_EPV = 1 << 0, 1 << 2, 1 << 3


@dataclass(frozen=True)
class EstimatorParams:
    """PX4's EKF2 GNSS checks (names and defaults of PX4's parameters)."""

    req_gps_h_s: float = 10.0  #: EKF2_REQ_GPS_H: checks passed this long before GNSS is used, s
    req_nsats: int = 6  #: EKF2_REQ_NSATS
    req_eph_m: float = 3.0  #: EKF2_REQ_EPH
    req_epv_m: float = 5.0  #: EKF2_REQ_EPV
    noaid_tout_s: float = 5.0  #: EKF2_NOAID_TOUT: horizontal stays valid this long without GNSS, s
    gps_check: int = 1023  #: EKF2_GPS_CHECK: which checks run (bit 0 satellites, 2 eph, 3 epv)

    def __post_init__(self):
        for name in ("req_gps_h_s", "req_eph_m", "req_epv_m", "noaid_tout_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")
        if not (isinstance(self.req_nsats, int) and 0 <= self.req_nsats <= 255):
            raise ValueError(f"req_nsats: must be an integer 0-255, got {self.req_nsats!r}")
        if not (isinstance(self.gps_check, int) and 0 <= self.gps_check <= 1023):
            raise ValueError(f"gps_check: must be a bitmask 0-1023, got {self.gps_check!r}")


#: the parameters above by PX4's names: (name, field, integer?, minimum, maximum, unit, scale to
#: the field), PX4's ranges; EKF2_NOAID_TOUT is in microseconds, as on PX4
PARAMS = (
    ("EKF2_GPS_CHECK", "gps_check", True, 0, 1023, "", 1),
    ("EKF2_REQ_EPH", "req_eph_m", False, 2.0, 100.0, "m", 1.0),
    ("EKF2_REQ_EPV", "req_epv_m", False, 2.0, 100.0, "m", 1.0),
    ("EKF2_REQ_NSATS", "req_nsats", True, 4, 12, "", 1),
    ("EKF2_REQ_GPS_H", "req_gps_h_s", False, 0.1, 300.0, "s", 1.0),
    ("EKF2_NOAID_TOUT", "noaid_tout_s", True, 500_000, 10_000_000, "us", 1e-6),
)
PARAM_NAMES = frozenset(p[0] for p in PARAMS)


def param_specs(p: EstimatorParams, spec, real32: int, int32: int) -> list:
    """The GNSS checks as parameters, PX4's names and defaults (``spec`` builds one)."""
    out = []
    for name, fld, integer, lo, hi, unit, scale in PARAMS:
        value = getattr(p, fld) / scale
        out.append(
            spec(name, int32 if integer else real32, round(value) if integer else value, lo, hi, f"PX4's {name}", unit)
        )
    return out


def params_from_values(values: dict, p: EstimatorParams) -> EstimatorParams:
    """The estimator's parameters from the table's values; ValueError names what is wrong."""
    changes = {}
    for name, fld, integer, _lo, _hi, _unit, scale in PARAMS:
        v = values[name]
        changes[fld] = int(v) if scale == 1 and integer else float(v) * scale
    return replace(p, **changes)


def sensor_gps(t: float, fix: dict) -> SensorGps:
    """PX4's ``sensor_gps`` from one HIL_GPS, given as SI values (the keys of
    :func:`ppc_mav.mavlink.wire.hil_gps_values`). HIL_GPS carries no dilution
    of precision: hdop/vdop stay unknown (PX4 SITL sets them to 0)."""
    return SensorGps(
        t,
        int(fix["fix_type"]),
        int(fix["satellites"]),
        fix["lat_deg"],
        fix["lon_deg"],
        fix["alt_m"],
        tuple(fix["velocity_ned_m_s"]),
        fix["eph_m"],
        fix["epv_m"],
    )


def gps_passes(p: EstimatorParams, gps: SensorGps) -> bool:
    """PX4's GNSS quality checks (EKF2 ``gps_checks``): a 3D fix always, then
    satellites, eph and epv where EKF2_GPS_CHECK enables them."""
    check = p.gps_check
    return (
        gps.fix_type >= FIX_3D
        and math.isfinite(gps.lat_deg)
        and (not check & CHECK_NSATS or gps.satellites_used >= p.req_nsats)
        and (not check & CHECK_EPH or gps.eph_m <= p.req_eph_m)
        and (not check & CHECK_EPV or gps.epv_m <= p.req_epv_m)
    )


class Estimator:
    """Feed it with :meth:`on_state`, :meth:`on_gps`, :meth:`on_baro` (any
    order, simulation time in seconds); read :attr:`local`, :attr:`global_position`,
    :attr:`gps`, :attr:`air_data`, :attr:`home`. Each is a record, or None
    until there is one.

    :meth:`on_state` runs at every control step (1 kHz), so it only keeps the
    state; the local and global records are built when read, once per state."""

    def __init__(self, params: EstimatorParams = EstimatorParams()):
        self.p = params
        self.gps: SensorGps | None = None
        self.air_data: VehicleAirData | None = None
        self.home: HomePosition | None = None
        self.origin: MapProjection | None = None  #: the local frame's place on the Earth, once learnt
        self._state = None  # (t, position, velocity, heading) of the last state
        self._local = self._global = None  # the records of ``_built`` (a state)
        self._built = None
        self._checks_since: float | None = None  # first of the unbroken run of passing fixes
        self._origin_sum = [0.0, 0.0, 0.0]
        self._origin_n = 0
        self._last_good_gps: float | None = None

    # ------------------------------------------------------------------ inputs
    def on_state(self, t: float, position_ned_m, velocity_ned_m_s, heading_rad: float) -> None:
        """The SITL's local state (LOCAL_POSITION_NED, and the yaw from ATTITUDE)."""
        self._state = (t, position_ned_m, velocity_ned_m_s, heading_rad)

    def on_gps(self, t: float, gps: SensorGps) -> None:
        """One GNSS fix (as HIL_GPS gave it), taken at the last state's position."""
        self.gps = gps
        self._built = None  # validity may change
        if not gps_passes(self.p, gps):
            self._checks_since = None
            if self.origin is None:  # the wait restarts, and with it the origin's average
                self._origin_sum, self._origin_n = [0.0, 0.0, 0.0], 0
            return
        self._last_good_gps = t
        if self._checks_since is None:
            self._checks_since = t
        if self.origin is None and self._state is not None:
            n, e, d = (float(v) for v in self._state[1])
            # the origin this fix implies: the point (-n, -e) metres from the fix
            lat0, lon0 = MapProjection(gps.lat_deg, gps.lon_deg, gps.alt_m).reproject(-n, -e)
            self._origin_sum = [a + b for a, b in zip(self._origin_sum, (lat0, lon0, gps.alt_m + d))]
            self._origin_n += 1
            if t - self._checks_since >= self.p.req_gps_h_s:
                lat0, lon0, alt0 = (v / self._origin_n for v in self._origin_sum)
                self.origin = MapProjection(lat0, lon0, alt0)
        if self.home is None and self.global_position is not None:  # PX4: home at the first valid global position
            self.home = self._home_here()
            self._built = None  # the relative altitude is to this home

    def on_baro(self, t: float, pressure_pa: float, altitude_m: float, temperature_k: float) -> None:
        if self.air_data is None:
            self._built = None  # z becomes valid
        self.air_data = VehicleAirData(t, altitude_m, pressure_pa, temperature_k - 273.15)

    def arm(self) -> HomePosition | None:
        """At arming: home moves to where the vehicle is (PX4), if the global position is valid."""
        if self.global_position is not None:
            self.home = self._home_here()
            self._built = None
        return self.home

    def set_home(self, lat_deg: float, lon_deg: float, alt_m: float) -> HomePosition:
        """DO_SET_HOME to a given point: needs the origin, to place home in the local frame."""
        if self.origin is None:
            raise ValueError("no global position yet: the local frame has no place on the Earth")
        x, y, z = self.origin.to_local(lat_deg, lon_deg, alt_m)
        yaw = self.home.yaw_rad if self.home is not None else 0.0
        self.home = HomePosition(lat_deg, lon_deg, alt_m, (x, y, z), yaw)
        self._built = None
        return self.home

    # ------------------------------------------------------------------ outputs
    @property
    def local(self) -> VehicleLocalPosition | None:
        self._build()
        return self._local

    @property
    def global_position(self) -> VehicleGlobalPosition | None:
        self._build()
        return self._global

    def _xy_valid(self, t: float) -> bool:
        if self.origin is None or self._last_good_gps is None:
            return False
        return t - self._last_good_gps <= self.p.noaid_tout_s

    def _build(self) -> None:
        state = self._state
        if state is None or state is self._built:
            return
        t, position, velocity, heading = state
        xy, z = self._xy_valid(t), self.air_data is not None
        lpos = VehicleLocalPosition(
            t,
            tuple(float(v) for v in position),
            tuple(float(v) for v in velocity),
            heading_rad=float(heading),
            xy_valid=xy,
            z_valid=z,
            v_xy_valid=xy,
            v_z_valid=z,
        )
        gpos = None
        if xy and z:
            lat, lon, alt = self.origin.to_global(lpos.position_ned_m)
            home_alt = self.home.alt_m if self.home is not None else alt
            gpos = VehicleGlobalPosition(t, lat, lon, alt, alt - home_alt)
        self._local, self._global, self._built = lpos, gpos, state

    def _home_here(self) -> HomePosition:
        g, lpos = self.global_position, self.local
        return HomePosition(g.lat_deg, g.lon_deg, g.alt_m, lpos.position_ned_m, lpos.heading_rad)
