"""The batch kernel: its arithmetic, its independence of the batch, its metrics."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ppc_mav.analysis.metrics import compute_metrics
from ppc_mav.config import load_scenario
from ppc_mav.kernels import lanes
from ppc_mav.sim import compiled
from ppc_mav.sim.batch import flatten, fly_metrics
from ppc_mav.sim.closed_loop import simulate_compiled

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba (the fast extra) is not installed")

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def ulps(got, want):
    spacing = np.spacing(np.abs(want))
    spacing[spacing == 0] = np.finfo(float).smallest_subnormal
    return float(np.max(np.abs(got - want) / spacing))


def lane_function(name):
    import numba

    from ppc_mav.kernels import lanemath

    f = getattr(lanemath, name)

    @numba.njit(error_model="numpy")
    def apply(x, a, out):
        for b in range(x.size):
            out[b] = f(x[b], a) if name == "vpow" else f(x[b])

    def call(x, a=0.0):
        out = np.empty_like(x)
        apply(x, a, out)
        return out

    return call


RNG = np.random.default_rng(7)
WIDE = np.concatenate([RNG.uniform(-708, 709, 20000), RNG.uniform(-1, 1, 20000), RNG.uniform(-1e-8, 1e-8, 2000)])


def test_exp_log_tanh_pow_are_within_a_few_ulp_of_the_library():
    assert ulps(lane_function("vexp")(WIDE), np.exp(WIDE)) <= 3
    positive = np.abs(WIDE) * 10.0 ** RNG.uniform(-300, 300, WIDE.size)
    assert ulps(lane_function("vlog")(positive), np.log(positive)) <= 2
    assert ulps(lane_function("vtanh")(WIDE / 20), np.tanh(WIDE / 20)) <= 3
    small = np.abs(RNG.uniform(-1, 1, 20000)) * 10.0 ** RNG.uniform(-12, 2, 20000)
    # x ** a through exp(a log x): the error grows with |a log x| (28 here at most)
    assert ulps(lane_function("vpow")(small, 9 / 11), small ** (9 / 11)) <= 40


def test_special_values_behave_as_the_library_does():
    x = np.array([np.nan, np.inf, -np.inf, 0.0, -800.0, 800.0])
    e = lane_function("vexp")(x)
    assert np.isnan(e[0]) and e[2] == 0.0 and e[3] == 1.0 and e[4] == 0.0 and np.isfinite(e[5])
    t = lane_function("vtanh")(x)
    assert np.isnan(t[0]) and t[1] == 1.0 and t[2] == -1.0 and t[3] == 0.0
    lg = lane_function("vlog")(np.array([np.nan, -1.0, 0.0, np.inf, 5e-324]))
    assert np.isnan(lg[0]) and np.isnan(lg[1]) and lg[2] == -np.inf and lg[3] == np.inf
    assert abs(lg[4] - np.log(5e-324)) < 1e-12
    p = lane_function("vpow")(np.array([0.0, np.nan]), 9 / 11)
    assert p[0] == 0.0 and np.isnan(p[1])


def scenario(name, seconds, **run):
    s = load_scenario(CONFIGS / name)
    return dataclasses.replace(s, run=dataclasses.replace(s.run, duration_s=seconds, transient_s=seconds / 2, **run))


def varied(base, count, seed):
    """Vehicles that differ in plant inertia, initial attitude and gains."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        x0 = np.array(base.initial_state)
        x0[:3] *= rng.uniform(0.5, 1.0, size=3)
        gains = tuple(tuple(g * rng.uniform(0.8, 1.2)) for g in np.array(base.controller_params.gains))
        out.append(
            dataclasses.replace(
                base,
                plant_params=base.nominal_params.scaled(tuple(rng.uniform(0.8, 1.2, size=3))),
                initial_state=tuple(x0),
                controller_params=dataclasses.replace(base.controller_params, gains=gains),
            )
        )
    return out


