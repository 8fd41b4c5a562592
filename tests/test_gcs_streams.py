"""The ground client's pure parts, without sockets: the setpoint streams, the
CSV format and its errors, the degree conversion at the command line, and the
client's command retry and setpoint encoding against a scripted connection."""

from __future__ import annotations

import math
import struct
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink import mavutil

from ppc_mav.gcs import client, streams
from ppc_mav.gcs.cli import UsageError, build_parser, build_stream, main
from ppc_mav.trajectories import paper_reference
from sitl.frames import quat_to_euler

M = mavutil.mavlink
D = math.radians


# ---------------------------------------------------------------------- streams
@pytest.mark.parametrize("t", [0.0, 0.3, 1.7, 12.5])
def test_paper_stream_is_the_papers_reference(t):
    sp = streams.paper().at(t)
    assert sp.euler_rad == pytest.approx(tuple(paper_reference().derivatives(t, 0)[0]), abs=1e-15)
    assert sp.euler_rad == pytest.approx(
        (0.25 * math.sin(t), 0.25 * math.sin(t), math.sin(t) + 0.5 * math.sin(10 * t / 7)), abs=1e-12
    )
    assert sp.thrust is None and streams.paper(0.4).at(t).thrust == 0.4


def test_step_holds_before_then_after_t0():
    s = streams.Step((0.1, -0.2, 0.3), t0_s=2.0, before=(0.0, 0.0, 1.0), thrust=0.5)
    assert s.at(0.0).euler_rad == (0.0, 0.0, 1.0)
    assert s.at(1.999).euler_rad == (0.0, 0.0, 1.0)
    assert s.at(2.0).euler_rad == (0.1, -0.2, 0.3)
    assert s.at(100.0) == streams.Setpoint(0.1, -0.2, 0.3, 0.5)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(value=(0.1, 0.2)),
        dict(value=(math.nan, 0, 0)),
        dict(value=(0, 0, 0), t0_s=-1.0),
        dict(value=(0, 0, 0), thrust=1.5),
        dict(value=(0, 0, 0), thrust=-0.1),
    ],
)
def test_step_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        streams.Step(**kwargs)


def test_sine_uses_hertz_per_axis_and_offsets():
    s = streams.sine((0.1, 0.2, 0.0), (0.5, 0.25, 1.0), offset_rad=(0.0, 0.0, 2.0))
    assert s.at(0.0).euler_rad == pytest.approx((0.0, 0.0, 2.0))
    # a quarter period of each: 0.5 s at 0.5 Hz, 1 s at 0.25 Hz
    assert s.at(0.5).roll_rad == pytest.approx(0.1)
    assert s.at(1.0).pitch_rad == pytest.approx(0.2)
    assert s.at(1.0).roll_rad == pytest.approx(0.0, abs=1e-12)  # half a period
    assert s.at(0.7).yaw_rad == 2.0


@pytest.mark.parametrize(
    "args", [((0.1, 0.1), (1, 1, 1)), ((0.1, 0.1, 0.1), (1, -1, 1)), ((0.1, math.inf, 0.1), (1, 1, 1))]
)
def test_sine_rejects_bad_values(args):
    with pytest.raises(ValueError):
        streams.sine(*args)


def test_table_interpolates_linearly_and_holds_beyond_its_ends():
    t = streams.Table(
        np.array([0.0, 1.0, 3.0]), np.array([[0, 0, 0], [1, 2, 3], [3, 2, 1]], dtype=float), np.array([0.2, 0.4, 0.6])
    )
    assert t.duration_s == 3.0
    assert t.at(-1.0).euler_rad == (0.0, 0.0, 0.0)
    assert t.at(0.5) == streams.Setpoint(0.5, 1.0, 1.5, pytest.approx(0.3))
    assert t.at(2.0).euler_rad == pytest.approx((2.0, 2.0, 2.0))
    assert t.at(1.0).euler_rad == (1.0, 2.0, 3.0)  # the knots themselves
    assert t.at(3.0).euler_rad == (3.0, 2.0, 1.0) and t.at(9.0).euler_rad == (3.0, 2.0, 1.0)
    one = streams.Table(np.array([0.5]), np.array([[1.0, 2.0, 3.0]]))
    assert one.at(0.0).euler_rad == one.at(7.0).euler_rad == (1.0, 2.0, 3.0) and one.at(0.0).thrust is None


def test_table_rejects_times_not_increasing():
    with pytest.raises(ValueError, match="increasing"):
        streams.Table(np.array([0.0, 0.0]), np.zeros((2, 3)))


