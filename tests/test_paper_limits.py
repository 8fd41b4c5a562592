"""Where the paper's claims meet physics: the input bound against the funnel
(Theorem 3 under saturation) and the sign of the gyroscopic terms of (72).

The cap of :mod:`ppc_mav.analysis.feasibility` is computed without the
controller; the runs here are the controller's, so the cap bounding them is
a check of both.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ppc_mav.analysis import feasibility
from ppc_mav.analysis.metrics import compute_metrics, transformed_error
from ppc_mav.config import load_scenario
from ppc_mav.sim.batch import fly_metrics
from ppc_mav.sim.closed_loop import simulate
from sitl.dynamics.paper_attitude import AttitudeParams, PaperAttitudePlant
from sitl.integrators import zoh_step

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def case2(seconds=1.0, psi0=9.0, law="projection"):
    s = load_scenario(CONFIGS / "paper_case2.toml")
    x0 = list(s.initial_state)
    x0[2] = psi0
    return dataclasses.replace(
        s,
        initial_state=tuple(x0),
        run=dataclasses.replace(s.run, duration_s=seconds, transient_s=seconds / 2),
        controller_params=dataclasses.replace(s.controller_params, law=law),
    )


def test_extreme_error_is_the_double_integral_of_a_constant_push():
    t = np.linspace(0.0, 1.0, 1001)
    e = feasibility.extreme_error(t, 2.0, -1.0, 3.0, np.full(t.size, 0.5))
    np.testing.assert_allclose(e, 2.0 - t + 0.5 * (0.5 - 3.0) * t**2, atol=1e-12)


@pytest.mark.parametrize("law", ["projection", "inverse"])
def test_no_run_beats_the_cap_and_the_inverse_law_reaches_it(law):
    """psi0 = 9: every run's yaw margin lies below the cap at every sample;
    u = b^-1 w saturates towards the centre over the whole approach, which is
    the extreme input, so its minimum equals the cap's on the same samples."""
    s = case2(law=law)
    cap = feasibility.yaw_cap(s, horizon_s=1.0)
    r = simulate(s, engine="compiled")
    ts = r.timeseries
    margin = 1.0 - np.abs(transformed_error(ts)[:, 2])
    on_grid = np.interp(ts.t, cap.t, cap.cap)
    assert np.all(margin <= on_grid + 1e-9)
    if law == "inverse":
        assert margin.min() == pytest.approx(on_grid.min(), abs=1e-8)
    else:
        assert margin.min() < on_grid.min() - 5e-3


def test_from_minus_9_no_input_keeps_yaw_in_the_funnel():
    """Theorem 3 under saturation is false as stated: psi0 = -9 is inside the
    initial bound of 10, yet the cap is negative from about 0.12 s, and both
    laws' runs leave the funnel no later than the cap says they must."""
    s = case2(psi0=-9.0)
    cap = feasibility.yaw_cap(s, horizon_s=1.0)
    assert cap.infeasible_from_s is not None and 0.1 < cap.infeasible_from_s < 0.13
    for law in ("projection", "inverse"):
        with np.errstate(all="ignore"):
            r = simulate(case2(psi0=-9.0, law=law), engine="compiled")
        m = compute_metrics(r.timeseries, transient_s=0.5, diverged_at_s=r.diverged_at_s)
        assert not m["funnel_held"]
        assert m["first_violation_s"] <= cap.infeasible_from_s + 1e-3


def test_the_frozen_rate_condition_separates_the_two_initial_errors():
    """(rho'(0) - sign(e0) e0')^2 < 2 (rho0 - |e0|)(b u_b - |d| + rho''(0)) with
    the paper's yaw numbers: true from +9, false from -9."""
    b_ub = 0.3 / 1.44e-2
    rho_d, rho_dd = -0.9 * 9.5, 0.81 * 9.5
    e0_rate = -(1.0 + 0.5 * 10.0 / 7.0)  # -y_d'(0)
    for psi0, feasible in ((9.0, True), (-9.0, False)):
        left, right = feasibility.constant_rate_condition(1.0, -rho_d + np.sign(psi0) * e0_rate, b_ub, -0.4, rho_dd)
        assert bool(left < right) is feasible


def _rates_after(signs, seconds=2.0):
    """|(phi', theta')| after ``seconds`` of the bare plant: no input, no
    disturbance, yaw rate 0 (so the inertial drift is 0), Omega = 10."""
    p = AttitudeParams(rotor_speed_sum_rad_s=10.0, gyroscopic_signs=signs)
    plant = PaperAttitudePlant(p)
    x = np.array([0.0, 0.0, 0.0, 0.1, 0.0, 0.0])
    for k in range(int(seconds * 1000)):
        x = zoh_step(plant.derivative, k * 1e-3, x, np.zeros(3), 1e-3, 1)
    return float(np.hypot(x[3], x[4]))


def test_printed_gyroscopic_signs_grow_and_physical_ones_rotate():
    """(+, +) as printed: eigenvalues +-Jr Omega / Ix, from (0.1, 0) the rates
    are 0.1 (cosh a t, sinh a t), norm 0.1 sqrt(cosh 2 a t); (-, +): +-i Jr
    Omega / Ix, the rate vector rotates at constant norm."""
    a = 6e-3 * 10.0 / 7.78e-3
    assert _rates_after((1.0, 1.0)) == pytest.approx(0.1 * np.sqrt(np.cosh(2.0 * a * 2.0)), rel=1e-6)
    assert _rates_after((-1.0, 1.0)) == pytest.approx(0.1, rel=1e-6)


def test_gyroscopic_signs_are_checked():
    with pytest.raises(ValueError, match="gyroscopic_signs"):
        AttitudeParams(gyroscopic_signs=(1.0, 0.5))


def test_the_physical_config_differs_from_case2_in_the_signs_alone():
    printed = load_scenario(CONFIGS / "paper_case2.toml")
    physical = load_scenario(CONFIGS / "paper_case2_physical_gyro.toml")
    assert physical.plant_params.gyroscopic_signs == (-1.0, 1.0)
    assert dataclasses.replace(physical.plant_params, gyroscopic_signs=(1.0, 1.0)) == printed.plant_params
    assert physical.controller_params == printed.controller_params


def test_runs_at_different_control_rates_fly_in_the_compiled_kernel():
    """A sweep over the control rate: each rate is its own kernel batch, and
    the rows come back in the order given."""
    runs = []
    for rate in (1000.0, 500.0, 1000.0):
        s = case2(seconds=0.5, law="inverse")
        runs.append(dataclasses.replace(s, run=dataclasses.replace(s.run, control_rate_hz=rate)))
    rows = fly_metrics(runs, engine="compiled")
    assert [r["engine"] for r in rows] == ["compiled"] * 3
    assert rows[0] == rows[2] and rows[0] != rows[1]
    alone = fly_metrics([runs[1]], engine="compiled")[0]
    assert alone == rows[1]
