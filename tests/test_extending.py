"""docs/extending.md, done as it says: its files written as they stand, its commands run."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from extending_page import PAGE, ROOT, blocks, write_lab

from ppc_mav.autopilot import modes
from ppc_mav.autopilot.vehicle import Vehicle
from ppc_mav.config import ConfigError, load_scenario
from sitl.server import Sitl


@pytest.fixture()
def lab(tmp_path):
    """A directory holding the page's files, as a reader would make it."""
    return write_lab(tmp_path)


def test_the_page_has_what_the_test_runs():
    names = [m for m, _ in blocks()]
    assert names == [
        "file: mylab/chain4.py",
        "file: chain4_ppc.toml",
        "file: mylab/linearising.py",
        "file: chain4_linearising.toml",
        "run",
        "file: rig_linearising.toml",
        "pair",
    ]


def test_the_commands_fly_both_controllers_on_the_fourth_order_plant(lab, monkeypatch):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(lab), str(ROOT)])}
    (run,) = [body for m, body in blocks() if m == "run"]
    ppc_bin = str(Path(sys.executable).with_name("ppc-mav"))
    for line in run.strip().splitlines():
        words = shlex.split(line)
        assert (
            words[0] == "PYTHONPATH=." and words[1] == "ppc-mav"
        )  # the page's form, run with this interpreter's tools
        done = subprocess.run(
            [ppc_bin, *words[2:]], cwd=lab, env=env, capture_output=True, text=True, timeout=600, check=False
        )
        assert done.returncode == 0, done.stderr
    for name in ("chain4_ppc", "chain4_linearising"):
        out = lab / "runs" / name
        metrics = json.loads((out / "metrics.json").read_text())
        assert (out / "timeseries.npz").exists() and metrics["steps"] == 2000, name
    ppc = json.loads((lab / "runs" / "chain4_ppc" / "metrics.json").read_text())
    assert ppc["observed_subsystems"] == [4]  # the paper's law with its observer flew the user's plant
    monkeypatch.syspath_prepend(str(lab))
    s = load_scenario(lab / "chain4_linearising.toml")
    assert type(s.make_controller()).__name__ == "Linearising" and s.make_model().order == 4


def test_a_name_that_does_not_fit_names_the_key(lab, monkeypatch):
    monkeypatch.syspath_prepend(str(lab))
    page = PAGE.read_text()
    expected = re.search(r"```text\n(.*?)\n```", page, flags=re.DOTALL).group(1)
    toml = lab / "chain4_linearising.toml"
    toml.write_text(toml.read_text().replace("mylab.linearising:Linearising", "mylab.linearising:Linearisng"))
    with pytest.raises(ConfigError) as err:
        load_scenario(toml)
    assert str(err.value).endswith(expected.split(": ", 1)[1]) and "[controller.kind]" in str(err.value)


@pytest.mark.parametrize(
    "where, value, message",
    [
        ("kind", "mylab.nowhere:Thing", "cannot import 'mylab.nowhere'"),
        ("kind", "mylab.chain4:Chain4Params", "does not fit the controller protocol: no init, step"),
        ("model", "mylab.linearising:Linearising", "does not fit the airframe protocol: no 'plant' class"),
    ],
)
def test_protocol_misfits_are_one_line_errors(lab, monkeypatch, where, value, message):
    monkeypatch.syspath_prepend(str(lab))
    toml = lab / "chain4_linearising.toml"
    old = "mylab.linearising:Linearising" if where == "kind" else "mylab.chain4:CHAIN4"
    toml.write_text(toml.read_text().replace(f'{where} = "{old}"', f'{where} = "{value}"'))
    with pytest.raises(ConfigError, match=re.escape(message)) as err:
        load_scenario(toml)
    assert f"[{'controller' if where == 'kind' else 'vehicle'}.{where}]" in str(err.value)


