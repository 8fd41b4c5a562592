"""What the SITL sends for its GNSS and barometer, read off a real UDP socket
with pymavlink (an independent decoder): HIL_GPS and HIL_SENSOR at their
rates, in PX4's simulator-interface units, reproducible in lockstep; the rig
sends neither."""

from __future__ import annotations

import dataclasses
import math
import socket
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from ppc_mav.config import load_scenario
from ppc_mav.config.loader import ConfigError
from ppc_mav.mavlink.codec import Codec
from ppc_mav.mavlink.wire import HIL_SENSOR_BARO, hil_gps_values, hil_sensor_baro_values
from sitl.geo import MapProjection, distance_m
from sitl.gnss import isa_pressure_pa
from sitl.server import Sitl

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def scenario(name="quad_x_ppc.toml", **sitl):
    s = load_scenario(CONFIGS / name)
    return dataclasses.replace(s, sitl=dataclasses.replace(s.sitl, **sitl)) if sitl else s


def received(s, steps: int, hover: float = 0.0):
    """[(k, [pymavlink messages])] of the state datagrams a socket standing in
    for the autopilot receives while the SITL steps ``steps`` times."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    sim = Sitl(s, s.sitl, 0, rx.getsockname()[1], 1)
    codec = Codec(255, 190)
    out = []
    try:
        for k in range(steps):
            sim.link.send(sim.state_datagram())
            data, _ = rx.recvfrom(65536)
            out.append((k, codec.parse_datagram(data)))
            sim.advance(np.full(sim.air.inputs, hover))
    finally:
        sim.close()
        rx.close()
    return out


def of_kind(batch, kind):
    return [(k, m) for k, msgs in batch for m in msgs if m.get_type() == kind]


@pytest.fixture(scope="module")
def quad():
    return received(scenario(), 400)


def test_gnss_and_baro_arrive_at_their_rates_in_the_state_datagram(quad):
    s = scenario()
    every_gps = round(s.run.control_rate_hz / s.sitl.gnss.rate_hz)  # 1 kHz / 10 Hz
    every_baro = round(s.run.control_rate_hz / s.sitl.baro_rate_hz)
    assert [k for k, _ in of_kind(quad, "HIL_GPS")] == list(range(0, 400, every_gps))
    assert [k for k, _ in of_kind(quad, "HIL_SENSOR")] == list(range(0, 400, every_baro))
    for _k, msgs in quad:  # always beside the state it samples
        assert {"ATTITUDE", "SYSTEM_TIME", "LOCAL_POSITION_NED"} <= {m.get_type() for m in msgs}


def test_hil_gps_is_a_3d_fix_at_px4s_home_in_px4s_units(quad):
    s = scenario()
    home = MapProjection()
    g = s.sitl.gnss
    for k, m in of_kind(quad, "HIL_GPS"):
        assert m.time_usec == round(k * 1e6 / s.run.control_rate_hz)
        assert m.fix_type == M.GPS_FIX_TYPE_3D_FIX and m.satellites_visible == g.satellites
        assert (m.eph, m.epv) == (round(100 * g.horizontal_std_m), round(100 * g.vertical_std_m))  # cm
        # on the ground at the origin: within 5 sigma of home
        assert distance_m(home.lat0_deg, home.lon0_deg, m.lat * 1e-7, m.lon * 1e-7) < 5 * math.sqrt(2) * 0.3
        assert abs(m.alt * 1e-3 - home.alt0_m) < 5 * g.vertical_std_m
        assert max(abs(m.vn), abs(m.ve), abs(m.vd)) < 5 * 100 * g.velocity_std_m_s
        v = hil_gps_values(tuple(getattr(m, f) for f in m.fieldnames))
        assert v["lat_deg"] == pytest.approx(m.lat * 1e-7) and v["eph_m"] == pytest.approx(g.horizontal_std_m)
    lats = [m.lat for _, m in of_kind(quad, "HIL_GPS")]
    assert len(set(lats)) > 1  # noisy, not a constant


def test_hil_sensor_carries_the_barometer_only_in_hpa_and_celsius(quad):
    for _, m in of_kind(quad, "HIL_SENSOR"):
        assert m.fields_updated == HIL_SENSOR_BARO == 0x1A00
        assert (m.xacc, m.ygyro, m.zmag) == (0.0, 0.0, 0.0)
        assert m.abs_pressure == pytest.approx(isa_pressure_pa(488.0) / 100.0, abs=0.1)  # ~954.6 hPa
        assert abs(m.pressure_alt - 488.0) < 5 * 0.1
        assert m.temperature == pytest.approx(15.0 - 0.0065 * 488.0, abs=1e-3)  # ISA, degC
        b = hil_sensor_baro_values(tuple(getattr(m, f) for f in m.fieldnames))
        assert b["pressure_pa"] == pytest.approx(m.abs_pressure * 100.0)


def test_the_samples_follow_the_vehicle_and_a_configured_home():
    home = MapProjection(-35.363262, 149.165237, 584.0)  # elsewhere on the Earth
    s = scenario(home=home, initial_position_ned_m=(30.0, -40.0, -10.0), gnss=dataclasses.replace(scenario().sitl.gnss))
    batch = received(s, 3, hover=0.0)
    (_, gps), *_ = of_kind(batch, "HIL_GPS")
    north, east = home.project(gps.lat * 1e-7, gps.lon * 1e-7)
    assert abs(north - 30.0) < 1.5 and abs(east + 40.0) < 1.5
    assert abs(gps.alt * 1e-3 - (584.0 + 10.0)) < 2.5
    (_, baro), *_ = of_kind(batch, "HIL_SENSOR")
    assert abs(baro.pressure_alt - 594.0) < 0.5


def test_lockstep_samples_are_reproducible_and_seeded():
    a = received(scenario(), 250)
    b = received(scenario(), 250)
    gps = lambda batch: [m.get_msgbuf() for _, m in of_kind(batch, "HIL_GPS") + of_kind(batch, "HIL_SENSOR")]  # noqa: E731
    assert gps(a) == gps(b)
    other = dataclasses.replace(scenario().sitl.gnss, seed=7)
    c = received(scenario(gnss=other), 250)
    assert [m.lat for _, m in of_kind(c, "HIL_GPS")] != [m.lat for _, m in of_kind(a, "HIL_GPS")]


def test_a_repeated_state_repeats_its_samples():
    s = scenario()
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    sim = Sitl(s, s.sitl, 0, rx.getsockname()[1], 1)
    codec = Codec(255, 190)
    try:
        sim.advance(np.zeros(sim.air.inputs))  # k = 1 .. 100: the 10 Hz GNSS samples at k = 100
        while sim.k < 100:
            sim.advance(np.zeros(sim.air.inputs))
        once, again = ([m.to_dict() for m in codec.parse_datagram(sim.state_datagram())] for _ in range(2))
        assert once == again and "HIL_GPS" in {d["mavpackettype"] for d in once}
    finally:
        sim.close()
        rx.close()


def test_the_rig_sends_no_position_no_gnss_no_baro():
    batch = received(scenario("paper_case1_inverse_law.toml"), 120)
    kinds = {m.get_type() for _, msgs in batch for m in msgs}
    assert kinds == {"ATTITUDE", "SYSTEM_TIME"}


def test_a_second_home_for_the_sensors_is_a_clear_error(tmp_path):
    base = (CONFIGS / "quad_x_ppc.toml").read_text()
    for extra, word in [
        ("\n[sitl.gnss.home]\nlat0_deg = 1.0\n", "gnss.home"),
        ("\n[sitl.baro]\nhome_alt_m = 100.0\n", "baro.home_alt_m"),
        ("\n[sitl.home]\nlat0_deg = 91.0\n", "latitude"),
    ]:
        path = tmp_path / "s.toml"
        path.write_text(base + extra)
        with pytest.raises(ConfigError, match=word):
            load_scenario(path)
