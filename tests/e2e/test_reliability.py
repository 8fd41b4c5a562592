"""Reliability over real sockets and real processes: stopping everything with
a signal while recording, pre-arm checks and forced arming, frames the codec
must drop, who gets telemetry, failsafe reaction times, and lost actuator
messages in real time (a measurement, printed)."""

from __future__ import annotations

import hashlib
import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M
from pymavlink.generator.mavcrc import x25crc

from ppc_mav.analysis.from_log import read_log
from ppc_mav.analysis.metrics import compute_metrics
from ppc_mav.autopilot import modes
from ppc_mav.autopilot.params import INT32, REAL32, decode_value, encode_value
from ppc_mav.gcs import tlog

from . import failsafe_times
from .pair import (
    CONFIGS,
    Pair,
    _instances,
    alive,
    answer,
    child_processes,
    config_with,
    drain,
    log_dir_args,
    read_with_pymavlink,
    wait_for,
)

pytestmark = pytest.mark.timeout(120)
CLI = [sys.executable, "-m", "ppc_mav.cli"]
ARM, FORCE = M.MAV_CMD_COMPONENT_ARM_DISARM, 21196


def read_line(stream, timeout: float, what: str) -> str:
    ready, _, _ = select.select([stream], [], [], timeout)
    if not ready:
        raise TimeoutError(f"{what} said nothing in {timeout} s")
    return stream.readline()


