"""Closed-loop runs without sockets: the paper's cases, the n = 3 example and
the baseline, each judged by the analysis of its recorded time series.

The thresholds are physical statements (an estimate error well below the
disturbance it estimates, an input that does not reverse at the loop rate),
not values fitted to the runs; the measured figures are in
docs/paper-decisions.md.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ppc_mav.analysis.metrics import compute_metrics
from ppc_mav.config import load_scenario
from ppc_mav.sim.closed_loop import simulate

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def run(name, **changes):
    scenario = load_scenario(CONFIGS / name)
    if changes:
        scenario = dataclasses.replace(scenario, **changes)
    result = simulate(scenario)
    return scenario, result, compute_metrics(result.timeseries, transient_s=scenario.run.transient_s)


def with_law(scenario_file, law):
    s = load_scenario(CONFIGS / scenario_file)
    return dataclasses.replace(s.controller_params, law=law)


@pytest.fixture(scope="module")
def case1():
    return run("paper_case1.toml")


@pytest.fixture(scope="module")
def case2():
    return run("paper_case2.toml")


def test_case1_holds_the_prescribed_bounds(case1):
    _, result, m = case1
    assert m["funnel_held"] and m["first_violation_s"] is None
    assert m["steps"] == 30000


def test_case1_observer_converges(case1):
    _, result, m = case1
    ts = result.timeseries
    # The lumped disturbance of subsystem 2 is of order 0.1-0.4 rad/s^2 (eq. 74);
    # after the transient its estimate is within a few percent of that.
    truth_rms = np.sqrt(np.mean(ts.delta_true[ts.t >= 5.0, 1] ** 2, axis=0))
    for j, axis in enumerate(ts.axis_names):
        assert m["observer_rms_error"][axis] < 0.1 * truth_rms[j]


def test_case1_printed_law_chatters_at_the_loop_rate(case1):
    """The paper's projection law (48) at 1 kHz reverses its input almost
    every step (a period-2 cycle in the direction of z2): the "no chattering"
    claim of Fig. 7 does not hold for it (docs/paper-decisions.md)."""
    _, _, m = case1
    assert min(m["input_reversals_per_s"].values()) > 100.0


def test_case1_inverse_law_is_smooth_and_tracks():
    scenario = load_scenario(CONFIGS / "paper_case1_inverse_law.toml")
    result = simulate(scenario)
    m = compute_metrics(result.timeseries, transient_s=scenario.run.transient_s)
    assert m["funnel_held"]
    # The reference is a sum of sines near 1 rad/s: its own reversals are ~0.5/s.
    assert max(m["input_reversals_per_s"].values()) < 5.0
    assert max(m["rms_error_rad"].values()) < 1e-4


def test_case2_holds_bounds_and_keeps_inputs_within_u_b(case2):
    scenario, result, m = case2
    assert m["funnel_held"]
    bound = scenario.controller_params.saturation.bound
    assert max(m["max_abs_u"].values()) <= bound
    # the commanded v exceeds the bound: the saturation is really exercised
    assert max(m["max_abs_v"].values()) > bound
    assert m["saturation_fraction"] > 0.0


def test_chain3_example_holds_bounds_and_observes():
    scenario, result, m = run_short("chain3_mimo.toml", duration_s=8.0)
    assert m["funnel_held"]
    ts = result.timeseries
    late = ts.t >= scenario.run.transient_s
    for sub in (1, 2):  # subsystems 2 and 3 (0-based rows)
        truth = np.sqrt(np.mean(ts.delta_true[late, sub] ** 2))
        err = np.sqrt(np.mean((ts.delta_hat[late, sub] - ts.delta_true[late, sub]) ** 2))
        assert err < 0.2 * truth


def run_short(name, duration_s):
    scenario = load_scenario(CONFIGS / name)
    scenario = dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration_s=duration_s))
    result = simulate(scenario)
    return scenario, result, compute_metrics(result.timeseries, transient_s=scenario.run.transient_s)


def test_baseline_flies_case1_with_the_same_interface():
    scenario, result, m = run("paper_case1_baseline.toml")
    assert m["funnel_held"]
    assert m["observer_rms_error"] is None  # no observer
    assert max(m["rms_error_rad"].values()) < 0.05


def test_diverging_run_is_recorded_up_to_the_failure():
    """A run that blows up stops at the first non-finite command and keeps
    everything recorded before it, rather than crashing."""
    scenario = load_scenario(CONFIGS / "paper_case1.toml")
    # An absurd gain makes the discrete loop unstable within a few steps.
    params = dataclasses.replace(scenario.controller_params, gains=((6e4, 6e4, 6e4), (6e5, 6e5, 6e5)))
    scenario = dataclasses.replace(
        scenario, controller_params=params, run=dataclasses.replace(scenario.run, duration_s=6.0)
    )
    with np.errstate(all="ignore"):
        result = simulate(scenario)
    ts = result.timeseries
    assert ts.t.size > 1 and ts.t.size < scenario.run.steps + 1
    m = compute_metrics(ts, transient_s=0.0)
    assert not m["funnel_held"]


def test_parametric_uncertainty_reaches_the_plant_and_the_bounds_hold():
    scenario = load_scenario(CONFIGS / "paper_case1_uncertain.toml")
    assert scenario.plant_params.inertia_kg_m2 != scenario.nominal_params.inertia_kg_m2
    result = simulate(scenario, engine="auto")
    m = compute_metrics(result.timeseries, transient_s=scenario.run.transient_s)
    assert m["funnel_held"]
    # the mismatch shows up in the true lumped disturbance of subsystem 2 as
    # (B_true - B_nom) u, which is large during the high-gain start
    ts = result.timeseries
    nominal = simulate(load_scenario(CONFIGS / "paper_case1_inverse_law.toml"), engine="auto").timeseries
    assert np.abs(ts.delta_true[:100, 1]).max() > 10 * np.abs(nominal.delta_true[:100, 1]).max()


def _at_250_hz_inverse(name):
    """``name`` with the two changes of the report that crashed it: a 250 Hz
    loop and u = b^-1 w."""
    s = load_scenario(CONFIGS / name)
    return dataclasses.replace(
        s,
        run=dataclasses.replace(s.run, control_rate_hz=250.0, duration_s=12.0),
        controller_params=dataclasses.replace(s.controller_params, law="inverse"),
    )


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_an_infinite_command_under_saturation_is_a_divergence_not_a_crash(engine):
    """Case 2 at 250 Hz: the commanded v becomes infinite while the applied
    u stays clipped to u_b. The run stops there and gets a verdict (it used to
    end in a ValueError about a non-finite 'v' in the recorded series)."""
    s = _at_250_hz_inverse("paper_case2.toml")
    with np.errstate(all="ignore"):
        r = simulate(s, engine=engine)
    assert r.diverged_at_s is not None and r.diverged_at_s < s.run.duration_s
    ts = r.timeseries
    assert np.all(np.isfinite(ts.v)) and np.max(np.abs(ts.u)) <= 0.3
    m = compute_metrics(ts, transient_s=s.run.transient_s, diverged_at_s=r.diverged_at_s)
    assert m["diverged"] and not m["funnel_held"] and m["diverged_at_s"] == r.diverged_at_s


def test_run_writes_a_verdict_for_a_run_that_diverges_before_its_window(tmp_path):
    """Case 1 at 250 Hz with u = b^-1 w diverges near 2.6 s, before the 5 s
    metrics window: ``ppc-mav run`` still writes metrics.json, which says so."""
    import json
    import subprocess
    import sys

    cfg = (CONFIGS / "paper_case1.toml").read_text()
    cfg = cfg.replace("control_rate_hz = 1000.0", "control_rate_hz = 250.0", 1)
    cfg = cfg.replace('law = "projection"', 'law = "inverse"', 1)
    assert "control_rate_hz = 250.0" in cfg and 'law = "inverse"' in cfg
    path = tmp_path / "case1_250hz.toml"
    path.write_text(cfg)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "ppc_mav.cli",
            "run",
            str(path),
            "--out",
            str(tmp_path / "out"),
            "--quiet",
            "--engine",
            "numpy",
            "--no-figures",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["diverged"] is True and m["funnel_held"] is False
    assert 0.0 < m["diverged_at_s"] < m["transient_s"]
    assert m["rms_error_rad"]["roll"] is None
    assert "diverged at" in proc.stdout


def test_the_wire_loop_is_what_the_pairs_autopilot_reads():
    """``wire=True`` against the autopilot and the SITL themselves, their datagrams handed over
    in memory: every step the law gets the same time and the same attitude, bit for bit, and
    the commands agree to the rounding between the autopilot's compiled law and the numpy one."""
    from ppc_mav.autopilot.vehicle import Vehicle
    from sitl.server import Sitl

    s = load_scenario(CONFIGS / "paper_case1_inverse_law.toml")
    s = dataclasses.replace(
        s,
        run=dataclasses.replace(s.run, duration_s=0.5, record_every=1, transient_s=0.0),
        autopilot=dataclasses.replace(s.autopilot, autostart="mission", sdlog_mode=-1),
    )
    vehicle, sim = Vehicle(s, s.autopilot), Sitl(s, s.sitl, 0, 0, s.autopilot.system_id)
    seen = {"t": [], "y": [], "u": []}
    try:
        for _ in range(s.run.steps + 1):
            vehicle.on_sim_datagram(sim.state_datagram(), 0.0)
            seen["t"].append(vehicle.t)
            seen["y"].append(vehicle.euler.copy())
            seen["u"].append(vehicle.attitude.u.copy())
            answer = [d for link, d in vehicle.take_outgoing() if link == "sim"][-1]
            sim.advance(sim.actuator_in(answer, sim.t_us()))
    finally:
        sim.close()
    assert vehicle.armed and vehicle.attitude.active == "ppc"
    wire = simulate(s, wire=True).timeseries
    assert np.array_equal(wire.t, seen["t"])
    assert np.array_equal(wire.y, np.array(seen["y"]))
    assert np.all(wire.y == wire.y.astype(np.float32))  # the angles as ATTITUDE carries them
    np.testing.assert_allclose(wire.u, np.array(seen["u"]), rtol=1e-9, atol=1e-9)
    assert not np.array_equal(simulate(s).timeseries.y, wire.y)  # the float64 loop flies another flight


def test_the_wire_loop_is_for_the_sitls_rig_only():
    with pytest.raises(ValueError, match="paper_attitude"):
        simulate(load_scenario(CONFIGS / "chain3_mimo.toml"), wire=True)
    with pytest.raises(ValueError, match="numpy engine"):
        simulate(load_scenario(CONFIGS / "paper_case1.toml"), engine="compiled", wire=True)
