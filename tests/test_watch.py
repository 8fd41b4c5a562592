"""`ppc-mav watch`'s screen from pymavlink-encoded telemetry, in memory."""

from __future__ import annotations

import io
import math

from pymavlink.dialects.v20 import common as mavlink
from rich.console import Console

from ppc_mav.autopilot import modes
from ppc_mav.autopilot.telemetry import INTERNALS, INTERNALS_SIZE
from ppc_mav.gcs.watch import WatchState, chart, render


class Link:
    def __init__(self):
        self.veh = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    def send(self, msg):
        [m] = self.gcs.parse_buffer(msg.pack(self.veh))
        return m


def _internals(t, e, rho):
    data = [math.nan] * INTERNALS_SIZE
    for j in range(3):
        data[INTERNALS["e"][0] + j] = e[j]
        data[INTERNALS["chi_lower"][0] + j] = -rho
        data[INTERNALS["chi_upper"][0] + j] = rho
        data[INTERNALS["z1"][0] + j] = e[j] / rho
        data[INTERNALS["delta_hat"][0] + j] = 0.25
        data[INTERNALS["u"][0] + j] = 0.3
        data[INTERNALS["v"][0] + j] = 0.5 if j == 2 else 0.3  # yaw at its bound
    return mavlink.MAVLink_debug_float_array_message(int(t * 1e6), b"PPC", 0, data + [0.0] * (58 - INTERNALS_SIZE))


def _screen(state) -> str:
    out = io.StringIO()
    Console(file=out, width=100, color_system=None).print(render(state, 100))
    return out.getvalue()


def test_screen_shows_mode_armed_margin_observer_saturation_and_failsafe():
    link, state = Link(), WatchState(window_s=5.0)
    state.feed(
        link.send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR,
                mavlink.MAV_AUTOPILOT_PX4,
                128 | 1,
                modes.MODES["OFFBOARD"],
                mavlink.MAV_STATE_ACTIVE,
                3,
            )
        )
    )
    screen = _screen(state)
    assert "OFFBOARD" in screen and "ARMED" in screen and "no PPC flight in view" in screen
    for k in range(200):
        t = k * 0.02
        rho = 0.5 + 2.0 * math.exp(-t)
        state.feed(link.send(_internals(t, [0.8 * rho, -0.2 * rho, 0.0], rho)))
    state.feed(link.send(mavlink.MAVLink_named_value_float_message(0, b"PPC_SAT", 1 / 3)))
    state.feed(
        link.send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR,
                mavlink.MAV_AUTOPILOT_PX4,
                128 | 1,
                modes.MODES["AUTO.LOITER"],
                mavlink.MAV_STATE_CRITICAL,
                3,
            )
        )
    )
    state.feed(link.send(mavlink.MAVLink_statustext_message(2, b"Failsafe: offboard setpoints lost, HOLD")))
    screen = _screen(state)
    lines = screen.splitlines()
    assert "AUTO.LOITER" in screen and "CRITICAL" in screen and "FAILSAFE" in screen
    assert "last: Failsafe: offboard setpoints lost, HOLD" in screen
    roll = next(line for line in lines if line.strip().startswith("roll ") and "yes" not in line)
    assert "0.200" in roll  # margin 1 - |z1| = 1 - 0.8
    yaw = next(line for line in lines if line.strip().startswith("yaw "))
    assert yaw.split()[-1] == "yes" and "+0.25" in yaw  # at its bound; the observer estimate
    assert "min margin 0.200" in screen and "channels at the bound 33%" in screen
    assert sum("*" in line for line in lines) >= 3 and "roll: e (*) within" in screen
    assert len(state.samples) <= 5.0 / 0.02 + 1  # the window scrolls


def test_chart_puts_the_error_between_its_bounds():
    class S:
        def __init__(self, t, e, lo, hi):
            self.t, self._v = t, {"e": e, "chi_lower": lo, "chi_upper": hi}

        def get(self, key, axis):
            return self._v[key]

    rows = chart([S(k, 0.0, -1.0, 1.0) for k in range(10)], 0, 10, 5)
    assert rows[0] == "-" * 10 and rows[-1] == "-" * 10 and rows[2] == "*" * 10
    assert chart([], 0, 4, 2) == ["    ", "    "]