# ---------------------------------------------------------------------- the CSV format
def test_csv_angles_are_degrees_and_come_out_in_radians():
    table = streams.parse_csv("t_s,roll_deg,pitch_deg,yaw_deg\n0,0,0,0\n2,10,-20,180\n")
    assert table.at(2.0).euler_rad == pytest.approx((D(10), D(-20), math.pi))
    assert table.at(1.0).euler_rad == pytest.approx((D(5), D(-10), D(90)))
    assert table.thrust is None and table.at(1.0).thrust is None


def test_csv_thrust_column_comments_blank_lines_and_spaces():
    text = "# an attitude table\n\nt_s, roll_deg, pitch_deg, yaw_deg, thrust\n0, 0, 0, 0, 0.5\n\n# later\n1, 0, 0, 0, 0.7\n"
    table = streams.parse_csv(text)
    assert table.at(0.5).thrust == pytest.approx(0.6)
    assert list(table.t_s) == [0.0, 1.0]


def test_yaw_interpolates_as_written_so_unwrapped_values_turn_the_short_way():
    table = streams.parse_csv("t_s,roll_deg,pitch_deg,yaw_deg\n0,0,0,170\n1,0,0,190\n")
    assert table.at(0.5).yaw_rad == pytest.approx(math.pi)


HEADER = "t_s,roll_deg,pitch_deg,yaw_deg\n"


@pytest.mark.parametrize(
    "text, line, words",
    [
        ("", 0, "empty"),
        ("\n# only a comment\n", 0, "empty"),
        (HEADER, 0, "no rows"),
        ("0,0,0,0\n1,0,0,0\n", 1, "header"),
        ("time,roll,pitch,yaw\n0,0,0,0\n", 1, "header"),
        ("t_s,pitch_deg,roll_deg,yaw_deg\n0,0,0,0\n", 1, "header"),
        (HEADER + "0,0,0,0\n1,0,0\n", 3, "3 columns"),
        (HEADER + "0,0,0,0\n1,0,0,0,0.5\n", 3, "5 columns"),
        (HEADER + "0,0,0,0\n\n1,abc,0,0\n", 4, "roll_deg: 'abc' is not a number"),
        (HEADER + "0,0,nan,0\n", 2, "pitch_deg"),
        (HEADER + "0,0,0,inf\n", 2, "yaw_deg"),
        (HEADER + "0,0,0,0\n2,0,0,0\n1,0,0,0\n", 4, "does not increase"),
        (HEADER + "0,0,0,0\n0,0,0,0\n", 3, "does not increase"),
        (HEADER + "-1,0,0,0\n", 2, "negative"),
        ("t_s,roll_deg,pitch_deg,yaw_deg,thrust\n0,0,0,0,0.5\n1,0,0,0,1.2\n", 3, "thrust"),
    ],
)
def test_malformed_csv_names_the_line(text, line, words):
    with pytest.raises(streams.TrajectoryFileError) as err:
        streams.parse_csv(text, "traj.csv")
    assert err.value.line == line and err.value.path == "traj.csv"
    assert words in str(err.value)
    assert str(err.value).startswith(f"traj.csv:{line}: " if line else "traj.csv: ")


def test_load_csv_reads_a_file_and_reports_a_missing_one(tmp_path):
    f = tmp_path / "a.csv"
    f.write_text(HEADER + "0,1,2,3\n")
    assert streams.load_csv(f).at(0.0).euler_rad == pytest.approx((D(1), D(2), D(3)))
    with pytest.raises(streams.TrajectoryFileError, match="cannot read"):
        streams.load_csv(tmp_path / "missing.csv")


def test_with_thrust_fills_in_only_where_the_stream_has_none():
    table = streams.parse_csv(HEADER + "0,0,0,0\n")
    assert streams.WithThrust(table, 0.3).at(0.0).thrust == 0.3
    with_column = streams.parse_csv("t_s,roll_deg,pitch_deg,yaw_deg,thrust\n0,0,0,0,0.6\n")
    assert streams.WithThrust(with_column, 0.3).at(0.0).thrust == 0.6


# ---------------------------------------------------------------------- degrees at the command line
def parse(*argv):
    return build_parser().parse_args(list(argv))


def test_hold_converts_degrees_and_keeps_the_heading_when_no_yaw_is_given():
    sp = build_stream(parse("hold", "--roll", "10", "--pitch", "-5"), heading_rad=1.25).at(0.0)
    assert sp.euler_rad == pytest.approx((D(10), D(-5), 1.25)) and sp.thrust is None
    sp = build_stream(parse("hold", "--yaw", "90", "--thrust", "0.6"), heading_rad=1.25).at(3.0)
    assert sp.euler_rad == pytest.approx((0.0, 0.0, math.pi / 2)) and sp.thrust == 0.6