def rig_flight(lab, seconds: float):
    """The page's rig scenario flown in memory as its pair command flies it
    (``--autostart mission``): the vehicle and the rig SITL exchange their
    real datagrams without sockets. Per control step while armed: ``(t, x,
    ref, u, mode, active)``."""
    s = load_scenario(lab / "rig_linearising.toml")
    s = dataclasses.replace(s, autopilot=dataclasses.replace(s.autopilot, autostart="mission"))
    v = Vehicle(s, s.autopilot)
    sim = Sitl(s, s.sitl, 0, 0, s.autopilot.system_id)
    steps = []
    try:
        for _ in range(int(round(seconds * s.run.control_rate_hz))):
            v.on_sim_datagram(sim.state_datagram(), 0.0)
            out = v.take_outgoing()
            if v.armed:
                steps.append((v.t, v._x().copy(), v.ref.copy(), v.u.copy(), v.mode, v.active))
            sim.advance(sim.actuator_in([d for link, d in out if link == "sim"][-1], sim.t_us()))
    finally:
        sim.close()
    return s, v, steps


def test_the_autopilot_flies_the_users_controller_as_the_page_says(lab, monkeypatch):
    monkeypatch.syspath_prepend(str(lab))
    s, v, steps = rig_flight(lab, 10.0)
    # its place, not the PPC's parameters (a PPC scenario has them: the check can fail)
    assert v.params["PPC_CTRL"] == 0 and not any(name.startswith("PPC_K1") for name in v.params.values)
    assert len(steps) == 10000  # armed from the first step, every step flown
    assert {(mode, active) for *_, mode, active in steps} == {(modes.MODES["AUTO.MISSION"], s.controller_kind)}
    # every command sent is the user's law on what the vehicle read: a fresh Linearising, step by step
    law = type(v.controllers[s.controller_kind])(s.controller_params, s.make_model())
    assert type(law).__name__ == "Linearising"
    for t, x, ref, u, *_ in steps:
        assert np.array_equal(law.step((), t, x, ref)[0], u), t
    # and it tracks: e'' + k2 e' + k1 e = d with the paper's disturbance |d| <= 0.4 rad/s^2 (yaw) leaves
    # |e| ~ d / k1 = 0.025 rad once the poles at -4 have settled (2 s, 8 time constants)
    err = np.array([np.abs(x[0] - ref[0]) for t, x, ref, *_ in steps if t >= 2.0])
    assert err.max() < 0.05, err.max(axis=0)


def test_a_controller_whose_step_does_not_fit_is_refused_naming_the_key(lab, monkeypatch):
    monkeypatch.syspath_prepend(str(lab))
    (lab / "mylab" / "short.py").write_text(
        "from mylab.linearising import Linearising\n\n\n"
        "class Short(Linearising):\n"
        "    def step(self, state, t, x, ref):\n"
        "        u, state, diag = super().step(state, t, x, ref)\n"
        "        return u[:2], state, diag\n"
    )
    toml = lab / "rig_linearising.toml"
    toml.write_text(toml.read_text().replace("mylab.linearising:Linearising", "mylab.short:Short"))
    s = load_scenario(toml)  # offline it is a class that fits; the autopilot tries a step
    with pytest.raises(ConfigError) as err:
        Vehicle(s, s.autopilot)
    assert str(err.value) == (
        f"{toml}: [controller.kind] 'mylab.short:Short' does not fit the controller protocol: "
        "step's u must be an array of shape (3,), got (2,)"
    )


def test_a_users_controller_that_fails_in_flight_hands_over_to_the_baseline(lab, monkeypatch):
    monkeypatch.syspath_prepend(str(lab))
    s, v, steps = rig_flight(lab, 0.5)
    law = v.attitude.ctrl
    assert v.attitude.active == s.controller_kind and type(law).__name__ == "Linearising"
    monkeypatch.setattr(law, "step", lambda *a: (_ for _ in ()).throw(ZeroDivisionError("x")))
    log = v.attitude.step(v.t + 0.001, v._x(), v.ref, 1000.0)
    assert log.text.startswith("Controller fault: ZeroDivisionError in step")
    assert v.attitude.active == "baseline" and v.attitude.degraded and np.all(np.isfinite(v.attitude.u))
