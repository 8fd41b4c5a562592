"""PX4's map projection, the GNSS and barometer models, the battery model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl import battery
from sitl.geo import (
    PX4_HOME_ALT_M,
    PX4_HOME_LAT_DEG,
    PX4_HOME_LON_DEG,
    RADIUS_OF_EARTH_M,
    MapProjection,
    distance_m,
)
from sitl.gnss import (
    FIX_3D,
    FIX_NO_FIX,
    Barometer,
    BaroParams,
    Gnss,
    GnssParams,
    isa_altitude_m,
    isa_pressure_pa,
)


def test_default_home_is_px4_sitl_home():
    p = MapProjection()
    assert (p.lat0_deg, p.lon0_deg, p.alt0_m) == (47.397742, 8.545594, 488.0)
    assert (PX4_HOME_LAT_DEG, PX4_HOME_LON_DEG, PX4_HOME_ALT_M) == (47.397742, 8.545594, 488.0)


@pytest.mark.parametrize("north,east", [(0.0, 0.0), (100.0, 0.0), (0.0, -250.0), (1234.5, 678.9), (-5000.0, 3000.0)])
def test_reproject_inverts_project(north, east):
    p = MapProjection()
    lat, lon = p.reproject(north, east)
    x, y = p.project(lat, lon)
    assert x == pytest.approx(north, abs=1e-6) and y == pytest.approx(east, abs=1e-6)


def test_distances_from_the_reference_are_great_circle_distances():
    p = MapProjection()
    for n, e in [(300.0, 400.0), (-2000.0, 1500.0)]:
        lat, lon = p.reproject(n, e)
        assert distance_m(p.lat0_deg, p.lon0_deg, lat, lon) == pytest.approx(math.hypot(n, e), rel=1e-9)


def test_one_degree_of_latitude_is_r_times_pi_over_180():
    p = MapProjection(0.0, 0.0, 0.0)
    x, y = p.project(1.0, 0.0)
    assert x == pytest.approx(RADIUS_OF_EARTH_M * math.pi / 180.0, rel=1e-12) and y == pytest.approx(0.0, abs=1e-9)
    x, y = p.project(0.0, 1.0)
    assert y == pytest.approx(RADIUS_OF_EARTH_M * math.pi / 180.0, rel=1e-12)


def test_global_local_round_trip_with_altitude():
    p = MapProjection()
    lat, lon, alt = p.to_global((10.0, -20.0, -5.0))
    assert alt == pytest.approx(493.0)
    assert p.to_local(lat, lon, alt) == pytest.approx((10.0, -20.0, -5.0), abs=1e-6)


@pytest.mark.parametrize("bad", [(91.0, 0.0), (0.0, 181.0), (math.nan, 0.0)])
def test_bad_coordinates_are_errors(bad):
    with pytest.raises(ValueError, match="latitude|longitude"):
        MapProjection().project(*bad)
    with pytest.raises(ValueError, match="latitude|longitude"):
        MapProjection(*bad)


def test_gnss_has_no_fix_until_time_to_fix():
    g = Gnss(GnssParams(time_to_fix_s=2.0))
    early = g.sample(0, 1.0, (0, 0, 0), (0, 0, 0))
    assert early.fix_type == FIX_NO_FIX and early.satellites_visible == 0 and math.isnan(early.lat_deg)
    late = g.sample(30, 3.0, (0, 0, 0), (0, 0, 0))
    assert late.fix_type == FIX_3D and late.satellites_visible == 10


def test_gnss_noise_is_seeded_deterministic_and_of_the_stated_size():
    g = Gnss(GnssParams(horizontal_std_m=0.5, vertical_std_m=1.0, seed=3))
    a = g.sample(7, 1.0, (1.0, 2.0, -3.0), (0.0, 0.0, 0.0))
    assert a == Gnss(GnssParams(horizontal_std_m=0.5, vertical_std_m=1.0, seed=3)).sample(
        7, 1.0, (1.0, 2.0, -3.0), (0, 0, 0)
    )
    assert a != g.sample(8, 1.0, (1.0, 2.0, -3.0), (0.0, 0.0, 0.0))
    proj = MapProjection()
    errs = []
    for k in range(2000):
        s = g.sample(k, 1.0, (1.0, 2.0, -3.0), (0.0, 0.0, 0.0))
        x, y, z = proj.to_local(s.lat_deg, s.lon_deg, s.alt_m)
        errs.append((x - 1.0, y - 2.0, z + 3.0))
    std = np.std(np.array(errs), axis=0)
    assert std == pytest.approx([0.5, 0.5, 1.0], rel=0.08)
    assert (a.eph_m, a.epv_m) == (0.5, 1.0)


def test_gnss_at_a_configured_home():
    g = Gnss(
        GnssParams(
            home=MapProjection(-33.0, 151.0, 20.0), horizontal_std_m=0.0, vertical_std_m=0.0, velocity_std_m_s=0.0
        )
    )
    s = g.sample(0, 0.0, (0.0, 0.0, -2.0), (3.0, 4.0, 0.0))
    assert (s.lat_deg, s.lon_deg, s.alt_m) == pytest.approx((-33.0, 151.0, 22.0))
    assert s.ground_speed_m_s == pytest.approx(5.0) and s.course_over_ground_rad == pytest.approx(math.atan2(4, 3))


def test_isa_pressure_and_altitude_are_inverse_and_standard():
    assert isa_pressure_pa(0.0) == pytest.approx(101325.0)
    assert isa_pressure_pa(1000.0) == pytest.approx(89874.6, rel=1e-4)  # ISA table value
    for h in (-100.0, 0.0, 488.0, 5000.0):
        assert isa_altitude_m(isa_pressure_pa(h)) == pytest.approx(h, abs=1e-6)


def test_barometer_reads_the_altitude_amsl_with_its_bias():
    b = Barometer(BaroParams(home_alt_m=488.0, noise_std_m=0.0, bias_m=1.5))
    s = b.sample(0, -10.0)
    assert s.altitude_m == pytest.approx(499.5)
    with pytest.raises(ValueError, match="troposphere"):
        b.sample(0, -20000.0)


def test_battery_drains_with_thrust_and_lasts_as_stated():
    p = battery.BatteryParams()
    s = battery.initial(p)
    assert s.remaining == 1.0 and s.voltage_v == pytest.approx(4 * 4.2 - 4 * 0.5 * 0.005)
    hover_cmd = math.sqrt(p.hover_thrust)  # T = c^2
    t = 0.0
    while s.remaining > 0.0:
        s = battery.step(p, s, 1.0, [hover_cmd] * 4, True)
        t += 1.0
    assert t / 60.0 == pytest.approx(5.0 / 18.5 * 60.0, rel=0.01)  # capacity / (idle + hover current)
    idle = battery.step(p, battery.initial(p), 60.0, [0.0] * 4, False)
    full = battery.step(p, battery.initial(p), 60.0, [1.0] * 4, True)
    assert idle.remaining > battery.step(p, battery.initial(p), 60.0, [hover_cmd] * 4, True).remaining > full.remaining
    assert full.voltage_v < idle.voltage_v  # sag under load


def test_battery_voltage_falls_with_charge_used():
    p = battery.BatteryParams(internal_resistance_ohm=0.0)
    assert battery.terminal_voltage(p, 0.0, 10.0) == pytest.approx(16.8)
    assert battery.terminal_voltage(p, p.capacity_ah, 10.0) == pytest.approx(14.0)


@pytest.mark.parametrize(
    "kw,match",
    [({"v_empty_cell": 4.3}, "v_empty_cell"), ({"cells": 0}, "cells"), ({"capacity_ah": -1.0}, "capacity_ah")],
)
def test_battery_bad_parameters_are_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        battery.BatteryParams(**kw)
