"""The navigator's behaviours on a vehicle that follows its setpoints exactly
(position where given, else the velocity integrated; the ground at z = 0)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot.navigator import Line, Navigator, NavigatorParams
from ppc_mav.autopilot.topics import HomePosition, MissionItem, VehicleLocalPosition

DT = 0.02
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


class Follower:
    def __init__(self, nav, p=(0.0, 0.0, 0.0)):
        self.nav, self.p, self.t, self.setpoints = nav, np.array(p, dtype=float), 0.0, []

    def lpos(self):
        return VehicleLocalPosition(self.t, tuple(self.p), (0.0, 0.0, 0.0))

    def run(self, seconds, until=None):
        for _ in range(round(seconds / DT)):
            landed = self.p[2] >= 0.0
            sp = self.nav.step(self.t, self.lpos(), landed)
            self.setpoints.append(sp)
            for i in range(3):
                if math.isfinite(sp.position_ned_m[i]):
                    self.p[i] = sp.position_ned_m[i]
                elif math.isfinite(sp.velocity_ned_m_s[i]):
                    self.p[i] += sp.velocity_ned_m_s[i] * DT
            self.p[2] = min(self.p[2], 0.0)
            self.t += DT
            if until is not None and until(self):
                return True
        return until is None


def test_defaults_are_px4s():
    p = NavigatorParams()
    assert (p.takeoff_alt_m, p.acc_rad_m, p.mc_alt_rad_m) == (2.5, 10.0, 0.8)
    assert (p.rtl_return_alt_m, p.rtl_descend_alt_m, p.rtl_land_delay_s) == (60.0, 30.0, 0.0)
    assert (p.tko_speed_m_s, p.land_speed_m_s, p.xy_cruise_m_s) == (1.5, 0.7, 5.0)
    assert (p.z_v_auto_up_m_s, p.z_v_auto_dn_m_s, p.acc_hor_m_s2) == (3.0, 1.5, 3.0)


def test_line_accelerates_cruises_brakes_and_stops_on_the_target():
    line = Line((0, 0, 0), (20, 0, 0), xy_speed=5.0, up_speed=3.0, down_speed=1.5, accel=3.0)
    speeds, t = [], 0.0
    while not line.done:
        pos, vel, _acc = line.advance(0.01)
        speeds.append(vel[0])
        t += 0.01
        assert t < 10
    assert pos == pytest.approx([20, 0, 0])
    assert max(speeds) == pytest.approx(5.0)
    assert t == pytest.approx(20 / 5 + 5 / 3, abs=0.05)  # trapezoid: L/v + v/a
    climb = Line((0, 0, 0), (0, 0, -10), 5.0, 3.0, 1.5, 3.0)
    assert climb.speed_max == pytest.approx(3.0)
    diagonal = Line((0, 0, 0), (3, 4, 10), 5.0, 3.0, 1.5, 3.0)
    assert diagonal.speed_max * diagonal.unit[2] == pytest.approx(1.5)  # the descent limit binds


def test_line_waits_for_a_vehicle_left_behind():
    line = Line((0, 0, 0), (20, 0, 0), 5.0, 3.0, 1.5, 3.0, err_max=2.0)
    for _ in range(300):
        pos, _, _ = line.advance(0.01, position=(0.0, 0.0, 0.0))
    assert 0.0 < pos[0] <= 2.0 + 1e-9


def test_takeoff_climbs_at_mpc_tko_speed_to_mis_takeoff_alt():
    nav = Navigator()
    f = Follower(nav)
    nav.takeoff(f.lpos())
    assert nav.phase == "takeoff"
    f.run(0.6)  # accelerating at MPC_ACC_HOR for 0.5 s, then cruising
    z1 = f.p[2]
    f.run(0.8)
    assert (z1 - f.p[2]) / 0.8 == pytest.approx(1.5, rel=1e-6)
    f.run(5.0)
    assert -f.p[2] == pytest.approx(2.5)


def test_land_descends_faster_high_and_at_mpc_land_speed_low_then_reports_landed():
    nav = Navigator()
    f = Follower(nav, (3.0, 4.0, -20.0))
    nav.land(f.lpos())
    f.run(0.1)
    assert f.setpoints[-1].velocity_ned_m_s[2] == pytest.approx(1.5)  # MPC_Z_V_AUTO_DN above MPC_LAND_ALT1
    f.run(30.0, until=lambda fl: fl.p[2] > -4.0)
    assert f.setpoints[-1].velocity_ned_m_s[2] == pytest.approx(0.7)  # MPC_LAND_SPEED below MPC_LAND_ALT2
    assert f.setpoints[-1].position_ned_m[:2] == (3.0, 4.0)
    f.run(10.0)
    assert f.p[2] == 0.0
    assert [e.kind for e in nav.take_events()] == ["landed"]


def test_rtl_climbs_returns_descends_and_lands_at_home():
    nav = Navigator(NavigatorParams(rtl_return_alt_m=15.0, rtl_descend_alt_m=8.0, rtl_land_delay_s=2.0))
    f = Follower(nav, (40.0, -30.0, -5.0))
    nav.rtl(f.lpos())
    path = []
    assert f.run(120.0, until=lambda fl: path.append(fl.p.copy()) or nav.phase == "land")
    path = np.array(path)
    assert path[:, 2].min() == pytest.approx(-15.0)
    first_move = np.argmax(np.hypot(path[:, 0] - 40, path[:, 1] + 30) > 0.01)
    assert path[first_move - 1, 2] == pytest.approx(-15.0, abs=0.01)  # it climbs before it leaves
    assert path[-1] == pytest.approx([0.0, 0.0, -8.0], abs=0.05)
    f.run(60.0, until=lambda fl: fl.p[2] >= 0.0)
    assert f.p == pytest.approx([0.0, 0.0, 0.0])


def test_rtl_from_above_the_return_altitude_stays_up():
    nav = Navigator(NavigatorParams(rtl_return_alt_m=10.0, rtl_descend_alt_m=5.0))
    f = Follower(nav, (30.0, 0.0, -25.0))
    nav.rtl(f.lpos())
    path = []
    f.run(60.0, until=lambda fl: path.append(fl.p.copy()) or nav.phase == "land")
    path = np.array(path)
    away = path[:, 0] > 0.5
    assert np.all(path[away, 2] == pytest.approx(-25.0))  # no descent before it is home
    assert path[-1] == pytest.approx([0.0, 0.0, -5.0], abs=0.05)  # then down to RTL_DESCEND_ALT


def test_loiter_holds_here_or_flies_to_a_point():
    nav = Navigator()
    f = Follower(nav, (1.0, 2.0, -3.0))
    nav.loiter(f.lpos())
    f.run(1.0)
    assert f.p == pytest.approx([1.0, 2.0, -3.0])
    nav.loiter(f.lpos(), position=(11.0, 2.0, -3.0))
    f.run(10.0)
    assert f.p == pytest.approx([11.0, 2.0, -3.0])


def mission(nav, *specs):
    items = []
    for seq, (cmd, n, e, alt, p1, p2) in enumerate(specs):
        lat, lon = nav.projection.reproject(n, e) if n is not None else (math.nan, math.nan)
        items.append(
            MissionItem(
                seq,
                cmd,
                REL if cmd != M.MAV_CMD_DO_CHANGE_SPEED else M.MAV_FRAME_MISSION,
                param1=p1,
                param2=p2,
                lat_deg=lat,
                lon_deg=lon,
                alt_m=alt,
            )
        )
    nav.set_mission(items)
    return items


def test_a_mission_is_flown_in_order_with_its_events():
    nav = Navigator()
    f = Follower(nav)
    mission(
        nav,
        (M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 5.0, 0.0, 0.0),
        (M.MAV_CMD_NAV_WAYPOINT, 10.0, 0.0, 5.0, 0.0, 1.0),
        (M.MAV_CMD_DO_CHANGE_SPEED, None, None, math.nan, 1.0, 2.0),
        (M.MAV_CMD_NAV_LOITER_TIME, 10.0, 10.0, 5.0, 3.0, 0.0),
        (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, None, None, math.nan, 0.0, 0.0),
    )
    nav.start_mission(f.lpos())
    log = []
    f.run(300.0, until=lambda fl: log.extend((fl.t, e) for e in nav.take_events()) or nav.mission_finished)
    kinds = [(e.kind, e.seq) for _, e in log if e.kind != "current"]
    assert kinds == [
        ("reached", 0),
        ("reached", 1),
        ("reached", 2),
        ("reached", 3),
        ("reached", 4),
        ("finished", -1),
        ("landed", -1),
    ]
    assert f.p == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)
    assert nav.cruise_m_s == 2.0  # DO_CHANGE_SPEED took effect
    t = {e.seq: tt for tt, e in log if e.kind == "reached"}
    # leaving the loiter item waited its 3 s after arriving there
    currents = [tt for tt, e in log if e.kind == "current" and e.seq == 4]
    assert currents[0] - t[3] == pytest.approx(3.0, abs=2 * DT)


def test_waypoint_acceptance_radius_and_hold_time():
    nav = Navigator()
    f = Follower(nav, (0.0, 0.0, -5.0))
    mission(
        nav, (M.MAV_CMD_NAV_WAYPOINT, 10.0, 0.0, 5.0, 2.0, 0.5), (M.MAV_CMD_NAV_WAYPOINT, 10.0, 10.0, 5.0, 0.0, 0.5)
    )
    nav.start_mission(f.lpos())
    log = []
    f.run(60.0, until=lambda fl: log.extend((fl.t, fl.p.copy(), e) for e in nav.take_events()) or nav.mission_finished)
    reached = [(t, p) for t, p, e in log if e.kind == "reached"]
    assert math.hypot(reached[0][1][0] - 10.0, reached[0][1][1]) <= 0.5
    nxt = next(t for t, _, e in log if e.kind == "current" and e.seq == 1)
    assert nxt - reached[0][0] == pytest.approx(2.0, abs=2 * DT)
    f.run(1.0)
    assert f.p == pytest.approx([10.0, 10.0, -5.0])  # after the last item: hold there


def test_set_current_and_bad_missions():
    nav = Navigator()
    with pytest.raises(ValueError, match="no mission"):
        nav.start_mission(VehicleLocalPosition(0.0, (0, 0, 0), (0, 0, 0)))
    mission(nav, (M.MAV_CMD_NAV_WAYPOINT, 1.0, 0.0, 5.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="does not exist"):
        nav.set_current(3)
    with pytest.raises(ValueError, match="MPC_LAND_ALT2"):
        NavigatorParams(land_alt2_m=20.0)


def test_local_target_frames():
    home = HomePosition(47.0, 8.0, 400.0)
    nav = Navigator(home=home)
    lp = VehicleLocalPosition(0.0, (1.0, 2.0, -3.0), (0, 0, 0))
    lat, lon = nav.projection.reproject(100.0, -50.0)
    rel = MissionItem(0, M.MAV_CMD_NAV_WAYPOINT, REL, lat_deg=lat, lon_deg=lon, alt_m=10.0)
    assert nav.local_target(rel, lp) == pytest.approx((100.0, -50.0, -10.0))
    amsl = MissionItem(0, M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_INT, lat_deg=lat, lon_deg=lon, alt_m=410.0)
    assert nav.local_target(amsl, lp) == pytest.approx((100.0, -50.0, -10.0))
    here = MissionItem(0, M.MAV_CMD_NAV_TAKEOFF, REL, lat_deg=0.0, lon_deg=0.0, alt_m=5.0)
    assert nav.local_target(here, lp) == pytest.approx((1.0, 2.0, -5.0))
