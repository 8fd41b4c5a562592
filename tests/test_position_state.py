"""The facade's position state fed with what the SITL really sends (its state
datagrams, decoded by the autopilot's own lockstep codec): nothing to say
before PX4's GNSS wait, then positions where the SITL's config puts the
vehicle; nothing at all for the rig."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot.position_state import STREAMS, PositionState, default_intervals
from ppc_mav.config import load_scenario
from ppc_mav.mavlink.codec import Codec
from ppc_mav.mavlink.fastcodec import LOCAL_POSITION_NED, LockstepCodec
from sitl.geo import MapProjection, distance_m
from sitl.server import Sitl

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
HOME = MapProjection(-35.363262, 149.165237, 584.0)


def feed(state: PositionState, s, seconds: float, hover=0.0):
    sim = Sitl(s, s.sitl, 0, 0, 1)
    codec = LockstepCodec(Codec(1, 1))
    try:
        while sim.t < seconds:
            frames, _ = codec.parse_datagram(sim.state_datagram())
            t = sim.t
            for f in frames:
                if f.msgid == LOCAL_POSITION_NED:
                    state.on_state(t, f.fields[1:4], f.fields[4:7], 0.0)
            for f in frames:
                state.on_sensor_frame(t, f.msgid, f.fields)
            state.on_step(t, [hover] * 4, False)
            sim.advance(np.full(sim.air.inputs, hover))
    finally:
        sim.close()


@pytest.fixture(scope="module")
def quad():
    s = load_scenario(CONFIGS / "quad_x_ppc.toml")
    s = dataclasses.replace(s, sitl=dataclasses.replace(s.sitl, home=HOME, initial_position_ned_m=(3.0, -4.0, 0.0)))
    state = PositionState(has_position=True)
    feed(state, s, 9.0)
    early = {name: state.message(mid, 9.0, 0.0) for name, mid in STREAMS.items()}
    early_bits = state.sys_status_sensors()
    feed_more = PositionState(has_position=True)
    feed(feed_more, s, 10.5)
    return early, early_bits, feed_more


def test_before_px4s_gnss_wait_there_is_no_position_to_tell(quad):
    early, (present, _, health), _ = quad
    assert early["GLOBAL_POSITION_INT"] is None and early["LOCAL_POSITION_NED"] is None
    assert early["HOME_POSITION"] is None and early["VFR_HUD"] is None
    assert early["GPS_RAW_INT"].fix_type == M.GPS_FIX_TYPE_3D_FIX  # the receiver has a fix; it is not used yet
    assert early["ALTITUDE"] is not None and early["BATTERY_STATUS"] is not None
    assert present & M.MAV_SYS_STATUS_SENSOR_GPS and not health & M.MAV_SYS_STATUS_SENSOR_GPS


def test_after_it_positions_are_where_the_sitl_puts_the_vehicle(quad):
    *_, state = quad
    lat, lon, alt = HOME.to_global((3.0, -4.0, 0.0))
    g = state.message(STREAMS["GLOBAL_POSITION_INT"], 10.5, 0.0)
    assert distance_m(g.lat * 1e-7, g.lon * 1e-7, lat, lon) < 0.2 and abs(g.alt * 1e-3 - alt) < 0.3
    assert abs(g.relative_alt) <= 1
    h = state.message(STREAMS["HOME_POSITION"], 10.5, 0.0)
    assert distance_m(h.latitude * 1e-7, h.longitude * 1e-7, lat, lon) < 0.2
    assert (h.x, h.y, h.z) == pytest.approx((3.0, -4.0, 0.0), abs=1e-6)
    lp = state.message(STREAMS["LOCAL_POSITION_NED"], 10.5, 0.0)
    assert (lp.x, lp.y, lp.z) == pytest.approx((3.0, -4.0, 0.0), abs=1e-6)
    present, _, health = state.sys_status_sensors()
    assert present & health == present
    assert state.gps_frames == 105 and state.baro_frames == 525  # 10 Hz and 50 Hz over [0, 10.5) s
    bat = state.message(STREAMS["BATTERY_STATUS"], 10.5, 0.0)
    p, b = state.battery.p, state.battery.state  # disarmed: the avionics' idle current since t = 0
    assert b.used_ah == pytest.approx(p.idle_current_a * 10.5 / 3600.0, rel=0.02)
    cell_mv = round(b.voltage_v / p.cells * 1000.0)
    assert 4190 < cell_mv < 4200 and list(bat.voltages[:4]) == [cell_mv] * 4 and bat.voltages[4] == 65535
    assert bat.battery_remaining == 100 and bat.current_battery == round(100 * p.idle_current_a)


def test_the_rig_has_nothing():
    s = load_scenario(CONFIGS / "paper_case1_inverse_law.toml")
    state = PositionState(has_position=False)
    feed_rig = Sitl(s, s.sitl, 0, 0, 1)
    try:
        frames, _ = LockstepCodec(Codec(1, 1)).parse_datagram(feed_rig.state_datagram())
    finally:
        feed_rig.close()
    assert {f.msgid for f in frames} == {M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_SYSTEM_TIME}
    assert all(state.message(mid, 1.0, 0.0) is None for mid in STREAMS.values())
    present, enabled, _ = state.sys_status_sensors()
    assert present == 0 and enabled == 0 and state.sys_status_battery() == (65535, -1, -1)
    assert set(default_intervals(load_scenario(CONFIGS / "quad_x_ppc.toml").autopilot.rates, False).values()) == {
        float("inf")
    }
