"""Tests of the analysis ring (timeseries I/O, metrics, figures) on
hand-built records whose metrics are known in closed form."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ppc_mav.analysis.figures import decimate, write_figures
from ppc_mav.analysis.metrics import compute_metrics, summary_table, transformed_error
from ppc_mav.analysis.timeseries import Timeseries, load_timeseries, save_timeseries

AXES = ("roll", "pitch", "yaw")
DT = 0.001


def _arrays(n_samples: int = 10001, *, n_sub: int = 2, observer: bool = True) -> dict:
    """A well-behaved 3-axis record: e = 0.5 exp(-t) inside a funnel
    rho(t) = (1 - 0.05) exp(-0.5 t) + 0.05, symmetric bounds -rho < e < rho."""
    t = np.arange(n_samples) * DT
    m = len(AXES)
    yd = np.tile(0.2 * np.sin(t)[:, None], (1, m))
    e = 0.5 * np.exp(-t)[:, None] * np.ones((1, m))
    rho = ((1.0 - 0.05) * np.exp(-0.5 * t) + 0.05)[:, None] * np.ones((1, m))
    u = np.tile(np.cos(t)[:, None], (1, m))
    arrays = dict(
        t=t, y=yd + e, yd=yd, chi_lower=-rho, chi_upper=rho, u=u, v=u.copy(), u_bound=np.nan, axis_names=np.array(AXES)
    )
    if observer:
        delta_true = np.ones((n_samples, n_sub, m))
        delta_hat = np.full((n_samples, n_sub, m), np.nan)
        # Subsystem n is observed with a constant offset per axis.
        delta_hat[:, -1, :] = delta_true[:, -1, :] + np.array([0.1, 0.2, 0.3])
        arrays.update(
            delta_true=delta_true,
            delta_hat=delta_hat,
            z=np.zeros((n_samples, n_sub, m)),
            w_norm=np.where(np.isnan(delta_hat), np.nan, 1.0),
        )
    return arrays


def _ts(**overrides) -> Timeseries:
    arrays = _arrays()
    arrays.update(overrides)
    return Timeseries.from_arrays(**arrays)


def _assert_json_clean(obj) -> None:
    """Serialisable without NaN/inf, and no float NaN anywhere in the tree."""
    json.dumps(obj, allow_nan=False)

    def walk(x):
        if isinstance(x, dict):
            for k, val in x.items():
                assert isinstance(k, str)
                walk(val)
        elif isinstance(x, list):
            for val in x:
                walk(val)
        else:
            assert x is None or isinstance(x, (bool, int, float, str)), type(x)
            if isinstance(x, float):
                assert math.isfinite(x)

    walk(obj)


# --------------------------------------------------------------- funnel -----


def test_funnel_held_and_margin_of_decaying_error():
    ts = _ts()
    met = compute_metrics(ts, transient_s=2.0)
    assert met["funnel_held"] is True
    assert met["first_violation_s"] is None
    assert met["violation_fraction"] == 0.0
    # Hand value: margin 1 - e/rho is smallest at t = 0: 1 - 0.5/1.0 = 0.5,
    # then grows? e/rho = 0.5 e^-t / (0.95 e^-0.5t + 0.05) decreases, so yes.
    t = ts.t
    ratio = 0.5 * np.exp(-t) / (0.95 * np.exp(-0.5 * t) + 0.05)
    expected = float(np.min(1.0 - ratio))
    assert expected == pytest.approx(0.5)
    assert met["min_funnel_margin"] == pytest.approx(expected, abs=1e-12)
    for name in AXES:
        assert met["min_funnel_margin_per_axis"][name] == pytest.approx(expected, abs=1e-12)


def test_z1_matches_eq26_for_asymmetric_bounds():
    # Asymmetric band (-0.1, 0.3): the lower edge maps to -1, the upper to +1,
    # the midpoint 0.1 to 0, and e = 0 to (0 - 0.2) / 0.4 = -0.5.
    arrays = _arrays(5)
    e = np.array([-0.1, 0.3, 0.1, 0.0, 0.2])[:, None] * np.ones((1, 3))
    arrays.update(y=arrays["yd"] + e, chi_lower=np.full_like(e, -0.1), chi_upper=np.full_like(e, 0.3))
    ts = Timeseries.from_arrays(**arrays)
    z1 = transformed_error(ts)
    np.testing.assert_allclose(z1[:, 0], [-1.0, 1.0, 0.0, -0.5, 0.5], atol=1e-12)
    met = compute_metrics(ts, transient_s=0.0)
    # Samples on the edges count as violations (|z1| >= 1): 2 of 5.
    assert met["funnel_held"] is False
    assert met["first_violation_s"] == 0.0
    assert met["violation_fraction"] == pytest.approx(2 / 5)
    assert met["min_funnel_margin"] == pytest.approx(0.0, abs=1e-12)


def test_first_violation_time_of_error_crossing_bound():
    # Constant bounds +-0.1 rad, e = 0.05 t crosses 0.1 at t = 2 s exactly on
    # axis "pitch" only; the other axes stay at zero error.
    arrays = _arrays()
    t = arrays["t"]
    e = np.zeros((t.size, 3))
    e[:, 1] = 0.05 * t
    arrays.update(y=arrays["yd"] + e, chi_lower=np.full_like(e, -0.1), chi_upper=np.full_like(e, 0.1))
    met = compute_metrics(Timeseries.from_arrays(**arrays), transient_s=0.0)
    assert met["funnel_held"] is False
    assert met["first_violation_s"] == pytest.approx(2.0, abs=DT)
    # Samples with t >= 2 (to one sample) violate, out of 10001 samples (t in [0, 10]).
    assert met["violation_fraction"] == pytest.approx(8.0 / 10.0, abs=2.0 / t.size)
    # Margin on pitch: 1 - 0.05*10/0.1 = -4; other axes have e = 0: margin 1.
    assert met["min_funnel_margin_per_axis"]["pitch"] == pytest.approx(-4.0)
    assert met["min_funnel_margin_per_axis"]["roll"] == pytest.approx(1.0)
    assert met["min_funnel_margin"] == pytest.approx(-4.0)
    _assert_json_clean(met)


def test_funnel_ignores_controller_z():
    # A controller claiming z = 0 everywhere cannot hide a violation.
    arrays = _arrays()
    arrays["y"] = arrays["yd"] + 2.0  # far outside bounds of at most 1 rad
    met = compute_metrics(Timeseries.from_arrays(**arrays), transient_s=0.0)
    assert met["funnel_held"] is False
    assert met["first_violation_s"] == 0.0


# ------------------------------------------------------------- tracking -----


def test_rms_of_sine_error_is_amplitude_over_sqrt2():
    amp, f = 0.02, 2.0  # 2 Hz: 20 whole periods in [1, 11) s
    t = np.arange(0, 11.0, DT)
    arrays = _arrays(t.size)
    e = np.zeros((t.size, 3))
    e[:, 0] = amp * np.sin(2 * np.pi * f * t)
    e[:, 2] = 0.03
    e[t < 1.0, 2] = 0.5  # big error only during the transient
    arrays.update(t=t, y=arrays["yd"] + e, chi_lower=np.full_like(e, -1.0), chi_upper=np.full_like(e, 1.0))
    met = compute_metrics(Timeseries.from_arrays(**arrays), transient_s=1.0)
    assert met["transient_s"] == 1.0
    assert met["rms_error_rad"]["roll"] == pytest.approx(amp / math.sqrt(2), rel=1e-3)
    assert met["max_abs_error_rad"]["roll"] == pytest.approx(amp, rel=1e-4)
    assert met["rms_error_rad"]["pitch"] == 0.0
    assert met["rms_error_rad"]["yaw"] == pytest.approx(0.03)
    assert met["max_abs_error_rad"]["yaw"] == pytest.approx(0.03)
    # Full-run RMS of yaw includes the transient: sqrt((1000*0.25 + 10000*0.03^2)/11000).
    n_tr = int(np.count_nonzero(t < 1.0))
    full = math.sqrt((n_tr * 0.25 + (t.size - n_tr) * 0.03**2) / t.size)
    assert met["rms_error_rad_full"]["yaw"] == pytest.approx(full)


def test_transient_leaving_no_window_is_an_error():
    with pytest.raises(ValueError, match="transient_s"):
        compute_metrics(_ts(), transient_s=100.0)


def test_a_diverged_run_never_holds_even_when_its_record_does():
    """The record stays inside the funnel everywhere (it is the well-behaved
    one above); the run stopped at 10 s because it diverged. The verdict is
    "not held", with the time, and a finished run with the same record holds."""
    finished = compute_metrics(_ts(), transient_s=2.0)
    assert finished["funnel_held"] and not finished["diverged"] and finished["diverged_at_s"] is None
    met = compute_metrics(_ts(), transient_s=2.0, diverged_at_s=10.001)
    assert met["funnel_held"] is False and met["diverged"] is True and met["diverged_at_s"] == 10.001
    assert met["min_funnel_margin"] == finished["min_funnel_margin"]  # of the recorded part, as recorded
    assert met["first_violation_s"] is None  # no sample violated: the divergence is its own fact
    assert "diverged at t = 10.0010 s" in summary_table(met)
    _assert_json_clean(met)


def test_a_run_that_diverged_before_its_window_still_gets_a_verdict():
    """A divergence at 3 s with the window from 5 s: no steady-state numbers
    exist, so they are None; the verdict, margin and whole-run values stand."""
    arrays = _arrays(3001)
    met = compute_metrics(Timeseries.from_arrays(**arrays), transient_s=5.0, diverged_at_s=3.001)
    assert met["funnel_held"] is False and met["diverged_at_s"] == 3.001
    assert met["rms_error_rad"] == {"roll": None, "pitch": None, "yaw": None}
    assert met["window_seconds"] == 0.0
    assert met["max_abs_u"]["roll"] == pytest.approx(1.0)
    assert met["min_funnel_margin"] == pytest.approx(1.0 - 0.5 / 1.0)
    _assert_json_clean(met)
    assert "diverged" in summary_table(met)


# ---------------------------------------------------------------- input -----


def test_saturation_fraction_of_clipped_sine():
    t = np.arange(0, 10.0, DT)
    arrays = _arrays(t.size)
    bound = 0.5
    v = np.tile(np.sin(2 * np.pi * 1.0 * t)[:, None], (1, 3))
    v[:, 2] = 0.1  # never saturates
    u = np.clip(v, -bound, bound)
    # Pitch uses a smooth saturation that never reaches the bound: the
    # fraction must still come from the commanded v, not the applied u.
    u[:, 1] = bound * np.tanh(v[:, 1] / bound)
    arrays.update(t=t, v=v, u=u, u_bound=bound)
    met = compute_metrics(Timeseries.from_arrays(**arrays), transient_s=0.0)
    # |sin| >= 1/2 for 2/3 of each period (phase in [pi/6, 5pi/6] and mirror).
    assert met["saturation_fraction_per_axis"]["roll"] == pytest.approx(2.0 / 3.0, abs=2e-3)
    assert met["saturation_fraction_per_axis"]["pitch"] == pytest.approx(2.0 / 3.0, abs=2e-3)
    assert met["saturation_fraction_per_axis"]["yaw"] == 0.0
    assert met["saturation_fraction"] == pytest.approx((2 * 2.0 / 3.0 + 0.0) / 3.0, abs=2e-3)
    assert met["max_abs_v"]["roll"] == pytest.approx(1.0, abs=1e-6)
    assert met["max_abs_u"]["roll"] == pytest.approx(bound)
    assert met["u_bound"] == bound


def test_no_saturation_when_bound_is_nan():
    met = compute_metrics(_ts(u=np.full((10001, 3), 1e6), v=np.full((10001, 3), 1e6)), transient_s=0.0)
    assert met["saturation_fraction"] == 0.0
    assert met["u_bound"] is None
    assert met["max_abs_u"]["roll"] == 1e6


def test_square_wave_chatters_and_sine_does_not():
    t = np.arange(0, 10.0 + DT / 2, DT)  # 10001 samples, 10 s
    arrays = _arrays(t.size)
    u = np.zeros((t.size, 3))
    u[:, 0] = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)  # flips every sample
    u[:, 1] = np.sin(2 * np.pi * 0.5 * t + 0.1)  # 0.5 Hz: an extremum every 1 s
    u[:, 2] = 0.3 + 1e-14 * np.sin(2 * np.pi * 50 * t)  # flat up to float noise
    arrays.update(t=t, u=u, v=u.copy())
    met = compute_metrics(Timeseries.from_arrays(**arrays), transient_s=0.0)
    # Square wave: 10000 differences, alternating sign -> 9999 reversals in 10 s.
    assert met["input_reversals_per_s"]["roll"] == pytest.approx(9999 / 10.0)
    # and total variation 2 per step -> 20000 / 10 s.
    assert met["input_total_variation_per_s"]["roll"] == pytest.approx(2000.0)
    # Sine at 0.5 Hz over 10 s: 10 extrema -> 1 reversal/s; TV = 4 A f = 2 per s.
    assert met["input_reversals_per_s"]["pitch"] == pytest.approx(1.0)
    assert met["input_total_variation_per_s"]["pitch"] == pytest.approx(2.0, rel=2e-2)
    # Noise below the dead band is not counted as reversals.
    assert met["input_reversals_per_s"]["yaw"] == 0.0


def test_input_metrics_use_the_window_only():
    t = np.arange(0, 10.0 + DT / 2, DT)
    arrays = _arrays(t.size)
    u = np.zeros((t.size, 3))
    u[t < 5.0, 0] = np.where(np.arange(np.count_nonzero(t < 5.0)) % 2 == 0, 1.0, -1.0)
    arrays.update(t=t, u=u, v=u.copy())
    met = compute_metrics(Timeseries.from_arrays(**arrays), transient_s=5.0)
    assert met["input_reversals_per_s"]["roll"] == 0.0
    assert met["input_total_variation_per_s"]["roll"] == 0.0
    assert met["max_abs_u"]["roll"] == 1.0  # whole run
    assert met["window_seconds"] == pytest.approx(5.0)


# ------------------------------------------------------------- observer -----


def test_observer_rms_of_last_observed_subsystem():
    met = compute_metrics(_ts(), transient_s=1.0)
    assert met["observed_subsystems"] == [2]
    assert met["observer_rms_error"] == pytest.approx({"roll": 0.1, "pitch": 0.2, "yaw": 0.3})
    assert set(met["observer_rms_error_by_subsystem"]) == {"2"}


def test_observer_by_subsystem_with_two_observed():
    arrays = _arrays()
    dh = arrays["delta_hat"].copy()
    dh[:, 0, :] = arrays["delta_true"][:, 0, :] - 0.5
    dh[arrays["t"] < 1.0, 0, :] += 100.0  # only in the transient: must not count
    arrays["delta_hat"] = dh
    met = compute_metrics(Timeseries.from_arrays(**arrays), transient_s=1.0)
    assert met["observed_subsystems"] == [1, 2]
    by = met["observer_rms_error_by_subsystem"]
    assert by["1"] == pytest.approx({"roll": 0.5, "pitch": 0.5, "yaw": 0.5})
    assert by["2"] == pytest.approx({"roll": 0.1, "pitch": 0.2, "yaw": 0.3})
    assert met["observer_rms_error"] == by["2"]


def test_observer_none_without_observer_and_all_nan():
    arrays = _arrays()
    arrays["delta_hat"] = np.full_like(arrays["delta_hat"], np.nan)
    met = compute_metrics(Timeseries.from_arrays(**arrays), transient_s=0.0)
    assert met["observer_rms_error"] is None
    assert met["observer_rms_error_by_subsystem"] is None
    _assert_json_clean(met)


# ---------------------------------------------- serialisation / optional ----


def test_metrics_are_json_clean_and_have_all_keys():
    met = compute_metrics(_ts(), transient_s=2.0, wall_seconds=1.5)
    _assert_json_clean(met)
    expected = {
        "funnel_held",
        "min_funnel_margin",
        "min_funnel_margin_per_axis",
        "first_violation_s",
        "violation_fraction",
        "transient_s",
        "rms_error_rad",
        "max_abs_error_rad",
        "rms_error_rad_full",
        "max_abs_u",
        "max_abs_v",
        "saturation_fraction",
        "saturation_fraction_per_axis",
        "observer_rms_error",
        "observer_rms_error_by_subsystem",
        "input_total_variation_per_s",
        "input_reversals_per_s",
        "steps",
        "sim_seconds",
        "wall_seconds",
    }
    assert expected <= set(met)
    assert met["steps"] == 10000
    assert met["sim_seconds"] == pytest.approx(10.0)
    assert met["wall_seconds"] == 1.5
    assert compute_metrics(_ts(), transient_s=2.0)["wall_seconds"] is None


def test_missing_optional_keys_give_null_metrics_and_fewer_figures(tmp_path):
    arrays = _arrays(observer=False)
    del arrays["v"]
    ts = Timeseries.from_arrays(**arrays)
    assert ts.z is None and ts.delta_hat is None and ts.w_norm is None and ts.delta_true is None
    assert ts.n_subsystems is None
    np.testing.assert_array_equal(ts.v, ts.u)
    met = compute_metrics(ts, transient_s=0.0)
    assert met["observer_rms_error"] is None
    assert met["observer_rms_error_by_subsystem"] is None
    assert met["max_abs_v"] == met["max_abs_u"]
    _assert_json_clean(met)
    paths = write_figures(ts, tmp_path, title="baseline")
    assert sorted(p.name for p in paths) == [
        "fig02_attitude.png",
        "fig03_tracking_error.png",
        "fig04_transformed_error.png",
        "fig07_control.png",
    ]


@pytest.mark.parametrize("key", ["t", "y", "yd", "chi_lower", "chi_upper", "u", "u_bound", "axis_names"])
def test_missing_required_key_is_named(tmp_path, key):
    arrays = _arrays()
    del arrays[key]
    path = tmp_path / "ts.npz"
    np.savez_compressed(path, **arrays)
    with pytest.raises(ValueError, match=f"{path}: missing required key '{key}'"):
        load_timeseries(path)


@pytest.mark.parametrize(
    "key, value, pattern",
    [
        ("y", np.zeros((10001, 2)), r"key 'y' has shape \(10001, 2\)"),
        ("t", np.r_[np.arange(10000) * DT, 0.5], "key 't' is not strictly increasing"),
        ("u", np.full((10001, 3), np.nan), "key 'u' has a non-finite value"),
        ("chi_upper", np.full((10001, 3), -2.0), "bounds not ordered"),
        ("u_bound", -1.0, "key 'u_bound'"),
        ("z", np.zeros((10001, 3, 3)), "key 'delta_hat' has n=2 subsystems but key 'z' has n=3"),
        ("axis_names", np.array(["a", "a", "b"]), "duplicates"),
    ],
)
def test_invalid_arrays_are_rejected(key, value, pattern):
    arrays = _arrays()
    arrays[key] = value
    with pytest.raises(ValueError, match=pattern):
        Timeseries.from_arrays(source="unit", **arrays)


def test_timeseries_is_read_only():
    ts = _ts()
    with pytest.raises(ValueError):
        ts.y[0, 0] = 1.0
    with pytest.raises(AttributeError):
        ts.y = ts.yd  # type: ignore[misc]


def test_round_trip_save_load(tmp_path):
    ts = _ts(u_bound=2.5)
    path = tmp_path / "timeseries"  # no suffix: must be written exactly here
    save_timeseries(path, ts)
    assert path.exists()
    back = load_timeseries(path)
    assert back.axis_names == AXES
    assert back.u_bound == 2.5
    for key in ("t", "y", "yd", "chi_lower", "chi_upper", "u", "v", "z", "delta_hat", "delta_true", "w_norm"):
        np.testing.assert_array_equal(getattr(back, key), getattr(ts, key), err_msg=key)
    assert compute_metrics(back, transient_s=1.0) == compute_metrics(ts, transient_s=1.0)


def test_round_trip_keeps_nan_bound_and_absent_optionals(tmp_path):
    arrays = _arrays(observer=False)
    ts = Timeseries.from_arrays(**arrays)
    save_timeseries(tmp_path / "ts.npz", ts)
    back = load_timeseries(tmp_path / "ts.npz")
    assert math.isnan(back.u_bound)
    assert back.z is None and back.delta_hat is None


def test_summary_table_rows_and_funnel_line():
    met = compute_metrics(_ts(), transient_s=2.0)
    table = summary_table(met)
    lines = table.splitlines()
    assert sum(line.split()[0] in AXES for line in lines if line.strip()) == 3
    assert "funnel held: yes" in table
    arrays = _arrays()
    arrays["y"] = arrays["yd"] + 2.0
    bad = summary_table(compute_metrics(Timeseries.from_arrays(**arrays), transient_s=0.0))
    assert "funnel held: NO" in bad and "t = 0.0000 s" in bad
    with pytest.raises(KeyError, match="rms_error_rad"):
        summary_table({k: v for k, v in met.items() if k != "rms_error_rad"})


# -------------------------------------------------------------- figures -----


def test_decimate_keeps_extremes_and_bounds_points():
    t = np.arange(30001) * DT
    x = np.zeros_like(t)
    x[12345] = 7.0  # a one-sample spike must survive
    x[23456] = -3.0
    td, xd = decimate(t, x)
    assert xd.size <= 5000
    assert xd.max() == 7.0 and xd.min() == -3.0
    assert td[0] == t[0] and td[-1] == t[-1]
    assert np.all(np.diff(td) > 0)
    t_small, x_small = decimate(t[:100], x[:100])
    assert x_small.size == 100


def test_write_figures_unsaturated(tmp_path):
    paths = write_figures(_ts(), tmp_path / "figs", title="PPC")
    names = [p.name for p in paths]
    assert names == [
        "fig02_attitude.png",
        "fig03_tracking_error.png",
        "fig04_transformed_error.png",
        "fig04b_transformed_errors_all.png",
        "fig05_nn_weights.png",
        "fig06_disturbance.png",
        "fig07_control.png",
    ]
    for p in paths:
        assert p.parent == tmp_path / "figs"
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert p.stat().st_size > 1000


def test_write_figures_saturated_names_fig08(tmp_path):
    t = np.arange(0, 10.0 + DT / 2, DT)
    arrays = _arrays(t.size)
    v = 2.0 * np.tile(np.sin(t)[:, None], (1, 3))
    arrays.update(v=v, u=np.clip(v, -1.0, 1.0), u_bound=1.0)
    paths = write_figures(
        Timeseries.from_arrays(**arrays), tmp_path, title="saturated", input_unit=("N", "N", "N m"), steady_from_s=5.0
    )
    names = {p.name for p in paths}
    # the paper's Case 2 figures: Fig. 8 (inputs), Figs. 9 and 10 (attitude, error)
    assert {
        "fig08_control_saturated.png",
        "fig09_attitude_saturated.png",
        "fig10_tracking_error_saturated.png",
    } <= names
    assert not names & {"fig07_control.png", "fig02_attitude.png", "fig03_tracking_error.png"}
    assert (tmp_path / "fig08_control_saturated.png").stat().st_size > 1000
    with pytest.raises(ValueError, match="2 units for 3 axes"):
        write_figures(Timeseries.from_arrays(**arrays), tmp_path, title="x", input_unit=("N", "N"))


@pytest.mark.bench
def test_write_figures_speed_30001_samples(tmp_path):
    """Benchmark (select with -m bench): N = 30001, m = 3, n = 2, all data."""
    import time

    t = np.arange(30001) * DT
    arrays = _arrays(t.size)
    rng = np.random.default_rng(1)
    arrays["delta_hat"] = arrays["delta_true"] + 0.05 * rng.standard_normal(arrays["delta_true"].shape)
    arrays["w_norm"] = np.ones_like(arrays["delta_true"])
    v = 2.0 * np.sin(t)[:, None] + 0.05 * rng.standard_normal((t.size, 3))
    arrays.update(v=v, u=np.clip(v, -1.0, 1.0), u_bound=1.0)
    ts = Timeseries.from_arrays(**arrays)
    start = time.perf_counter()
    paths = write_figures(ts, tmp_path, title="bench")
    elapsed = time.perf_counter() - start
    print(f"write_figures: {len(paths)} figures in {elapsed:.2f} s")
    assert len(paths) == 7  # the figure count; the time is printed, not asserted
