"""The compiled engine reproduces the numpy reference, alone and in batches."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ppc_mav.analysis.metrics import compute_metrics
from ppc_mav.bench import format_rows, run_benchmarks
from ppc_mav.config import load_scenario
from ppc_mav.sim import compiled
from ppc_mav.sim.closed_loop import simulate, simulate_compiled

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def scenario(name, seconds=None, **controller):
    s = load_scenario(CONFIGS / name)
    if seconds is not None:
        s = dataclasses.replace(s, run=dataclasses.replace(s.run, duration_s=seconds, transient_s=seconds / 2))
    if controller:
        s = dataclasses.replace(s, controller_params=dataclasses.replace(s.controller_params, **controller))
    return s


def perturbed(s, by=1e-13):
    x0 = list(s.initial_state)
    x0[0] += by
    return dataclasses.replace(s, initial_state=tuple(x0))


def worst_difference(a, b):
    """Largest difference over the signals, each relative to its own scale."""
    worst = 0.0
    for key in ("y", "v", "u", "z", "delta_true"):
        x, y = getattr(a, key), getattr(b, key)
        assert x.shape == y.shape, key
        scale = max(1.0, float(np.nanmax(np.abs(x))))
        worst = max(worst, float(np.nanmax(np.abs(x - y))) / scale)
    return worst


def assert_same_run(s, fast):
    """The compiled run is as close to the reference as the reference is to
    itself when its initial roll moves by 1e-13 rad: the loop amplifies
    rounding (more with saturation, whose clip switches), so a fixed
    tolerance would either hide a real difference or fail on rounding."""
    ref = simulate(s, engine="numpy").timeseries
    own = worst_difference(ref, simulate(perturbed(s), engine="numpy").timeseries)
    assert worst_difference(ref, fast) <= 10.0 * own + 1e-12, (worst_difference(ref, fast), own)
    assert np.array_equal(ref.yd, fast.yd)


def test_compiled_reproduces_case1_with_the_inverse_law():
    s = scenario("paper_case1_inverse_law.toml")
    fast = simulate(s, engine="compiled")
    assert fast.engine == "compiled"
    assert_same_run(s, fast.timeseries)


def test_compiled_reproduces_case2_saturated():
    s = scenario("paper_case2.toml", law="inverse")
    assert_same_run(s, simulate(s, engine="compiled").timeseries)


def test_projection_law_agrees_until_rounding_is_amplified():
    """With the printed law (48) the closed loop amplifies rounding: the
    reference run perturbed by 1e-13 rad departs from itself after about
    0.19 s (docs/paper-decisions.md). Before that the engines agree; after it
    both still hold the bounds."""
    s = scenario("paper_case1.toml", seconds=0.15)
    assert worst_difference(simulate(s).timeseries, simulate(s, engine="compiled").timeseries) < 1e-9
    full = scenario("paper_case1.toml")
    for engine in ("numpy", "compiled"):
        r = simulate(full, engine=engine)
        assert compute_metrics(r.timeseries, transient_s=5.0)["funnel_held"]


def test_batch_equals_single_runs():
    base = scenario("paper_case2.toml", seconds=2.0, law="inverse")
    rng = np.random.default_rng(3)
    batch = []
    for _ in range(4):
        scale = tuple(rng.uniform(0.8, 1.2, size=3))
        x0 = np.array(base.initial_state)
        x0[:3] *= rng.uniform(0.5, 1.0, size=3)
        batch.append(dataclasses.replace(base, plant_params=base.nominal_params.scaled(scale), initial_state=tuple(x0)))
    together = simulate_compiled(batch)
    for s, r in zip(batch, together):
        alone = simulate_compiled([s])[0]
        for key in ("y", "u", "z"):
            assert np.array_equal(getattr(r.timeseries, key), getattr(alone.timeseries, key)), key
        assert_same_run(s, r.timeseries)
    # the vehicles really differ
    assert not np.allclose(together[0].timeseries.y, together[1].timeseries.y)


@pytest.mark.parametrize(
    "name,reason",
    [
        ("chain3_mimo.toml", "vehicle model 'chain3'"),
        ("paper_case1_baseline.toml", "controller 'baseline'"),
    ],
)
def test_uncovered_scenarios_say_why_and_auto_falls_back(name, reason):
    s = scenario(name, seconds=0.05)
    with pytest.raises(compiled.NotCompilable, match=reason):
        simulate(s, engine="compiled")
    assert simulate(s, engine="auto").engine == "numpy"


def test_compiled_run_stops_at_divergence_and_keeps_the_record():
    s = scenario("paper_case1.toml", seconds=6.0, gains=((6e4, 6e4, 6e4), (6e5, 6e5, 6e5)))
    r = simulate(s, engine="compiled")
    assert r.diverged_at_s is not None
    assert r.timeseries.t.size > 1 and r.timeseries.t.size < s.run.steps + 1
    assert np.all(np.isfinite(r.timeseries.u))


def test_bench_smoke():
    rows = run_benchmarks(CONFIGS / "paper_case1.toml", seconds=0.05, rotorpy_seconds=0)
    assert [r["engine"] for r in rows] == ["numpy", "compiled"]
    assert all(r["us_per_step"] > 0 and r["real_time_factor"] > 0 for r in rows)
    assert "speed-up" in format_rows(rows)


def test_compiled_controller_step_matches_the_reference_step():
    from ppc_mav.control.ppc import PPCController
    from ppc_mav.kernels.controller import CompiledPPC

    for name in ("paper_case1.toml", "paper_case2.toml"):
        s = load_scenario(CONFIGS / name)
        model = s.make_model()
        ref_ctrl, fast = PPCController(s.controller_params, model), CompiledPPC(s.controller_params, model)
        x = np.array(s.initial_state).reshape(2, 3)
        r0 = s.reference.derivatives(0.0, 2)
        sa, sb = ref_ctrl.init(0.0, x, r0), fast.init(0.0, x, r0)
        rng = np.random.default_rng(0)
        for k in range(300):
            t = k * 1e-3
            xx = x + rng.normal(0.0, 0.01, size=(2, 3))
            r = s.reference.derivatives(t, 2)
            ua, sa, da = ref_ctrl.step(sa, t, xx, r)
            ub, sb, db = fast.step(sb, t, xx, r)
            scale = max(1.0, float(np.abs(ua).max()))
            assert np.abs(ua - ub).max() <= 1e-12 * scale, (name, k)
            np.testing.assert_allclose(da.z, db.z, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(da.delta_hat[1], db.delta_hat[1], rtol=1e-10, atol=1e-12)
        # the step is pure: the old state still gives the same answer
        u1, _, _ = fast.step(sb, 0.3, x, r0)
        u2, _, _ = fast.step(sb, 0.3, x, r0)
        assert np.array_equal(u1, u2)