def test_a_vehicle_flies_the_same_in_any_batch_at_any_position():
    """Two full blocks and a short one; one vehicle with a disturbance of
    another frequency makes its block evaluate sines per lane instead of
    from the shared table. Every vehicle's record equals its run alone, bit
    for bit."""
    base = scenario("paper_case2.toml", 0.4)
    batch = varied(base, 2 * lanes.LANES + 5, seed=11)
    odd = batch[3]
    assert odd.disturbance.as_sinusoids().frequency_rad_s.size, "the paper's disturbance is a sum of sines"
    batch[3] = dataclasses.replace(
        odd,
        disturbance=dataclasses.replace(
            odd.disturbance, frequency_rad_s=tuple(2.0 * np.asarray(odd.disturbance.frequency_rad_s))
        ),
    )
    together = simulate_compiled(batch)
    for k in (0, 3, 5, lanes.LANES, 2 * lanes.LANES + 4):
        alone = simulate_compiled([batch[k]])[0]
        for key in ("y", "u", "z", "delta_hat", "w_norm", "delta_true"):
            assert np.array_equal(
                getattr(together[k].timeseries, key), getattr(alone.timeseries, key), equal_nan=True
            ), (k, key)
    assert not np.allclose(together[0].timeseries.y, together[1].timeseries.y)


def test_without_sine_tables_the_results_are_the_same(monkeypatch):
    batch = varied(scenario("paper_case1_inverse_law.toml", 0.3), 3, seed=5)
    tabulated = simulate_compiled(batch)
    monkeypatch.setattr(compiled, "TABLE_BYTES", 0)
    direct = simulate_compiled(batch)
    for a, b in zip(tabulated, direct):
        for key in ("y", "u", "yd", "delta_true"):
            assert np.array_equal(getattr(a.timeseries, key), getattr(b.timeseries, key)), key


@pytest.mark.parametrize(
    "name,changes",
    [
        ("paper_case1_inverse_law.toml", {}),
        ("paper_case2.toml", {}),  # saturated: the saturation fraction is not zero
        # a funnel too narrow for the initial transient: violations, a first violation time
        ("paper_case1_inverse_law.toml", {"decay_per_s": (40.0, 40.0, 40.0), "rho_inf": (1e-4, 1e-4, 1e-4)}),
    ],
)
def test_the_kernels_metrics_are_those_of_the_recorded_series(name, changes):
    s = scenario(name, 4.0, record_every=3)
    if changes:
        s = dataclasses.replace(s, performance=dataclasses.replace(s.performance, **changes))
    folded = fly_metrics([s], engine="compiled")[0]
    r = simulate_compiled([s])[0]
    recorded = flatten(compute_metrics(r.timeseries, transient_s=s.run.transient_s))
    assert folded["diverged_at_s"] is None
    for key, want in recorded.items():
        got = folded[key]
        if isinstance(want, bool) or want is None:
            assert got == want, key
        else:
            assert got == pytest.approx(want, rel=1e-9, abs=1e-300), key
    if changes:
        assert not folded["funnel_held"] and folded["first_violation_s"] is not None
    if name == "paper_case2.toml":
        assert folded["saturation_fraction"] > 0


def test_a_diverged_run_does_not_hold_its_bounds():
    s = scenario("paper_case1.toml", 6.0)
    s = dataclasses.replace(
        s, controller_params=dataclasses.replace(s.controller_params, gains=((6e4, 6e4, 6e4), (6e5, 6e5, 6e5)))
    )
    calm = scenario("paper_case1.toml", 6.0)
    wild, good = fly_metrics([s, calm], engine="compiled")
    assert wild["diverged_at_s"] is not None and wild["funnel_held"] is False
    assert wild["first_violation_s"] <= wild["diverged_at_s"]
    assert good["diverged_at_s"] is None and good["funnel_held"] is True
    assert fly_metrics([calm], engine="compiled")[0] == good