def test_fly_step_is_level_at_the_heading_then_steps():
    s = build_stream(parse("fly", "step", "--roll", "20", "--step-at", "2"), heading_rad=0.5)
    assert s.at(1.9).euler_rad == (0.0, 0.0, 0.5)
    assert s.at(2.0).euler_rad == pytest.approx((D(20), 0.0, 0.5))


def test_fly_sine_takes_degrees_and_hertz():
    s = build_stream(parse("fly", "sine", "--amplitude-deg", "8", "--frequency-hz", "0.25"), heading_rad=0.5)
    sp = s.at(1.0)  # a quarter period
    assert sp.euler_rad == pytest.approx((D(8), D(8), 0.5))  # one amplitude: roll and pitch
    s = build_stream(parse("fly", "sine", "--amplitude-deg", "1", "2", "3", "--frequency-hz", "0.25"))
    assert s.at(1.0).euler_rad == pytest.approx((D(1), D(2), D(3)))


def test_fly_csv_and_paper(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text(HEADER + "0,0,0,0\n4,40,0,0\n")
    s = build_stream(parse("fly", "csv", "--file", str(f), "--thrust", "0.5"))
    assert s.duration_s == 4.0 and s.at(1.0) == streams.Setpoint(pytest.approx(D(10)), 0.0, 0.0, 0.5)
    assert build_stream(parse("fly", "paper")).at(1.0).roll_rad == pytest.approx(0.25 * math.sin(1.0))


@pytest.mark.parametrize(
    "argv, words",
    [
        (("fly", "paper", "--file", "x.csv"), "--file"),
        (
            (
                "fly",
                "csv",
            ),
            "--file",
        ),
        (("fly", "csv", "--file", "x.csv", "--roll", "3"), "--roll"),
        (("fly", "sine", "--amplitude-deg", "1", "2"), "one value or three"),
        (("fly", "step", "--frequency-hz", "1"), "--frequency-hz"),
    ],
)
def test_options_that_do_not_belong_are_usage_errors(argv, words):
    with pytest.raises(UsageError, match=words):
        build_stream(parse(*argv))


@pytest.mark.parametrize(
    "argv",
    [
        ["hold", "--rate-hz", "1"],
        ["hold", "--thrust", "2"],
        ["hold", "--seconds", "0"],
        ["fly", "loop"],
        ["param", "set", "X"],
        [],
    ],
)
def test_bad_options_exit_with_code_2(argv, capsys):
    assert main(argv) == 2


def test_malformed_csv_fails_before_any_mavlink(tmp_path, capsys):
    f = tmp_path / "bad.csv"
    f.write_text(HEADER + "0,0,0,0\n1,0,zero,0\n")
    # a port nobody sends to: the file is refused before the client even listens
    assert main(["--url", "udpin:127.0.0.1:9", "--timeout", "30", "fly", "csv", "--file", str(f)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"ppc-mav gcs: {f}:3: pitch_deg: 'zero' is not a number"]


# ---------------------------------------------------------------------- the client against a scripted link
def test_ack_text_in_words():
    assert client.ack_text(M.MAV_RESULT_ACCEPTED) == "accepted"
    assert client.ack_text(M.MAV_RESULT_DENIED) == "denied"
    assert client.ack_text(M.MAV_RESULT_UNSUPPORTED) == "unsupported"
    assert client.ack_text(M.MAV_RESULT_TEMPORARILY_REJECTED) == "temporarily rejected"
    assert client.ack_text(M.MAV_RESULT_FAILED) == "failed"
    assert client.ack_text(M.MAV_RESULT_IN_PROGRESS) == "in progress"
    assert client.ack_text(77) == "result 77"


class Msg(SimpleNamespace):
    def get_type(self):
        return self.kind

    def get_srcSystem(self):
        return getattr(self, "src", (7, 1))[0]

    def get_srcComponent(self):
        return getattr(self, "src", (7, 1))[1]


class ScriptedLink:
    """Stands in for a pymavlink connection: records what is sent, answers from a script."""

    def __init__(self, answer=lambda kind, args: []):
        self.sent = []
        self.inbox = []
        self.answer = answer
        self.mav = self

    def __getattr__(self, name):
        if not name.endswith("_send"):
            raise AttributeError(name)
        kind = name[: -len("_send")]

        def send(*args):
            self.sent.append((kind, args))
            self.inbox.extend(self.answer(kind, args))

        return send

    def recv_match(self, blocking=False, timeout=None):
        return self.inbox.pop(0) if self.inbox else None

    def close(self):
        pass


def vehicle(link, base_mode=M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
    hb = Msg(kind="HEARTBEAT", base_mode=base_mode, custom_mode=0, autopilot=M.MAV_AUTOPILOT_PX4)
    return client.Vehicle(link, "scripted", hb)


def ack(cmd, result):
    return Msg(kind="COMMAND_ACK", command=cmd, result=result, target_system=255, target_component=190)


def commands(link):
    return [args for kind, args in link.sent if kind == "command_long"]


def test_command_is_resent_with_the_confirmation_counter_until_acked():
    def answer(kind, args):
        return [ack(args[2], M.MAV_RESULT_ACCEPTED)] if kind == "command_long" and args[3] == 2 else []

    link = ScriptedLink(answer)
    got = vehicle(link).command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, retries=3, timeout_s=0.02)
    assert got.result == M.MAV_RESULT_ACCEPTED
    assert [(c[0], c[1], c[2], c[3], c[4]) for c in commands(link)] == [(7, 1, 400, n, 1.0) for n in range(3)]


def test_no_ack_is_a_timeout_and_a_refusal_is_typed():
    link = ScriptedLink()
    with pytest.raises(client.CommandTimeout) as err:
        vehicle(link).command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, retries=2, timeout_s=0.01)
    assert err.value.attempts == 2 and len(commands(link)) == 2
    link = ScriptedLink(lambda kind, args: [ack(args[2], M.MAV_RESULT_DENIED)] if kind == "command_long" else [])
    with pytest.raises(client.CommandDenied) as err:
        vehicle(link).disarm()
    e = err.value
    assert (e.command_name, e.result_name, e.params) == ("MAV_CMD_COMPONENT_ARM_DISARM", "denied", (0, 0))
    assert str(e) == "MAV_CMD_COMPONENT_ARM_DISARM(0, 0): denied"


def test_an_ack_for_someone_else_or_another_command_is_not_ours():
    def answer(kind, args):
        if kind != "command_long":
            return []
        other = ack(args[2], M.MAV_RESULT_DENIED)
        other.target_component = 0 + 191
        return [ack(511, M.MAV_RESULT_DENIED), other, ack(args[2], M.MAV_RESULT_ACCEPTED)]

    assert vehicle(ScriptedLink(answer)).arm().result == M.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize(
    "name, armed, expected",
    [
        ("STABILIZED", False, (1, 7, 0)),
        ("offboard", True, (129, 6, 0)),
        ("HOLD", False, (1, 4, 3)),
        ("AUTO.LOITER", True, (129, 4, 3)),
        ("MISSION", False, (1, 4, 4)),
        ("AUTO.MISSION", False, (1, 4, 4)),
    ],
)
def test_set_mode_sends_px4_main_and_sub_modes(name, armed, expected):
    link = ScriptedLink(lambda kind, args: [ack(args[2], 0)] if kind == "command_long" else [])
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    vehicle(link, base).set_mode(name)
    (cmd,) = commands(link)
    assert cmd[2] == M.MAV_CMD_DO_SET_MODE and cmd[4:7] == tuple(float(v) for v in expected)


def test_unknown_mode_is_refused_before_sending():
    link = ScriptedLink()
    with pytest.raises(client.UnknownMode, match="ACRO"):
        vehicle(link).set_mode("ACRO")
    assert link.sent == [] or all(kind == "heartbeat" for kind, _ in link.sent)


def param_value(name, value, ptype, index=0, count=1):
    return Msg(
        kind="PARAM_VALUE", param_id=name, param_value=value, param_type=ptype, param_index=index, param_count=count
    )


def test_set_param_uses_the_reported_type_and_bytewise_int32():
    table = {"PPC_OBS_A": (9, client.INT32), "PPC_K1_R": (60.0, client.REAL32)}

    def answer(kind, args):
        if kind == "param_request_read":
            name = args[2].decode()
            value, ptype = table[name]
            return [param_value(name, client.encode_value(value, ptype), ptype)]
        if kind == "param_set":
            name, carried, ptype = args[2].decode(), args[3], args[4]
            table[name] = (client.decode_value(carried, ptype), ptype)
            return [param_value(name, carried, ptype)]
        return []

    link = ScriptedLink(answer)
    v = vehicle(link)
    assert v.set_param("PPC_OBS_A", 7.0) == 7 and table["PPC_OBS_A"] == (7, client.INT32)
    ((_, set_args),) = [s for s in link.sent if s[0] == "param_set"]
    assert struct.unpack("<i", struct.pack("<f", set_args[3]))[0] == 7 and set_args[4] == client.INT32
    assert v.set_param("PPC_K1_R", 55) == 55.0 and isinstance(v.get_param("PPC_K1_R"), float)
    with pytest.raises(ValueError, match="INT32"):
        v.set_param("PPC_OBS_A", 7.5)


def test_a_refused_set_raises_with_the_value_kept_and_the_reason():
    def answer(kind, args):
        if kind in ("param_request_read", "param_set"):
            return [Msg(kind="STATUSTEXT", text="PPC_K1_R: -1.0 outside [1e-06, 1e+07]")] * (kind == "param_set") + [
                param_value("PPC_K1_R", 55.0, client.REAL32)
            ]
        return []

    with pytest.raises(client.ParamRefused) as err:
        vehicle(ScriptedLink(answer)).set_param("PPC_K1_R", -1)
    e = err.value
    assert (e.name, e.requested, e.kept) == ("PPC_K1_R", -1.0, 55.0) and "outside" in e.reason
    assert str(e).startswith("parameter PPC_K1_R: the vehicle refused -1 and kept 55")


def test_list_params_rerequests_the_missing_indices():
    names = ["A", "B", "C", "D"]

    def answer(kind, args):
        if kind == "param_request_list":  # index 2 is lost on the way
            return [param_value(n, float(i), client.REAL32, i, 4) for i, n in enumerate(names) if i != 2]
        if kind == "param_request_read" and args[3] == 2:
            return [param_value("C", 2.0, client.REAL32, 2, 4)]
        return []

    link = ScriptedLink(answer)
    assert vehicle(link).list_params(timeout_s=2.0, gap_s=0.01) == {"A": 0.0, "B": 1.0, "C": 2.0, "D": 3.0}
    assert [args[3] for kind, args in link.sent if kind == "param_request_read"] == [2]


def test_send_attitude_quaternion_and_type_mask():
    link = ScriptedLink()
    v = vehicle(link)
    v.send_attitude(D(10), D(-5), D(20), 0.5)
    v.send_attitude(0.1, 0.2, 0.3, None, body_rates_rad_s=(0.01, 0.02, 0.03))
    (_, a), (_, b) = [s for s in link.sent if s[0] == "set_attitude_target"]
    assert a[1:4] == (7, 1, 7) and a[8] == 0.5  # target, type_mask 7: rates ignored; thrust
    assert quat_to_euler(a[4]) == pytest.approx((D(10), D(-5), D(20)))
    assert b[3] == client.IGNORE_THRUST and b[5:8] == (0.01, 0.02, 0.03)
    with pytest.raises(ValueError, match="thrust"):
        v.send_attitude(0, 0, 0, 1.5)


def test_a_stream_keeps_sending_while_the_client_waits():
    link = ScriptedLink()
    v = vehicle(link)
    v.start_stream(lambda: v.send_attitude(0.0, 0.0, 0.0), rate_hz=50.0)
    v.poll(0.2)
    v.stop_stream()
    n = sum(kind == "set_attitude_target" for kind, _ in link.sent)
    assert 8 <= n <= 12
    with pytest.raises(ValueError, match="2 Hz"):
        v.start_stream(lambda: None, rate_hz=1.0)


def test_an_unknown_mode_name_exits_2_before_waiting_for_a_vehicle(capsys):
    # a port nobody sends to and a long timeout: the name is refused first
    assert main(["--url", "udpin:127.0.0.1:9", "--timeout", "30", "mode", "FOO"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ppc-mav gcs: unknown mode 'FOO': one of STABILIZED"), err


def test_a_hold_is_missed_only_beyond_the_tolerance():
    from ppc_mav.gcs.cli import _missed

    at = client.Attitude(math.radians(0.5), 0.0, math.radians(179.5), 0)
    sp = SimpleNamespace(roll_rad=math.radians(10.0), pitch_rad=0.0, yaw_rad=math.radians(-179.5))
    assert _missed(at, sp, 2.0) == "roll 0.5 deg against 10.0 deg"  # yaw 1 deg apart across +-180
    assert _missed(at, SimpleNamespace(roll_rad=math.radians(1.5), pitch_rad=0.0, yaw_rad=at.yaw_rad), 2.0) is None


def test_a_taken_listening_port_names_its_holder(capsys):
    import os
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        assert main(["--url", f"udpin:127.0.0.1:{port}", "--timeout", "30", "arm"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"in use by pid {os.getpid()} (" in err[0], err
