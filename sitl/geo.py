"""Local NED <-> WGS84: PX4's azimuthal equidistant map projection.

PX4 (``src/lib/geo``, ``MapProjection``) maps latitude/longitude to a local
north/east plane tangent at a reference point, on a sphere of radius
R = 6 371 000 m. With the reference (phi0, lambda0) and a point (phi, lambda),

    cos c = sin phi0 sin phi + cos phi0 cos phi cos(lambda - lambda0)
    k     = c / sin c            (k = 1 at c = 0)
    x     = k R (cos phi0 sin phi - sin phi0 cos phi cos(lambda - lambda0))   north
    y     = k R cos phi sin(lambda - lambda0)                                   east

and back, with c = sqrt(x^2 + y^2) / R,

    phi    = asin(cos c sin phi0 + (x/R) sin c cos phi0 / c)
    lambda = lambda0 + atan2((y/R) sin c, c cos phi0 cos c - (x/R) sin phi0 sin c)

(Snyder's azimuthal equidistant formulas, as MathWorld gives them). Distances
from the reference are exact along great circles; within a few kilometres the
two maps are each other's inverse to well under a millimetre. Altitude is
``alt = alt0 - z`` (NED z is down).

It lives in the inner ring (numpy and the standard library only) because the
SITL's GNSS and the autopilot both use it: one projection, written once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: PX4's CONSTANTS_RADIUS_OF_EARTH, m (a sphere, not the WGS84 ellipsoid)
RADIUS_OF_EARTH_M = 6371000.0

#: PX4 SITL's default home: the environment variables PX4_HOME_LAT/LON/ALT
#: default to this point (ETH Zurich, Hoenggerberg) in its simulators; the SIH
#: simulator's SIH_LOC_LAT0/LON0 defaults are the same point.
PX4_HOME_LAT_DEG = 47.397742
PX4_HOME_LON_DEG = 8.545594
PX4_HOME_ALT_M = 488.0


def _check_lat_lon(lat_deg: float, lon_deg: float) -> None:
    if not (math.isfinite(lat_deg) and -90.0 <= lat_deg <= 90.0):
        raise ValueError(f"latitude must be finite and within [-90, 90] deg, got {lat_deg!r}")
    if not (math.isfinite(lon_deg) and -180.0 <= lon_deg <= 180.0):
        raise ValueError(f"longitude must be finite and within [-180, 180] deg, got {lon_deg!r}")


@dataclass(frozen=True, slots=True)
class MapProjection:
    """The tangent plane at a reference point (degrees, metres AMSL)."""

    lat0_deg: float = PX4_HOME_LAT_DEG
    lon0_deg: float = PX4_HOME_LON_DEG
    alt0_m: float = PX4_HOME_ALT_M

    def __post_init__(self):
        _check_lat_lon(self.lat0_deg, self.lon0_deg)
        if not math.isfinite(self.alt0_m):
            raise ValueError(f"reference altitude must be finite, got {self.alt0_m!r}")

    def project(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(north, east) in metres of a point given in degrees."""
        _check_lat_lon(lat_deg, lon_deg)
        phi0, lam0 = math.radians(self.lat0_deg), math.radians(self.lon0_deg)
        phi, lam = math.radians(lat_deg), math.radians(lon_deg)
        s0, c0 = math.sin(phi0), math.cos(phi0)
        s, c = math.sin(phi), math.cos(phi)
        cd = math.cos(lam - lam0)
        arc = math.acos(max(-1.0, min(1.0, s0 * s + c0 * c * cd)))
        k = arc / math.sin(arc) if arc > 0.0 else 1.0
        x = k * (c0 * s - s0 * c * cd) * RADIUS_OF_EARTH_M
        y = k * c * math.sin(lam - lam0) * RADIUS_OF_EARTH_M
        return x, y

    def reproject(self, north_m: float, east_m: float) -> tuple[float, float]:
        """(lat, lon) in degrees of a point (north, east) metres from the reference."""
        if not (math.isfinite(north_m) and math.isfinite(east_m)):
            raise ValueError(f"local position must be finite, got ({north_m!r}, {east_m!r})")
        phi0, lam0 = math.radians(self.lat0_deg), math.radians(self.lon0_deg)
        s0, c0 = math.sin(phi0), math.cos(phi0)
        xr, yr = north_m / RADIUS_OF_EARTH_M, east_m / RADIUS_OF_EARTH_M
        arc = math.hypot(xr, yr)
        if arc == 0.0:
            return self.lat0_deg, self.lon0_deg
        sc, cc = math.sin(arc), math.cos(arc)
        lat = math.asin(max(-1.0, min(1.0, cc * s0 + xr * sc * c0 / arc)))
        lon = lam0 + math.atan2(yr * sc, arc * c0 * cc - xr * s0 * sc)
        lon = math.remainder(lon, 2.0 * math.pi)
        return math.degrees(lat), math.degrees(lon)

    def to_global(self, position_ned_m) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m AMSL) of a local NED position."""
        x, y, z = (float(v) for v in position_ned_m)
        lat, lon = self.reproject(x, y)
        return lat, lon, self.alt0_m - z

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """Local NED position (m) of a point in degrees and metres AMSL."""
        if not math.isfinite(alt_m):
            raise ValueError(f"altitude must be finite, got {alt_m!r}")
        x, y = self.project(lat_deg, lon_deg)
        return x, y, self.alt0_m - alt_m


def distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Great-circle distance (haversine) on PX4's sphere, m."""
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dp, dl = p2 - p1, math.radians(lon2_deg - lon1_deg)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2.0 * RADIUS_OF_EARTH_M * math.atan2(math.sqrt(a), math.sqrt(1.0 - a))
