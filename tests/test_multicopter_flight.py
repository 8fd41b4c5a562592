"""The proof that the whole multicopter flies: takeoff, a square mission, a
landing, on the 6-DOF quadrotor, with the paper's PPC law as the attitude loop
(configs/quad_x_ppc.toml as it stands), in one process and without sockets
(tests/flight_harness.py). The mission goes in as global mission items, as a
ground station would send them, so the map projection is on the path.

Run with ``-s`` to see the figures.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from flight_harness import Flight
from pymavlink.dialects.v20 import common as M

from ppc_mav.autopilot.land_detector import landed_state
from ppc_mav.autopilot.navigator import NavigatorParams
from ppc_mav.autopilot.topics import LandedState, MissionItem

SIDE_M = 5.0
ALT_M = 2.5  # = MIS_TAKEOFF_ALT's PX4 default
ACCEPT_M = 1.0
SQUARE = [(SIDE_M, 0.0), (SIDE_M, SIDE_M), (0.0, SIDE_M), (0.0, 0.0)]
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def square_mission(projection):
    items = [MissionItem(0, M.MAV_CMD_NAV_TAKEOFF, REL, lat_deg=0.0, lon_deg=0.0, alt_m=ALT_M)]
    for i, (n, e) in enumerate(SQUARE, start=1):
        lat, lon = projection.reproject(n, e)
        items.append(
            MissionItem(i, M.MAV_CMD_NAV_WAYPOINT, REL, param2=ACCEPT_M, lat_deg=lat, lon_deg=lon, alt_m=ALT_M)
        )
    lat, lon = projection.reproject(0.0, 0.0)
    items.append(MissionItem(len(items), M.MAV_CMD_NAV_LAND, REL, lat_deg=lat, lon_deg=lon, alt_m=0.0))
    return items


@pytest.fixture(scope="module")
def flight():
    f = Flight(nav_params=NavigatorParams())
    f.run(0.5)  # armed, idle on the ground
    assert f.detected.landed
    f.nav.set_mission(square_mission(f.nav.projection))
    f.nav.start_mission(f.local_position())
    done = f.run(90.0, until=lambda fl: fl.detected.landed and fl.nav.mission_finished and fl.t > 5.0)
    assert done, f"mission not finished and landed after {f.t:.1f} s (at {f.plant.position()[0]})"
    f.run(0.2)
    return f


def test_every_waypoint_is_reached_within_its_acceptance_radius(flight):
    reached = {ev.seq: (t, p) for t, ev, p in flight.events if ev.kind == "reached"}
    assert sorted(reached) == [0, 1, 2, 3, 4, 5]  # takeoff, four waypoints, land
    _t_tko, p_tko = reached[0]
    assert abs(-p_tko[2] - ALT_M) <= flight.nav.params.mc_alt_rad_m
    report = []
    for seq, (n, e) in enumerate(SQUARE, start=1):
        t, p = reached[seq]
        d = math.hypot(p[0] - n, p[1] - e)
        assert d <= ACCEPT_M, f"waypoint {seq}: {d:.3f} m from it when reported reached"
        assert abs(-p[2] - ALT_M) <= flight.nav.params.mc_alt_rad_m
        report.append(f"wp{seq} t={t:.2f}s d={d:.3f}m alt={-p[2]:.3f}m")
    print("\n" + "; ".join(report))


def test_the_square_is_flown_at_altitude_and_on_the_lines(flight):
    r = flight.rec
    t = np.array(r.t)
    pos = np.array(r.position)
    reached = {ev.seq: tt for tt, ev, _ in flight.events if ev.kind == "reached"}
    legs = (t >= reached[0]) & (t <= reached[4])
    alt_err = np.abs(-pos[legs, 2] - ALT_M)
    # distance to the square's outline (the four legs), horizontally
    corners = np.array([(0.0, 0.0)] + SQUARE)
    xy = pos[legs, :2]

    def to_segment(a, b):
        ab = b - a
        s = np.clip(((xy - a) @ ab) / (ab @ ab), 0.0, 1.0)
        return np.linalg.norm(xy - (a + s[:, None] * ab), axis=1)

    cross = np.min(np.stack([to_segment(corners[i], corners[i + 1]) for i in range(4)]), axis=0)
    print(
        f"\nsquare legs: max |alt - {ALT_M}| = {alt_err.max():.3f} m, max cross-track = {cross.max():.3f} m, "
        f"the square took {reached[4] - reached[0]:.1f} s"
    )
    assert alt_err.max() < flight.nav.params.mc_alt_rad_m
    # the path stays within the acceptance radius of the square's outline (the
    # corners are overshot: the setpoint stops on each corner, the vehicle lags it)
    assert cross.max() < ACCEPT_M


def test_it_lands_where_asked_and_the_land_detector_says_on_ground(flight):
    p, _ = flight.plant.position()
    assert p[2] == pytest.approx(0.0, abs=0.02)
    assert math.hypot(p[0], p[1]) < 0.5
    assert flight.detected.landed
    assert landed_state(flight.detected, flight.nav.phase) == LandedState.ON_GROUND
    t = np.array(flight.rec.t)
    landed = np.array(flight.rec.landed)
    lift_off = t[np.argmax(~landed)]
    print(
        f"\nlift-off at {lift_off:.2f} s, landed detected at {t[np.flatnonzero(~landed)[-1]] + 0.01:.2f} s, "
        f"final position {p.round(3)}, hover-thrust estimate {flight.pc_state.hover_thrust:.3f} "
        f"(true {flight.mixer.hover_thrust:.3f})"
    )
    assert landed[0] and not landed.all()


def test_the_ppc_funnel_held_through_the_whole_flight(flight):
    margin = np.array(flight.rec.margin)
    e = np.array(flight.rec.euler)
    ref = np.array(flight.rec.euler_ref)
    sp = np.array(flight.rec.euler_sp)
    track = np.degrees(np.sqrt(np.mean((e - ref) ** 2, axis=0)))
    lag = np.degrees(np.max(np.abs(e - sp), axis=0))
    print(
        f"\nflight {flight.t:.1f} s: min funnel margin {margin.min():.4f} (1 - max|z1|), "
        f"attitude tracking RMS vs reference roll/pitch/yaw {track.round(4)} deg, "
        f"max |attitude - posctl setpoint| {lag.round(3)} deg, "
        f"max tilt setpoint {np.degrees(np.max(np.abs(sp[:, :2]))):.2f} deg"
    )
    assert not flight.faults
    assert margin.min() > 0.0


def test_return_to_launch_flies_home_and_lands_through_the_ppc_law():
    """RTL on the real dynamics: climb to RTL_RETURN_ALT (5 m here: PX4's
    default 60 m would make a long test), fly home, descend to RTL_DESCEND_ALT
    (3 m), land. Starts hovering 8 m north, 6 m east of home at 2.5 m."""
    f = Flight(nav_params=NavigatorParams(rtl_return_alt_m=5.0, rtl_descend_alt_m=3.0))
    f.run(0.2)
    f.nav.takeoff(f.local_position())
    f.run(4.0)
    f.nav.loiter(f.local_position(), position=(8.0, 6.0, -2.5))
    f.run(8.0)
    start = f.plant.position()[0].copy()
    assert math.hypot(start[0] - 8.0, start[1] - 6.0) < 0.3
    f.nav.rtl(f.local_position())
    n0 = len(f.rec.t)
    assert f.run(60.0, until=lambda fl: fl.detected.landed)
    pos = np.array(f.rec.position[n0:])
    moved = np.hypot(pos[:, 0] - start[0], pos[:, 1] - start[1]) > 0.5
    alt_when_leaving = -pos[np.argmax(moved), 2]
    p, _ = f.plant.position()
    margin = min(f.rec.margin)
    print(
        f"\nRTL: left at {alt_when_leaving:.2f} m, max alt {-pos[:, 2].min():.2f} m, landed at {p.round(3)} "
        f"after {f.t - f.rec.t[n0]:.1f} s, min funnel margin {margin:.4f}"
    )
    assert alt_when_leaving > 5.0 - f.nav.params.mc_alt_rad_m  # it climbed before leaving
    assert -pos[:, 2].min() < 5.0 + f.nav.params.mc_alt_rad_m
    assert math.hypot(p[0], p[1]) < 0.5 and p[2] == pytest.approx(0.0, abs=0.02)
    assert landed_state(f.detected, f.nav.phase) == LandedState.ON_GROUND
    assert not f.faults and margin > 0.0
