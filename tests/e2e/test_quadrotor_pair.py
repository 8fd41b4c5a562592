"""The 6-DOF quadrotor through the pair: it sits on the ground disarmed,
takes off on an offboard thrust, and holds the commanded attitude."""

import time

import pytest
from pymavlink import mavutil

from ppc_mav.autopilot import modes

from .pair import Pair, command, drain, wait_for
from .test_pymavlink import send_setpoint

M = mavutil.mavlink
pytestmark = pytest.mark.timeout(120)


def test_quadrotor_takes_off_and_holds_the_offboard_attitude():
    with Pair("quad_x_ppc.toml") as pair:
        gcs = pair.connect()
        # LOCAL_POSITION_NED streams once the estimate is valid: PX4's GNSS check, EKF2_REQ_GPS_H = 10 s
        pos = wait_for(gcs, "LOCAL_POSITION_NED", 40.0)  # 10 s of simulated time; more wall time under load
        assert pos is not None and abs(pos.z) < 1e-6  # on the ground
        assert wait_for(gcs, "EXTENDED_SYS_STATE", 3.0).landed_state == M.MAV_LANDED_STATE_ON_GROUND
        assert command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED
        for _ in range(40):  # 2 s of stream: enough for either OFFBOARD rule on a slowed sim clock
            send_setpoint(gcs, thrust=0.6)
            time.sleep(0.05)
            drain(gcs)  # a socket buffer left full would drop the mode change's ACK
        assert command(gcs, M.MAV_CMD_DO_SET_MODE, 129, modes.OFFBOARD, timeout=2.0)[0].result == M.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            send_setpoint(gcs, roll=0.1, yaw=0.3, thrust=0.56)
            pos = wait_for(gcs, "LOCAL_POSITION_NED", 0.05) or pos
        att = wait_for(gcs, "ATTITUDE", 1.0)
        assert pos.z < -1.0  # climbed (NED: up is negative)
        assert abs(att.roll - 0.1) < 0.02 and abs(att.pitch) < 0.02 and abs(att.yaw - 0.3) < 0.02
        motors = wait_for(gcs, "ACTUATOR_OUTPUT_STATUS", 1.0)
        assert motors.active == 0b1111 and all(0.0 < c <= 1.0 for c in motors.actuator[:4])
        assert wait_for(gcs, "EXTENDED_SYS_STATE", 2.0).landed_state == M.MAV_LANDED_STATE_IN_AIR


def test_hold_without_thrust_on_the_ground_is_not_reported_as_done():
    """The quadrotor on the ground cannot tilt on its hover thrust alone: `gcs hold` must not exit 0."""
    import subprocess
    import sys

    with Pair("quad_x_ppc.toml") as pair:
        pair.connect().close()
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "ppc_mav.cli",
                "gcs",
                "--url",
                f"udpin:127.0.0.1:{pair.api_port}",
                "hold",
                "--roll",
                "10",
                "--seconds",
                "2",
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert r.returncode == 1, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ppc-mav gcs: the vehicle did not reach the attitude held: roll"), (
        lines
    )
    assert "give --thrust" in lines[0], lines
    assert "disarm: accepted" in r.stdout, r.stdout  # and it was left as it was found
