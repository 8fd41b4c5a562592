"""Simulated GNSS receiver and barometer: what GPS_RAW_INT, GLOBAL_POSITION_INT
and the altitude messages need, from the quadrotor's true NED state.

Both are deterministic: the noise of sample ``k`` is drawn from a
counter-based Philox stream keyed by the seed (as :class:`sitl.sensors.RateNoise`),
so a run with the same seed is the same run, whatever the order of calls.

GNSS: the true position projected to WGS84 about the home point
(:mod:`sitl.geo`, PX4's projection; PX4 SITL's home by default), plus white
Gaussian noise of ``horizontal_std_m`` / ``vertical_std_m`` / ``velocity_std_m_s``
per axis. Until ``time_to_fix_s`` has passed it reports no fix (fix type 1,
no satellites used), then a 3D fix with ``satellites`` satellites and the
stated accuracies eph/epv (which are the 1-sigma values, as a receiver
reports them). The defaults are ours: a clean open-sky receiver.

Barometer: the International Standard Atmosphere's pressure at the true
altitude AMSL (troposphere, ``p = p0 (1 - L h / T0)^(g M / (R L))``), plus
white noise on the altitude, and a constant bias if asked; its inverse gives
the pressure altitude a flight controller computes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np

from .checks import integer, non_negative
from .frames import course_over_ground
from .geo import MapProjection

# GPS_FIX_TYPE (MAVLink common.xml)
FIX_NO_FIX, FIX_3D = 1, 3

# ISA troposphere (ICAO Doc 7488)
P0_PA = 101325.0
T0_K = 288.15
LAPSE_K_M = 0.0065
EXPONENT = 5.255876  # g M / (R L)


#: samples per Philox block: the noise of sample k is row k % BLOCK of the
#: block k // BLOCK, drawn at once (building a keyed generator costs ~40 us,
#: a sample at 50 Hz would pay it each time on the lockstep path)
BLOCK = 256


@lru_cache(maxsize=16)
def _key(seed: int) -> np.ndarray:
    # hashing the seed spreads nearby seeds (0, 1, 2, ...) over Philox's key space
    return np.random.SeedSequence(seed).generate_state(2, dtype=np.uint64)


@lru_cache(maxsize=16)
def _block(seed: int, block: int, n: int) -> np.ndarray:
    bits = np.random.Philox(key=_key(seed), counter=np.array([0, block, n, 0], dtype=np.uint64))
    out = np.random.Generator(bits).standard_normal((BLOCK, n))
    out.flags.writeable = False  # shared by every caller of the block
    return out


def _normal(seed: int, index: int, n: int) -> np.ndarray:
    """n standard normals, a pure function of (seed, index, n): row
    ``index % BLOCK`` of the block ``index // BLOCK`` (its own Philox counter)."""
    k = integer("sample index", index, 0, 2**64)
    return _block(seed, k // BLOCK, n)[k % BLOCK]


@dataclass(frozen=True)
class GnssParams:
    """The receiver. ``home`` is where NED (0, 0, 0) is on the Earth."""

    home: MapProjection = field(default_factory=MapProjection)
    rate_hz: float = 10.0
    satellites: int = 10
    horizontal_std_m: float = 0.3
    vertical_std_m: float = 0.5
    velocity_std_m_s: float = 0.05
    time_to_fix_s: float = 0.0
    hdop: float = 0.8  #: dilution of precision the receiver reports (unitless)
    vdop: float = 1.2
    seed: int = 0

    def __post_init__(self):
        for name in ("horizontal_std_m", "vertical_std_m", "velocity_std_m_s", "time_to_fix_s", "hdop", "vdop"):
            object.__setattr__(self, name, non_negative(name, getattr(self, name)))
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"rate_hz: must be finite and > 0, got {self.rate_hz!r}")
        integer("satellites", self.satellites, 0, 256)
        integer("seed", self.seed, 0, 2**63)


