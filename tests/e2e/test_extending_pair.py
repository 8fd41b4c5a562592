"""docs/extending.md's "In the pair", done as it says: its files written as
they stand, its `ppc-mav sitl` command run as real processes (with this
test's instance and speed), and the flight watched by pymavlink on the
ground link until the pair stops by itself."""

from __future__ import annotations

import os
import shlex
import time

import numpy as np
import pytest
from extending_page import ROOT, blocks, write_lab
from pymavlink import mavutil

from ppc_mav.autopilot import modes
from ppc_mav.mavlink.wire import INTERNALS

from .pair import Pair

M = mavutil.mavlink
pytestmark = pytest.mark.timeout(60)
SPEED = 4.0
MISSION = modes.MODES["AUTO.MISSION"]


def test_the_users_controller_flies_the_pair(tmp_path, monkeypatch):
    lab = write_lab(tmp_path)
    (command,) = [body for marker, body in blocks() if marker == "pair"]
    words = shlex.split(command.strip())
    assert words[:3] == ["PYTHONPATH=.", "ppc-mav", "sitl"]  # the page's form; run with this interpreter
    config, args = words[3], words[4:]
    duration = float(args[args.index("--duration") + 1])
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(lab), str(ROOT)]))
    monkeypatch.chdir(lab)
    heartbeats, errors, active, texts = [], [], [], []
    with Pair(str(lab / config), speed=SPEED, extra=args) as pair:
        conn = pair.connect()
        conn.mav.param_request_read_send(conn.target_system, conn.target_component, b"PPC_CTRL", -1)
        ppc_ctrl = None
        deadline = time.monotonic() + duration / SPEED + 20.0
        while pair.proc.poll() is None and time.monotonic() < deadline:
            m = conn.recv_match(blocking=True, timeout=0.5)
            if m is None or m.get_srcComponent() != M.MAV_COMP_ID_AUTOPILOT1:
                continue
            kind = m.get_type()
            if kind == "HEARTBEAT":
                heartbeats.append((bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), m.custom_mode))
            elif kind == "PARAM_VALUE" and m.param_id == "PPC_CTRL":
                ppc_ctrl = m.param_value
            elif kind == "DEBUG_FLOAT_ARRAY" and m.name == "PPC":
                errors.append((m.time_usec * 1e-6, m.data[slice(*INTERNALS["e"])]))
            elif kind == "NAMED_VALUE_FLOAT" and m.name == "PPC_ACTIVE":
                active.append(m.value)
            elif kind == "STATUSTEXT":
                texts.append(m.text)
        assert pair.proc.poll() == 0, pair.output()  # stopped by itself at --duration, cleanly
    assert ppc_ctrl == 0.0  # the scenario's law flies, not the baseline
    flying = [h for h in heartbeats if h[0]]
    assert flying and set(flying) == {(True, MISSION)}, heartbeats
    assert active and set(active) == {0.0}  # the law flying is not the PPC
    assert not [t for t in texts if "fault" in t.lower()], texts
    # it tracks: |e| ~ d / k1 = 0.025 rad once the poles at -4 settled (tests/test_extending.py)
    late = np.array([e for t, e in errors if t >= 2.0])
    assert errors[-1][0] > duration - 1.0 and len(late) > 100, len(late)
    assert np.abs(late).max() < 0.05, np.abs(late).max(axis=0)
