"""The vehicle's onboard log in memory: what it writes when (SDLOG_MODE), and the log
protocol through the handler table, paced on the wall clock. Over real sockets and
processes: tests/e2e/test_onboard_log_flight.py."""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as M
from pyulog import ULog
from test_vehicle import Harness, param_set

from ppc_mav.autopilot import flightlog


def _arm(h, arm=True):
    h.send(h.gcs.mav.command_long_encode(h.v.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, float(arm), 0, 0, 0, 0, 0, 0))
    assert [a.result for a in h.take("COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]


def test_one_file_per_arming_with_every_step_parameters_and_texts(tmp_path):
    h = Harness(log_dir=str(tmp_path / "log"))
    assert h.v.params["SDLOG_MODE"] == 0  # PX4's default: from arming to disarming
    h.states(0.05)
    assert not list((tmp_path / "log").glob("*/*.ulg"))  # nothing before arming
    _arm(h)
    h.states(0.3)
    h.send(h.gcs.mav.param_set_encode(h.v.sysid, 1, b"REF_FILT_W", 12.0, M.MAV_PARAM_TYPE_REAL32))
    h.send(h.gcs.mav.param_set_encode(h.v.sysid, 1, b"PPC_K1_R", -5.0, M.MAV_PARAM_TYPE_REAL32))  # refused
    h.v.statustext(M.MAV_SEVERITY_WARNING, "a warning for the log")
    h.states(0.2)
    _arm(h, False)
    h.states(0.05)
    [path] = (tmp_path / "log").glob("*/*.ulg")
    ulog = ULog(str(path))
    assert not ulog.file_corruption
    internals = ulog.get_dataset("ppc_internals").data
    assert len(internals["timestamp"]) == 500 and np.all(np.diff(internals["timestamp"]) == 1000)
    assert [(name, value) for _t, name, value in ulog.changed_parameters] == [("REF_FILT_W", 12.0)]
    assert ulog.initial_parameters["SDLOG_MODE"] == 0 and ulog.initial_parameters["REF_FILT_W"] == 10.0
    # STATUSTEXTs as logged strings, the severity as the syslog level (PX4 writes it as '0' + level)
    messages = [(m.log_level_str(), m.message) for m in ulog.logged_messages]
    assert messages[0] == ("INFO", "Armed") and ("WARNING", "a warning for the log") in messages
    assert [s for s in ulog.get_dataset("vehicle_status").data["arming_state"]] == [2, 1]
    _arm(h)
    h.states(0.01)
    _arm(h, False)
    assert len(list((tmp_path / "log").glob("*/*.ulg"))) == 2


def test_sdlog_mode_is_a_parameter_that_takes_effect_at_the_next_arming(tmp_path):
    h = Harness(log_dir=str(tmp_path / "log"), sdlog_mode=2)
    h.states(0.05)
    assert h.v.flight_log.logging  # 2: from boot
    assert param_set(h, "SDLOG_MODE", 9, M.MAV_PARAM_TYPE_INT32)[0] == 2  # PX4's values only
    h.v.close()  # the process's end
    assert not h.v.flight_log.logging
    g = Harness(log_dir=str(tmp_path / "off"))
    g.states(0.01)
    assert param_set(g, "SDLOG_MODE", -1, M.MAV_PARAM_TYPE_INT32) == (-1, [])
    _arm(g)
    g.states(0.05)
    assert not g.v.flight_log.logging and not (tmp_path / "off").exists()
    _arm(g, False)
    assert param_set(g, "SDLOG_MODE", 2, M.MAV_PARAM_TYPE_INT32) == (2, [])
    _arm(g)
    g.states(0.05)
    _arm(g, False)
    g.states(0.05)
    assert g.v.flight_log.logging  # 2: from that arming to the end of the process
    g.v.close()
    [path] = (tmp_path / "off").glob("*/*.ulg")
    # opened as at boot (disarmed), then the arming and the disarming
    assert list(ULog(str(path)).get_dataset("vehicle_status").data["arming_state"]) == [1, 2, 1]


def test_the_log_protocol_goes_through_the_handlers_and_is_paced(tmp_path):
    h = Harness(log_dir=str(tmp_path / "log"))
    h.states(0.01)
    _arm(h)
    h.states(1.0)
    _arm(h, False)
    [path] = (tmp_path / "log").glob("*/*.ulg")
    size = path.stat().st_size
    h.send(h.gcs.mav.log_request_list_encode(h.v.sysid + 1, 1, 0, 0xFFFF))  # another vehicle's
    assert h.take("LOG_ENTRY") == []
    h.send(h.gcs.mav.log_request_list_encode(h.v.sysid, 1, 0, 0xFFFF))
    [entry] = h.take("LOG_ENTRY")
    assert (entry.id, entry.num_logs, entry.size) == (0, 1, size)
    h.send(h.gcs.mav.log_request_data_encode(h.v.sysid, 1, 0, 0, 0xFFFFFFFF))
    data = bytearray()
    # the answer to the request, then the wall clock in 10 ms ticks, as the process polls while a transfer runs
    wall, sent_per_s = 0.0, []
    while len(data) < size and wall < 60.0:
        if sent_per_s:
            wall += 0.01
            h.v.on_wall_tick(wall)
            h._collect()
        chunks = h.take("LOG_DATA")
        sent_per_s.append(len(chunks))
        for c in chunks:
            assert c.ofs == len(data)
            data += bytes(c.data[: c.count])
    assert bytes(data) == path.read_bytes()
    assert max(sent_per_s) <= flightlog.LOG_DATA_BURST
    per_second = [sum(sent_per_s[i : i + 100]) for i in range(0, len(sent_per_s) - 100)]
    assert per_second and max(per_second) <= flightlog.LOG_DATA_PER_S + flightlog.LOG_DATA_BURST
    h.send(h.gcs.mav.log_erase_encode(h.v.sysid, 1))
    assert not path.exists()


def test_a_log_that_cannot_open_is_said_critical_and_counted_and_the_vehicle_flies(tmp_path):
    (tmp_path / "log").write_text("a file where the log folder should be")
    h = Harness(log_dir=str(tmp_path / "log"))
    h.states(0.05)
    _arm(h)  # ACCEPTED: the vehicle is armed; only its log is missing, and it says so
    h.states(0.1)
    texts = [(m.severity, m.text) for m in h.take("STATUSTEXT")]
    assert any(sev == M.MAV_SEVERITY_CRITICAL and text.startswith("logger: cannot open") for sev, text in texts), texts
    assert h.v.armed and h.v.counters["log_open_failed"] == 1