def test_a_run_that_diverges_before_its_window_gives_the_same_row_in_both_engines():
    """Case 1 at 250 Hz with u = b^-1 w diverges near 2.6 s, before a window
    from 3 s: the kernel's row has the whole-run metrics of the numpy row
    (margin, violations, effort) and None for the windowed ones, as
    compute_metrics gives them."""
    s = scenario("paper_case1_inverse_law.toml", 6.0, control_rate_hz=250.0)
    with np.errstate(all="ignore"):
        folded = fly_metrics([s], engine="compiled")[0]
        reference = fly_metrics([s], engine="numpy")[0]
    assert folded["diverged"] and reference["diverged"]
    assert folded["diverged_at_s"] == reference["diverged_at_s"] < s.run.transient_s
    for key, want in reference.items():
        got = folded[key]
        if key == "engine":
            continue
        if isinstance(want, bool) or want is None:
            assert got == want, key
        else:
            assert got == pytest.approx(want, rel=1e-6), key
    assert folded["rms_error_rad.roll"] is None and folded["min_funnel_margin"] is not None


def test_the_separable_gaussians_are_the_references_to_rounding():
    """law.rbf_factor, the kernels' one form of eq. (11): a neuron's Gaussian
    as the product of one factor per input, against observer.rbf's
    exp(-|varsigma - c|^2 / b^2). exp(A) is conditioned by |A|: an exponent
    that moves by one ulp moves the result by about |A| ulp, so the two forms,
    whose exponents round differently, agree to a relative error of a few
    |A| eps; measured here at most 1.7 (1 + |A|) eps for libm's exp and the
    lanes' vexp, bound at 4 (1 + |A|) eps."""
    from ppc_mav.control.observer import rbf, rbf_centres
    from ppc_mav.kernels import law

    values = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])
    centres = rbf_centres(values, 2)
    vexp = lane_function("vexp")
    for width in (0.7, 2.0, 5.0):
        varsigma = RNG.uniform(-6.0, 6.0, size=(400, 1, 2))
        want = rbf(varsigma, centres, width)[:, 0, :]
        exponent = -np.sum((varsigma[:, 0, None, :] - centres) ** 2, axis=-1) / width**2
        scale = -1.0 / (width * width)
        f = law.rbf_factor.py_func
        for ex in (np.exp, None):
            if ex is None:  # the lanes' exp, applied to the same arguments
                d0 = varsigma[:, 0, 0, None] - centres[:, 0]
                d1 = varsigma[:, 0, 1, None] - centres[:, 1]
                g = vexp(((d0 * d0) * scale).ravel()).reshape(d0.shape) * vexp(((d1 * d1) * scale).ravel()).reshape(
                    d1.shape
                )
            else:
                g = f(varsigma[:, 0, 0, None], centres[:, 0], scale, ex) * f(
                    varsigma[:, 0, 1, None], centres[:, 1], scale, ex
                )
            tiny = want > 1e-290  # normal numbers: below, the results are subnormal or zero together
            rel = np.abs(g - want)[tiny] / want[tiny] / np.finfo(float).eps
            assert np.all(rel <= 4.0 * (1.0 + np.abs(exponent[tiny]))), (width, float(rel.max()))
            assert np.any(rel > 0.0)  # the forms do round differently: the bound is what is tested


@pytest.mark.parametrize("width", [w for w in lanes.WIDTHS if 1 < w < lanes.LANES])
def test_every_compiled_width_flies_a_vehicle_as_it_flies_alone(monkeypatch, width):
    """The widths between one lane and LANES are separate compilations too:
    a vehicle in a block of each (and in its short last block) records what
    it records alone, bit for bit."""
    batch = varied(scenario("paper_case2.toml", 0.2), width + 3, seed=3)
    monkeypatch.setattr(lanes, "block_width", lambda n, threads: width)
    together = simulate_compiled(batch)
    monkeypatch.undo()
    for k in (0, width - 1, width + 2):
        alone = simulate_compiled([batch[k]])[0]
        for key in ("y", "u", "z", "delta_hat", "w_norm", "delta_true"):
            got, want = getattr(together[k].timeseries, key), getattr(alone.timeseries, key)
            assert np.array_equal(got, want, equal_nan=True), (k, key)