def wait_records(path, n: int, kinds: set[int] = frozenset(), timeout: float = 20.0) -> int:
    """Until the tlog at ``path`` has ``n`` records, among them the message ids ``kinds``; how many it had."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists():
            records, _ = tlog.scan(path.read_bytes())
            if len(records) >= n and kinds <= {tlog.frame_ids(f)[2] for _, f in records}:
                return len(records)
        time.sleep(0.1)
    raise TimeoutError(f"{path}: fewer than {n} records with ids {sorted(kinds)} after {timeout} s")


# -- a signal stops the recording pair and the recorder; every log is whole ------------------


@pytest.mark.parametrize("how", ["ctrl-c", "sigterm"])
def test_a_signal_stops_pair_and_recorder_and_leaves_complete_logs(tmp_path, how):
    npz, flight = tmp_path / "sitl.npz", tmp_path / "flight.tlog"
    pair = Pair(extra=["--record", str(npz)])
    # the launcher leads a process group and the recorder joins it: a
    # terminal's Ctrl-C reaches the whole group, as killpg does here
    pair.proc = subprocess.Popen(pair.cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, process_group=0)
    recorder = None
    try:
        recorder = subprocess.Popen(
            CLI + ["log", "--out", str(flight), "--listen", "127.0.0.1:14550", "--instance", str(pair.instance)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            process_group=pair.proc.pid,
        )
        line = read_line(recorder.stderr, 20.0, "the recorder")
        assert f"listening on udp 127.0.0.1:{pair.gcs_port}" in line, line
        seen = wait_records(flight, 300, {M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_PARAM_VALUE})
        children = child_processes(pair.proc.pid)
        assert sorted(" autopilot " in c for c in children.values()) == [False, True], children
        if how == "ctrl-c":
            os.killpg(pair.proc.pid, signal.SIGINT)
        else:
            pair.proc.send_signal(signal.SIGTERM)
            recorder.send_signal(signal.SIGTERM)
        out, _ = pair.proc.communicate(timeout=20)
        _, err = recorder.communicate(timeout=20)
    finally:
        for p in (pair.proc, recorder):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert pair.proc.returncode == 0, out
    assert recorder.returncode == 0 and "stopped, wrote" in err, err
    left = [pid for pid in children if alive(pid)]
    assert left == [], f"children still running after the launcher exited: {[children[p] for p in left]}"
    assert "autopilot stopped" in out and "sitl stopped" in out and f"sitl: wrote {npz}" in out, out

    data = flight.read_bytes()
    records, good = tlog.scan(data)
    assert good == len(data), f"{len(data) - good} bytes of garbage after the last whole record"
    msgs = read_with_pymavlink(flight)
    # everything on disk before the signal is still there, and all of it reads
    assert len(msgs) == len(records) >= seen and "BAD_DATA" not in {m.get_type() for m in msgs}
    assert {"HEARTBEAT", "PARAM_VALUE", "DEBUG_FLOAT_ARRAY"} <= {m.get_type() for m in msgs}

    rec = np.load(npz)
    assert set(rec.files) == {"t", "u", "x", "actuator_sha256"}
    n = len(rec["u"])
    assert n > 500 and rec["x"].shape == (n, 6) and rec["t"].shape == (n,)
    np.testing.assert_allclose(np.diff(rec["t"]), 1e-3)
    assert str(rec["actuator_sha256"]) == hashlib.sha256(rec["u"].tobytes()).hexdigest()
    print(f"\n{how}: tlog {len(msgs)} messages, SITL record {n} steps, children {sorted(children)} gone")


# -- failsafe reaction times ----------------------------------------------------------------


def test_failsafes_react_after_their_timeout_and_within_a_step_or_a_tick():
    with Pair() as pair:
        conn = failsafe_times.connect(pair)
        try:
            figures = [failsafe_times.offboard_loss(conn, 0.5), failsafe_times.ground_station_loss(conn, 1.0)]
            quiet, (force_acks, force_texts) = failsafe_times.sitl_link_quiet(pair, conn)
            figures.append(quiet)
        finally:
            conn.close()
    print()
    for r in figures:
        print(r.line())
    for r in figures:
        assert r.within, r.line()
    # with no physics link, even a forced arm is refused
    assert force_acks == [REJECTED] and "PreArm: SITL link lost" in force_texts, (force_acks, force_texts)


def test_sitl_link_lost_in_the_air_holds_and_the_heartbeat_says_so():
    """SIM_LOSS_ACT = 1 (the default): armed, the SITL stopped (SIGSTOP), the
    vehicle announces the failsafe and its heartbeat, still sent on the wall
    clock, shows HOLD and a critical system state; it stays armed."""
    with Pair() as pair:
        conn = failsafe_times.connect(pair)
        try:
            acks, _ = answer(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert acks == [M.MAV_RESULT_ACCEPTED]
            pid = failsafe_times.sim_pid(pair)
            drain(conn)
            os.kill(pid, signal.SIGSTOP)
            try:
                text = wait_for(conn, "STATUSTEXT", 3.0, lambda m: "Failsafe: SITL link lost, HOLD" in m.text)
                beat = wait_for(
                    conn,
                    "HEARTBEAT",
                    3.0,
                    lambda m: m.get_srcComponent() == 1 and m.custom_mode == modes.MODES["AUTO.LOITER"],
                )
            finally:
                os.kill(pid, signal.SIGCONT)
            assert text is not None and beat is not None
            assert beat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            assert beat.system_status == M.MAV_STATE_CRITICAL
            assert wait_for(conn, "STATUSTEXT", 3.0, lambda m: "SITL link regained" in m.text) is not None
        finally:
            conn.close()


# -- lost actuator messages in real time (no lockstep): a measurement -----------------------


def fly_with_actuator_loss(tmp_path, loss: float, seconds: float, seed: int) -> dict:
    """The paper's Case 1 (inverse law) flown as a MISSION in real time, the
    SITL free-running, with ``loss`` of the autopilot's actuator datagrams
    dropped by the impairment proxy. Returns the proxy's counts and the
    funnel figures from the recorded telemetry (the controller's internals
    at 250 Hz)."""
    i = next(_instances)
    config = config_with(
        tmp_path,
        "paper_case1_inverse_law.toml",
        "[autopilot]\nsim_remote_port = 4565  # the proxy, + 10 i\n"
        "sim_state_port = 4560  # states come from the SITL itself\n\n[autopilot.rates]\ninternals = 250.0\n",
    )
    flight = tmp_path / f"loss_{loss:g}.tlog"
    procs = {}
    try:
        procs["proxy"] = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "ppc_mav.mavlink.impair",
                "--listen",
                str(4565 + 10 * i),
                "--vehicle",
                f"127.0.0.1:{4561 + 10 * i}",
                "--tool",
                f"127.0.0.1:{4560 + 10 * i}",
                "--loss",
                str(loss),
                "--seed",
                str(seed),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert "listening" in read_line(procs["proxy"].stderr, 10.0, "the proxy")
        procs["log"] = subprocess.Popen(
            CLI + ["log", "--out", str(flight), "--listen", "127.0.0.1:14550", "--instance", str(i)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert "listening" in read_line(procs["log"].stderr, 20.0, "the recorder")
        procs["autopilot"] = subprocess.Popen(
            CLI + ["autopilot", str(config), "--instance", str(i), "--autostart", "mission", *log_dir_args()],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        assert "autopilot sysid" in read_line(procs["autopilot"].stdout, 30.0, "the autopilot")
        # the SITL takes actuator commands from the proxy, which sits where the autopilot would
        sim_config = config_with(tmp_path, "paper_case1_inverse_law.toml", "[sitl]\nactuator_port = 4565\n")
        sim = subprocess.run(
            CLI + ["sim", str(sim_config), "--instance", str(i), "--no-lockstep", "--duration", str(seconds)],
            capture_output=True,
            text=True,
            timeout=seconds + 30,
            check=False,
        )
        assert sim.returncode == 0, sim.stdout + sim.stderr
    finally:
        outs = {}
        for name, p in procs.items():
            p.send_signal(signal.SIGTERM)
            try:
                outs[name] = p.communicate(timeout=15)[0]
            except subprocess.TimeoutExpired:
                p.kill()
                outs[name] = p.communicate()[0]
    counts = json.loads(outs["proxy"].strip().splitlines()[-1])
    ts, info = read_log(flight)
    metrics = compute_metrics(ts, transient_s=float(ts.t[0]))
    faults = [m.text for m in read_with_pymavlink(flight) if m.get_type() == "STATUSTEXT" and "PPC fault" in m.text]
    # the scenario starts with the yaw error at 0.9 of its bound (9 rad of
    # rho0 = 10), so the first second sets the overall minimum; past it the
    # margin says how the law tracks, not where it began
    settled = ts.t >= ts.t[0] + 1.0
    margin_settled = float(np.min(1.0 - np.abs(ts.z[settled, 0, :]))) if settled.any() else math.nan
    rms_settled = float(np.sqrt(np.mean((ts.y[settled] - ts.yd[settled]) ** 2))) if settled.any() else math.nan
    return {
        "loss": loss,
        "counts": counts,
        "samples": info.ppc_samples,
        "flown_s": info.last_s - info.first_armed_s,
        "min_margin": metrics["min_funnel_margin"],
        "margin_settled": margin_settled,
        "rms_settled": rms_settled,
        "funnel_held": metrics["funnel_held"],
        "faults": faults,
        "diverged": "diverged" in sim.stderr,
    }


def test_lost_actuator_messages_in_real_time_are_measured(tmp_path):
    seconds = 3.0
    rows = [fly_with_actuator_loss(tmp_path, loss, seconds, seed=17 + k) for k, loss in enumerate((0.0, 0.05, 0.2))]
    print(f"\nactuator-message loss, paper Case 1 (inverse law), real time, no lockstep, {seconds:g} s:")
    print(
        f"{'loss':>5} {'datagrams':>9} {'dropped':>8} {'PPC flew':>9} {'min margin':>11} {'after 1 s':>10} "
        f"{'rms e after 1 s':>16} {'held':>5}  fault"
    )
    for r in rows:
        c = r["counts"]
        held = r["funnel_held"] and not r["faults"] and not r["diverged"]
        print(
            f"{r['loss']:>5.0%} {c['in']:>9} {c['dropped'] / c['in']:>8.1%} {r['flown_s']:>8.2f}s "
            f"{r['min_margin']:>11.3f} {r['margin_settled']:>10.3f} {r['rms_settled'] * 1e3:>11.2f} mrad "
            f"{'yes' if held else 'NO':>5}  "
            f"{r['faults'][0] if r['faults'] else ''}"
        )
    for r in rows:
        c = r["counts"]
        # the proxy saw the actuator stream (1 kHz while the vehicle answered: for the whole run, or,
        # when the physics diverged, until then, as the autopilot answers no insane state) and
        # dropped what it was asked to. Free-running, whether the law keeps its bounds, and so
        # whether the unsaturated law's torque diverges the rig, depends on when the commands
        # arrive: the table reports it, and is not judged here.
        answered = r["flown_s"] if r["diverged"] else seconds
        assert c["in"] > 0.6 * answered * 1000, c
        assert c["out"] == c["in"] - c["dropped"], c
        sd = math.sqrt(r["loss"] * (1 - r["loss"]) / c["in"])
        assert abs(c["dropped"] / c["in"] - r["loss"]) <= 4 * sd + 1e-9, (r["loss"], c)
        # the margins come from the flight: internals at 250 Hz while the PPC law flew
        assert r["samples"] >= 0.8 * 250 * r["flown_s"] > 0, r
        assert math.isfinite(r["min_margin"]) and r["min_margin"] < 1.0, r
        assert r["flown_s"] < 1.0 or r["min_margin"] <= r["margin_settled"] < 1.0, r


# The tests below share the module's pair (conftest), which runs until the
# module ends: the timed measurements above come first, so that it does not
# compete with them for the two cores.

# -- pre-arm checks and forced arming, on one pair ------------------------------------------


def set_param(conn, name: str, value, kind=REAL32):
    """(value the vehicle answered with, PARAM_ERROR codes) for one PARAM_SET."""
    drain(conn)
    conn.mav.param_set_send(conn.target_system, conn.target_component, name.encode(), encode_value(value, kind), kind)
    errors, end = [], time.monotonic() + 3.0
    while time.monotonic() < end:
        m = conn.recv_match(type=["PARAM_VALUE", "PARAM_ERROR"], blocking=True, timeout=0.1)
        if m is None:
            continue
        if m.get_type() == "PARAM_ERROR":
            errors.append(m.error)
        elif m.param_id == name:
            return decode_value(m.param_value, kind), errors
    raise TimeoutError(f"no PARAM_VALUE for {name}")


def armed_heartbeat(conn, armed: bool, timeout: float = 3.0):
    return wait_for(
        conn,
        "HEARTBEAT",
        timeout,
        lambda m: m.get_srcComponent() == 1 and bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) == armed,
    )


REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED  # what PX4's commander answers a refused arm with


def test_controller_parameters_that_contradict_each_other_refuse_arming_even_forced(ground):
    assert set_param(ground, "PPC_RHOINF_R", 9.0) == (9.0, [])  # disarmed: kept, so a file loads in any order
    for force in (0, FORCE):
        acks, texts = answer(ground, ARM, 1, force)
        assert acks == [REJECTED], (force, acks, texts)
        assert "PreArm: PPC_RHOINF_R 9 > PPC_RHO0_R 8" in texts, texts
    status = wait_for(ground, "SYS_STATUS", 3.0)
    assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    assert set_param(ground, "PPC_RHO0_R", 10.0) == (10.0, [])
    assert answer(ground, ARM, 1)[0] == [M.MAV_RESULT_ACCEPTED]
    # armed: a set that would break the law in flight is refused, the value kept
    assert set_param(ground, "PPC_RHOINF_R", 11.0) == (9.0, [M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE])
    assert answer(ground, ARM, 0)[0] == [M.MAV_RESULT_ACCEPTED]
    assert set_param(ground, "PPC_RHOINF_R", 0.5)[1] == [] and set_param(ground, "PPC_RHO0_R", 8.0)[1] == []
    assert (
        wait_for(ground, "SYS_STATUS", 3.0, lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
        is not None
    )


@pytest.mark.parametrize(
    "name,value,kind", [("PPC_OBS_A", 8, INT32), ("PPC_SAT_UB", 0.0, REAL32), ("PPC_K2_R", 0.0, REAL32)]
)
def test_a_value_wrong_by_itself_is_refused_when_set(ground, name, value, kind):
    ground.mav.param_request_read_send(ground.target_system, ground.target_component, name.encode(), -1)
    before = wait_for(ground, "PARAM_VALUE", 3.0, lambda m: m.param_id == name)
    kept, errors = set_param(ground, name, value, kind)
    assert kept == decode_value(before.param_value, kind) and errors == [M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE]


def test_a_rate_the_sitl_does_not_run_refuses_arming_force_arms_and_force_disarms_in_flight(ground):
    set_param(ground, "PPC_RATE_HZ", 1500.0)
    try:
        acks, texts = answer(ground, ARM, 1)
        assert acks == [REJECTED] and "PreArm: PPC_RATE_HZ 1500 > SITL rate 1000 Hz" in texts, texts
        acks, texts = answer(ground, ARM, 1, FORCE)
        assert acks == [M.MAV_RESULT_ACCEPTED] and "Armed (forced)" in texts, texts
        assert answer(
            ground, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.AUTO, modes.AUTO_MISSION
        )[0] == [M.MAV_RESULT_ACCEPTED]
        flying = wait_for(ground, "NAMED_VALUE_FLOAT", 3.0, lambda m: m.name == "PPC_ACTIVE" and m.value == 1.0)
        assert flying is not None and armed_heartbeat(ground, True) is not None
        assert answer(ground, ARM, 0, FORCE)[0] == [M.MAV_RESULT_ACCEPTED]  # in flight, mid-mission
        assert armed_heartbeat(ground, False) is not None
    finally:
        answer(ground, ARM, 0, FORCE)
        answer(ground, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.STABILIZED)
        set_param(ground, "PPC_RATE_HZ", 1000.0)
    assert answer(ground, ARM, 1)[0] == [M.MAV_RESULT_ACCEPTED]
    assert answer(ground, ARM, 0)[0] == [M.MAV_RESULT_ACCEPTED]


def test_an_autopilot_and_a_sitl_of_different_airframes_refuse_to_arm():
    instance = next(_instances)
    procs = [
        subprocess.Popen(
            CLI
            + [kind, str(CONFIGS / config), "--instance", str(instance)]
            + (log_dir_args() if kind == "autopilot" else []),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for kind, config in (("autopilot", "quad_x_ppc.toml"), ("sim", "paper_case1_inverse_law.toml"))
    ]
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14550 + instance}", source_system=255, source_component=190)
    try:
        hb = conn.wait_heartbeat(timeout=20)
        assert hb is not None, "no heartbeat from the autopilot"
        conn.target_system, conn.target_component = hb.get_srcSystem(), 1
        acks, texts = answer(conn, ARM, 1)
        assert acks == [REJECTED] and "PreArm: SITL is a rig, not a quadrotor" in texts, texts
    finally:
        conn.close()
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            p.wait(timeout=15)


# -- frames with unknown incompatibility flags or message ids ---------------------------------


def reframe(frame: bytes, *, incompat: int | None = None, msgid: int | None = None) -> bytes:
    """An unsigned MAVLink 2 frame with new incompat flags or message id and a
    valid CRC for the result (CRC extra 0 for an id the dialect does not know)."""
    head = bytearray(frame[:-2])
    if incompat is not None:
        head[2] = incompat
    if msgid is not None:
        head[7:10] = msgid.to_bytes(3, "little")
    mid = int.from_bytes(head[7:10], "little")
    crc = x25crc(bytes(head[1:]))
    crc.accumulate(bytes([M.mavlink_map[mid].crc_extra if mid in M.mavlink_map else 0]))
    return bytes(head) + crc.crc.to_bytes(2, "little")


def test_unknown_incompat_flags_and_message_ids_are_dropped_counted_and_never_acted_on(ground):
    drain(ground)
    before = wait_for(ground, "SYS_STATUS", 3.0)
    mav = M.MAVLink(None, 255, 190)  # MAVLink 2 framing, whatever the connection negotiated
    arm = mav.command_long_encode(ground.target_system, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
    read = mav.param_request_read_encode(ground.target_system, 1, b"PPC_K1_R", -1).pack(mav)
    # each datagram: a crafted arm command with a good CRC, then a good request
    for bad in (reframe(arm, incompat=0x02), reframe(arm, incompat=0x80), reframe(arm, msgid=54321)):
        ground.write(bad + read)
        assert wait_for(ground, "PARAM_VALUE", 3.0, lambda m: m.param_id == "PPC_K1_R") is not None
    acks, _ = answer(ground, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)  # the link works
    assert acks == [M.MAV_RESULT_ACCEPTED]
    assert wait_for(ground, "COMMAND_ACK", 1.0, lambda m: m.command == ARM) is None
    assert armed_heartbeat(ground, False) is not None
    after = wait_for(ground, "SYS_STATUS", 3.0, lambda m: m.errors_count3 >= before.errors_count3 + 2)
    assert after is not None, "SYS_STATUS does not count the frames with unknown incompat flags"
    dropped = {
        "all": after.errors_comm - before.errors_comm,
        "unknown_msgid": after.errors_count2 - before.errors_count2,
        "incompat_flags": after.errors_count3 - before.errors_count3,
    }
    print(f"\ndropped frames by kind (SYS_STATUS): {dropped}")
    assert dropped == {"all": 3, "unknown_msgid": 1, "incompat_flags": 2}


# -- telemetry only to the configured endpoints ------------------------------------------------


def test_a_datagram_from_an_unknown_address_never_makes_it_a_destination(pair, ground):
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    api = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    api.bind(("127.0.0.1", pair.api_port))  # the offboard API's configured endpoint
    try:
        mav = M.MAVLink(None, 77, 190)
        hello = (
            mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)
            + mav.param_request_read_encode(pair.sysid, 1, b"PPC_K1_R", -1).pack(mav)
            + mav.command_long_encode(
                pair.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
            ).pack(mav)
        )
        drain(ground)
        for port in (18570 + pair.instance, 14580 + pair.instance):  # the ground and API links
            stranger.sendto(hello, ("127.0.0.1", port))
        # the requests are answered -- at the configured endpoints
        ack = wait_for(ground, "COMMAND_ACK", 3.0, lambda m: m.target_system == 77)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        api_codec = M.MAVLink(None)
        api.settimeout(3.0)
        api_acks = []
        end = time.monotonic() + 3.0
        while not api_acks and time.monotonic() < end:
            data = api.recv(65535)
            api_acks = [
                m
                for m in (api_codec.parse_buffer(data) or [])
                if m.get_type() == "COMMAND_ACK" and m.target_system == 77
            ]
        assert api_acks, "the API link did not answer at its configured endpoint"
        stranger.settimeout(2.5)  # telemetry runs at 50 Hz: 2.5 s would bring over 100 datagrams
        try:
            data, addr = stranger.recvfrom(65535)
        except TimeoutError:
            pass
        else:
            pytest.fail(f"the stranger got {len(data)} bytes from {addr}: it became a destination")
    finally:
        stranger.close()
        api.close()


def test_states_from_anyone_but_the_sitl_are_ignored(pair, ground):
    """A stranger on the machine sends the autopilot's SITL port well-formed
    states: a 0.3 rad roll, time stamps an hour ahead. Taken, they would show
    in the vehicle's ATTITUDE and stall the real SITL's states as old; they
    are dropped, and the vehicle flies on with the SITL's."""
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    try:
        mav = M.MAVLink(None, pair.sysid, 1)
        before = wait_for(ground, "ATTITUDE", 5.0, lambda m: True)
        assert before is not None
        for k in range(200):
            t_us = 3_600_000_000 + 1000 * k
            forged = mav.attitude_encode(t_us // 1000, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav) + mav.system_time_encode(
                t_us, t_us // 1000
            ).pack(mav)
            stranger.sendto(forged, ("127.0.0.1", 4561 + 10 * pair.instance))
            time.sleep(0.001)
        drain(ground)
        later = [wait_for(ground, "ATTITUDE", 3.0, lambda m: True) for _ in range(20)]
        assert all(m is not None for m in later)
        assert all(abs(m.roll - 0.3) > 1e-3 for m in later), [m.roll for m in later]
        assert all(abs(m.roll - before.roll) < 0.1 for m in later), [m.roll for m in later]
        stamps = [m.time_boot_ms for m in later]
        assert stamps == sorted(stamps) and stamps[-1] > before.time_boot_ms and stamps[-1] < 3_600_000
    finally:
        stranger.close()