@dataclass(frozen=True, slots=True)
class GnssFix:
    """One receiver output, in SI and degrees (GPS_RAW_INT's content before scaling)."""

    time_s: float
    fix_type: int  #: GPS_FIX_TYPE
    satellites_visible: int
    lat_deg: float
    lon_deg: float
    alt_m: float  #: AMSL
    velocity_ned_m_s: tuple[float, float, float]
    eph_m: float  #: horizontal 1-sigma, m
    epv_m: float  #: vertical 1-sigma, m
    hdop: float = math.nan  #: dilution of precision (unitless); NaN without a fix
    vdop: float = math.nan

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.velocity_ned_m_s[0], self.velocity_ned_m_s[1])

    @property
    def course_over_ground_rad(self) -> float:
        """Direction of motion from north, [0, 2 pi) (:func:`.frames.course_over_ground`); NaN when still."""
        return course_over_ground(self.velocity_ned_m_s[0], self.velocity_ned_m_s[1]) % (2.0 * math.pi)


class Gnss:
    """``sample(k, t, position_ned, velocity_ned)``: the k-th fix (k = 0, 1, ...)."""

    def __init__(self, params: GnssParams = GnssParams()):
        self.p = params

    @cached_property
    def period_s(self) -> float:
        return 1.0 / self.p.rate_hz

    def sample(self, index: int, t: float, position_ned_m, velocity_ned_m_s) -> GnssFix:
        p = self.p
        if t < p.time_to_fix_s:
            return GnssFix(t, FIX_NO_FIX, 0, math.nan, math.nan, math.nan, (math.nan,) * 3, math.inf, math.inf)
        noise = _normal(p.seed, index, 6)
        x, y, z = (float(a) for a in position_ned_m)
        x += p.horizontal_std_m * noise[0]
        y += p.horizontal_std_m * noise[1]
        z += p.vertical_std_m * noise[2]
        lat, lon, alt = p.home.to_global((x, y, z))
        vel = tuple(float(v) + p.velocity_std_m_s * float(n) for v, n in zip(velocity_ned_m_s, noise[3:]))
        return GnssFix(
            t, FIX_3D, p.satellites, lat, lon, alt, vel, p.horizontal_std_m, p.vertical_std_m, p.hdop, p.vdop
        )


# --------------------------------------------------------------------- barometer
def isa_pressure_pa(alt_m: float) -> float:
    """ISA static pressure at a geopotential altitude (troposphere, below 11 km)."""
    if not (math.isfinite(alt_m) and -500.0 <= alt_m <= 11000.0):
        raise ValueError(f"altitude must be within the troposphere model's [-500, 11000] m, got {alt_m!r}")
    return P0_PA * (1.0 - LAPSE_K_M * alt_m / T0_K) ** EXPONENT


def isa_altitude_m(pressure_pa: float) -> float:
    """Pressure altitude: the inverse of :func:`isa_pressure_pa`."""
    if not (math.isfinite(pressure_pa) and pressure_pa > 0.0):
        raise ValueError(f"pressure must be finite and > 0, got {pressure_pa!r}")
    return T0_K / LAPSE_K_M * (1.0 - (pressure_pa / P0_PA) ** (1.0 / EXPONENT))


def isa_temperature_k(alt_m: float) -> float:
    return T0_K - LAPSE_K_M * alt_m


@dataclass(frozen=True)
class BaroParams:
    home_alt_m: float = 488.0  #: AMSL of NED z = 0 (PX4 SITL's home altitude by default)
    noise_std_m: float = 0.1
    bias_m: float = 0.0
    seed: int = 1

    def __post_init__(self):
        non_negative("noise_std_m", self.noise_std_m)
        if not (math.isfinite(self.home_alt_m) and math.isfinite(self.bias_m)):
            raise ValueError(f"home_alt_m and bias_m must be finite, got {self.home_alt_m!r}, {self.bias_m!r}")
        integer("seed", self.seed, 0, 2**63)


@dataclass(frozen=True, slots=True)
class BaroSample:
    pressure_pa: float
    temperature_k: float
    altitude_m: float  #: pressure altitude AMSL the flight controller would compute, m


class Barometer:
    def __init__(self, params: BaroParams = BaroParams()):
        self.p = params

    def sample(self, index: int, z_ned_m: float) -> BaroSample:
        true_alt = self.p.home_alt_m - float(z_ned_m)
        measured = true_alt + self.p.bias_m + self.p.noise_std_m * float(_normal(self.p.seed, index, 1)[0])
        pressure = isa_pressure_pa(measured)
        return BaroSample(pressure, isa_temperature_k(true_alt), isa_altitude_m(pressure))
