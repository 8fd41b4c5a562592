"""The estimator (PX4's GNSS gating, the learnt origin, home) and the
simulated battery, fed with what the SITL's own sensor models produce,
through the wire scalings both processes use."""

from __future__ import annotations

import dataclasses
import math

import pytest

from ppc_mav.autopilot import estimator
from ppc_mav.autopilot.battery import SimulatedBattery
from ppc_mav.autopilot.estimator import Estimator, EstimatorParams, gps_passes, sensor_gps
from ppc_mav.mavlink.wire import hil_gps_args, hil_gps_values
from sitl import battery as model
from sitl.geo import MapProjection, distance_m
from sitl.gnss import Barometer, BaroParams, Gnss, GnssParams

HOME = MapProjection(-35.363262, 149.165237, 584.0)


def through_the_wire(t, fix):
    args = hil_gps_args(int(t * 1e6), fix.fix_type, fix.satellites_visible, fix.lat_deg, fix.lon_deg, fix.alt_m,
                        fix.velocity_ned_m_s, fix.eph_m, fix.epv_m)  # fmt: skip
    return sensor_gps(t, hil_gps_values(args))


def fly(est, seconds, position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0), gnss=None, baro=True, t0=0.0, rate=100):
    """Feed ``seconds`` of state at ``rate`` Hz, GNSS at 10 Hz, baro at 50 Hz."""
    gnss = gnss or Gnss(GnssParams(home=HOME))
    b = Barometer(BaroParams(home_alt_m=HOME.alt0_m))
    for i in range(int(round(seconds * rate))):
        t = t0 + i / rate
        pos = position(t) if callable(position) else position
        est.on_state(t, pos, velocity, 0.3)
        if i % (rate // 10) == 0:
            est.on_gps(t, through_the_wire(t, gnss.sample(int(round(t * 10)), t, pos, velocity)))
        if baro and i % (rate // 50) == 0:
            s = b.sample(int(round(t * 50)), pos[2])
            est.on_baro(t, s.pressure_pa, s.altitude_m, s.temperature_k)
    return t0 + seconds


def test_position_is_valid_only_after_px4s_gnss_wait():
    est = Estimator()
    fly(est, 9.5)
    assert est.local.z_valid and not est.local.xy_valid
    assert est.global_position is None and est.home is None
    fly(est, 1.0, t0=9.5)
    assert est.local.xy_valid and est.local.v_xy_valid
    assert est.global_position is not None and est.home is not None


def test_no_baro_no_vertical_estimate_and_no_global_position():
    est = Estimator()
    fly(est, 12.0, baro=False)
    assert not est.local.z_valid and est.global_position is None


def test_the_learnt_origin_is_the_sitls_home_within_the_averaged_noise():
    est = Estimator()
    fly(est, 11.0, position=(12.0, -7.0, -3.0))
    o = est.origin
    # 100 fixes of 0.3 m: sigma / sqrt(100) = 3 cm; 5 sigma
    assert distance_m(o.lat0_deg, o.lon0_deg, HOME.lat0_deg, HOME.lon0_deg) < 5 * 0.3 / math.sqrt(100) * math.sqrt(2)
    assert abs(o.alt0_m - HOME.alt0_m) < 5 * 0.5 / math.sqrt(100)
    g = est.global_position
    lat, lon, alt = HOME.to_global((12.0, -7.0, -3.0))
    assert distance_m(g.lat_deg, g.lon_deg, lat, lon) < 0.2 and abs(g.alt_m - alt) < 0.3
    # home where the vehicle stood, relative altitude 0 there
    assert est.home.position_ned_m == (12.0, -7.0, -3.0) and g.relative_alt_m == pytest.approx(0.0)
    assert est.home.yaw_rad == pytest.approx(0.3)


def test_a_bad_fix_restarts_the_wait_and_a_lost_fix_ends_xy_after_the_timeout():
    est = Estimator()
    few = Gnss(GnssParams(home=HOME, satellites=5))  # under EKF2_REQ_NSATS
    fly(est, 12.0, gnss=few)
    assert not est.local.xy_valid
    t = fly(est, 10.5, t0=12.0)
    assert est.local.xy_valid
    # the fix lost (time to first fix beyond the run: NO_FIX): valid for EKF2_NOAID_TOUT, then not
    lost = Gnss(GnssParams(home=HOME, time_to_fix_s=1e9))
    t = fly(est, 4.5, gnss=lost, t0=t)
    assert est.local.xy_valid
    fly(est, 1.0, gnss=lost, t0=t)
    assert not est.local.xy_valid and est.global_position is None
    assert est.home is not None  # home stays


def test_the_gnss_checks_are_px4s():
    p = EstimatorParams()
    good = sensor_gps(0.0, {"fix_type": 3, "satellites": 6, "lat_deg": 1.0, "lon_deg": 2.0, "alt_m": 3.0,
                            "velocity_ned_m_s": (0, 0, 0), "eph_m": 3.0, "epv_m": 5.0})  # fmt: skip
    assert gps_passes(p, good)
    for change in ({"fix_type": 2}, {"satellites_used": 5}, {"eph_m": 3.01}, {"epv_m": 5.01}, {"lat_deg": math.nan}):
        assert not gps_passes(p, dataclasses.replace(good, **change)), change
    with pytest.raises(ValueError, match="req_gps_h_s"):
        EstimatorParams(req_gps_h_s=-1.0)
    # EKF2_GPS_CHECK switches the satellite, eph and epv checks off one by one; the 3D fix stays required
    for change, bit in (({"satellites_used": 5}, 0), ({"eph_m": 3.01}, 2), ({"epv_m": 5.01}, 3)):
        off = dataclasses.replace(p, gps_check=1023 & ~(1 << bit))
        assert gps_passes(off, dataclasses.replace(good, **change)), change
        assert not gps_passes(dataclasses.replace(p, gps_check=1 << bit), dataclasses.replace(good, **change))
    assert not gps_passes(dataclasses.replace(p, gps_check=0), dataclasses.replace(good, fix_type=2))


def test_the_gnss_checks_are_parameters_with_px4s_names_units_and_defaults():
    from ppc_mav.autopilot.params import INT32, REAL32, ParamSpec, ParamTable

    table = ParamTable(estimator.param_specs(EstimatorParams(), ParamSpec, REAL32, INT32))
    assert table.values == {
        "EKF2_GPS_CHECK": 1023,
        "EKF2_REQ_EPH": 3.0,
        "EKF2_REQ_EPV": 5.0,
        "EKF2_REQ_NSATS": 6,
        "EKF2_REQ_GPS_H": 10.0,
        "EKF2_NOAID_TOUT": 5_000_000,  # microseconds, as on PX4
    }
    assert estimator.params_from_values(table.values, EstimatorParams()) == EstimatorParams()
    table.set("EKF2_REQ_GPS_H", 2.0)
    table.set("EKF2_NOAID_TOUT", 1_000_000)
    table.set("EKF2_REQ_NSATS", 8)
    p = estimator.params_from_values(table.values, EstimatorParams())
    assert (p.req_gps_h_s, p.noaid_tout_s, p.req_nsats) == (2.0, 1.0, 8)
    est = Estimator(p)  # and the estimator applies them: valid after 2 s, not 10 s
    fly(est, 1.5)
    assert not est.local.xy_valid
    fly(est, 1.0, t0=1.5)
    assert est.local.xy_valid and est.global_position is not None


def test_home_moves_at_arming_and_by_set_home():
    est = Estimator()
    t = fly(est, 11.0)
    assert est.home.position_ned_m == (0.0, 0.0, 0.0)
    fly(est, 0.5, position=(5.0, 5.0, 0.0), t0=t)
    est.arm()
    assert est.home.position_ned_m == (5.0, 5.0, 0.0)
    lat, lon, alt = HOME.to_global((20.0, 0.0, -2.0))
    h = est.set_home(lat, lon, alt)
    assert h.position_ned_m == pytest.approx((20.0, 0.0, -2.0), abs=0.2)
    with pytest.raises(ValueError, match="no global position"):
        Estimator().set_home(lat, lon, alt)


def test_the_battery_drains_with_thrust_only_while_armed():
    bat = SimulatedBattery()
    p = bat.p
    bat.update(0.0, [0.72] * 4, armed=False)
    bat.update(60.0, [0.72] * 4, armed=False)
    idle = bat.status
    assert idle.current_a == pytest.approx(p.idle_current_a)
    assert idle.discharged_mah == pytest.approx(p.idle_current_a * 60.0 / 3.6)
    hover = math.sqrt(p.hover_thrust)  # T = c^2
    bat.update(120.0, [hover] * 4, armed=True)
    s = bat.status
    assert s.current_a == pytest.approx(p.idle_current_a + p.hover_current_a)
    assert s.discharged_mah == pytest.approx(idle.discharged_mah + s.current_a * 60.0 / 3.6)
    assert s.voltage_v < idle.voltage_v and 0.0 < s.remaining < 1.0 and s.cell_count == p.cells
    assert s.voltage_v == pytest.approx(model.terminal_voltage(p, s.discharged_mah / 1000.0, s.current_a))
