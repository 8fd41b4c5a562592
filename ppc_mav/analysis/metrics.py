"""Scalar metrics of a recorded closed-loop run, computed from data alone.

Everything here is a pure function of a `Timeseries`; the controller is never
consulted, so a controller cannot vouch for its own funnel: z1 is recomputed
from e = y - yd and the recorded bounds.

The output of `compute_metrics` is JSON-serialisable (floats, ints, bools,
strings, lists, dicts, None) and never contains NaN or infinity: a value that
cannot be computed is None.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ppc_mav.analysis.timeseries import Timeseries
from ppc_mav.control import attitude_law

#: Differences of u smaller than this fraction of max|u| are treated as zero
#: when counting reversals, so float noise on a flat input is not "chatter".
REVERSAL_DEADBAND_REL = 1e-9


def transformed_error(ts: Timeseries) -> np.ndarray:
    """Paper eq. (26): z1 = (2 e - (chi_lower + chi_upper)) / (chi_upper - chi_lower).

    Maps the prescribed band chi_lower < e < chi_upper onto -1 < z1 < 1.
    Returns shape (N, m), dimensionless.
    """
    return attitude_law.transform(ts.e, ts.chi_lower, ts.chi_upper)


# Per-sample definitions, plain arithmetic: compute_metrics applies them to a
# whole series, the batch kernel (ppc_mav.kernels.lanes) folds them in sample
# by sample as it flies.
def funnel_margin(z1):
    """How far inside the funnel a sample is: 1 - |z1| (negative outside)."""
    return 1.0 - abs(z1)


def violates(z1):
    """A sample on or outside the prescribed bound: |z1| >= 1 (eq. 27)."""
    return abs(z1) >= 1.0


def at_bound(v, u_bound):
    """A commanded input the saturation clips: |v| >= u_b."""
    return abs(v) >= u_bound


def variation(u, u_prev):
    """One sample's share of the input's total variation: |u - u_prev|."""
    return abs(u - u_prev)


def _num(x: Any) -> float | None:
    """A plain float, or None when `x` is NaN or infinite."""
    f = float(x)
    return f if math.isfinite(f) else None


def _per_axis(names: tuple[str, ...], values: np.ndarray) -> dict[str, float | None]:
    return {name: _num(val) for name, val in zip(names, values)}


def _rms(x: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


def _reversals(du: np.ndarray, deadband: float) -> int:
    """Sign changes of the nonzero (above `deadband`) entries of `du`, shape (K,)."""
    s = np.sign(du[np.abs(du) > deadband])
    return int(np.count_nonzero(s[1:] != s[:-1]))


def _observer_metrics(ts: Timeseries, window: np.ndarray) -> tuple[dict | None, dict | None, list[int]]:
    """(rms of the last observed subsystem, rms by subsystem, observed 1-based ids).

    A subsystem is observed when its `delta_hat` has any finite value. The RMS
    uses the samples in `window` where both estimate and truth are finite.
    """
    if ts.delta_hat is None or ts.delta_true is None:
        return None, None, []
    names = ts.axis_names
    by_sub: dict[str, dict[str, float | None]] = {}
    observed: list[int] = []
    for k in range(ts.delta_hat.shape[1]):
        if not np.any(np.isfinite(ts.delta_hat[:, k, :])):
            continue
        err = ts.delta_hat[window, k, :] - ts.delta_true[window, k, :]
        ok = np.isfinite(err)
        count = ok.sum(axis=0)
        sq = np.where(ok, err, 0.0) ** 2
        with np.errstate(invalid="ignore", divide="ignore"):
            rms = np.sqrt(sq.sum(axis=0) / count)  # NaN (-> None) where count == 0
        observed.append(k + 1)
        by_sub[str(k + 1)] = _per_axis(names, rms)
    if not observed:
        return None, None, []
    return by_sub[str(observed[-1])], by_sub, observed


def compute_metrics(
    ts: Timeseries, *, transient_s: float, wall_seconds: float | None = None, diverged_at_s: float | None = None
) -> dict[str, Any]:
    """Metrics of a run. See the module docstring for the NaN/None convention.

    `transient_s` (s, absolute on the `t` axis) starts the steady-state window
    t >= transient_s used by the windowed metrics; for a run that finished it
    must leave at least two samples. `wall_seconds` is the wall-clock time the
    run took, passed through. `diverged_at_s` is the time a run stopped early
    because its command or state stopped being finite (None: it finished).
    A diverged run never holds its bounds, whatever the recorded part shows,
    and when it stopped before the window had two samples the windowed
    metrics are None instead of an error.

    Keys (per-axis values are dicts keyed by axis name):

    - verdict: ``diverged`` (bool), ``diverged_at_s`` (None when it finished);
    - funnel: ``funnel_held`` (|z1| < 1 everywhere and not diverged), ``min_funnel_margin``
      (min of 1 - |z1|), ``min_funnel_margin_per_axis``, ``first_violation_s``
      (first t with |z1| >= 1 on any axis, or None), ``violation_fraction``
      (fraction of samples with any axis violating);
    - tracking, rad: ``rms_error_rad``, ``max_abs_error_rad`` (window),
      ``rms_error_rad_full`` (whole run);
    - input: ``max_abs_u``, ``max_abs_v`` (whole run), ``saturation_fraction``
      ((sample, axis) pairs with |v| >= u_bound; 0.0 without saturation),
      ``saturation_fraction_per_axis``, ``input_total_variation_per_s``
      (sum |diff u| / window duration), ``input_reversals_per_s`` (sign changes
      of diff u per second of window);
    - observer: ``observer_rms_error`` (last observed subsystem),
      ``observer_rms_error_by_subsystem`` ({"1": {...}, ...}),
      ``observed_subsystems`` (1-based list); None / [] without an observer;
    - bookkeeping: ``transient_s``, ``window_seconds``, ``steps`` (N - 1),
      ``sim_seconds`` (t[-1] - t[0]), ``wall_seconds``, ``axis_names``,
      ``u_bound`` (None when there is no saturation).
    """
    transient_s = float(transient_s)
    if not math.isfinite(transient_s):
        raise ValueError(f"transient_s must be finite, got {transient_s!r}")
    if wall_seconds is not None:
        wall_seconds = float(wall_seconds)
        if not math.isfinite(wall_seconds):
            raise ValueError(f"wall_seconds must be finite or None, got {wall_seconds!r}")
    if diverged_at_s is not None:
        diverged_at_s = float(diverged_at_s)
        if not math.isfinite(diverged_at_s):
            raise ValueError(f"diverged_at_s must be finite or None, got {diverged_at_s!r}")
    diverged = diverged_at_s is not None

    names = ts.axis_names
    t = ts.t
    window = t >= transient_s
    if np.count_nonzero(window) < 2 and diverged:
        # it stopped before the steady state: the verdict stands, the window metrics do not exist
        return _metrics_without_window(ts, transient_s, wall_seconds, diverged_at_s)
    if np.count_nonzero(window) < 2:
        raise ValueError(
            f"transient_s={transient_s} s leaves {np.count_nonzero(window)} "
            f"sample(s); the run spans t=[{t[0]}, {t[-1]}] s and the window "
            f"needs at least 2"
        )
    t_win = t[window]
    window_seconds = float(t_win[-1] - t_win[0])

    funnel = _funnel_metrics(ts, diverged)

    e = ts.e
    e_win = e[window]

    u, v = ts.u, ts.v
    if ts.saturated:
        sat = at_bound(v, ts.u_bound)
        sat_fraction = float(sat.mean())
        sat_per_axis = sat.mean(axis=0)
    else:
        sat_fraction = 0.0
        sat_per_axis = np.zeros(ts.n_axes)

    u_win = u[window]
    du = np.diff(u_win, axis=0)
    tv_per_s = np.sum(variation(u_win[1:], u_win[:-1]), axis=0) / window_seconds
    max_u_win = np.max(np.abs(u_win), axis=0)
    reversals_per_s = (
        np.array([_reversals(du[:, j], REVERSAL_DEADBAND_REL * max_u_win[j]) for j in range(ts.n_axes)])
        / window_seconds
    )

    obs_last, obs_by_sub, observed = _observer_metrics(ts, window)

    return {
        "axis_names": list(names),
        **funnel,
        "diverged_at_s": diverged_at_s,
        "transient_s": transient_s,
        "window_seconds": window_seconds,
        "rms_error_rad": _per_axis(names, _rms(e_win)),
        "max_abs_error_rad": _per_axis(names, np.max(np.abs(e_win), axis=0)),
        "rms_error_rad_full": _per_axis(names, _rms(e)),
        "max_abs_u": _per_axis(names, np.max(np.abs(u), axis=0)),
        "max_abs_v": _per_axis(names, np.max(np.abs(v), axis=0)),
        "u_bound": _num(ts.u_bound),
        "saturation_fraction": sat_fraction,
        "saturation_fraction_per_axis": _per_axis(names, sat_per_axis),
        "input_total_variation_per_s": _per_axis(names, tv_per_s),
        "input_reversals_per_s": _per_axis(names, reversals_per_s),
        "observer_rms_error": obs_last,
        "observer_rms_error_by_subsystem": obs_by_sub,
        "observed_subsystems": observed,
        "steps": ts.n_samples - 1,
        "sim_seconds": float(t[-1] - t[0]),
        "wall_seconds": wall_seconds,
    }


def _funnel_metrics(ts: Timeseries, diverged: bool) -> dict[str, Any]:
    """The funnel verdict on the whole run: a violation during the transient
    still counts, and so does a divergence (``diverged``)."""
    z1 = transformed_error(ts)
    violating = np.any(violates(z1), axis=1)
    margin_per_axis = np.min(funnel_margin(z1), axis=0)
    return {
        "diverged": diverged,
        "funnel_held": bool(not violating.any() and not diverged),
        "min_funnel_margin": _num(np.min(margin_per_axis)),
        "min_funnel_margin_per_axis": _per_axis(ts.axis_names, margin_per_axis),
        "first_violation_s": float(ts.t[np.argmax(violating)]) if violating.any() else None,
        "violation_fraction": float(violating.mean()),
    }


def _metrics_without_window(
    ts: Timeseries, transient_s: float, wall_seconds: float | None, diverged_at_s: float
) -> dict[str, Any]:
    """`compute_metrics` of a run that diverged before its window: the verdict
    and the whole-run values, None for every windowed one."""
    names = ts.axis_names
    none = {name: None for name in names}
    return {
        "axis_names": list(names),
        **_funnel_metrics(ts, True),
        "diverged_at_s": diverged_at_s,
        "transient_s": transient_s,
        "window_seconds": 0.0,
        "rms_error_rad": dict(none),
        "max_abs_error_rad": dict(none),
        "rms_error_rad_full": _per_axis(names, _rms(ts.e)),
        "max_abs_u": _per_axis(names, np.max(np.abs(ts.u), axis=0)),
        "max_abs_v": _per_axis(names, np.max(np.abs(ts.v), axis=0)),
        "u_bound": _num(ts.u_bound),
        "saturation_fraction": float(at_bound(ts.v, ts.u_bound).mean()) if ts.saturated else 0.0,
        "saturation_fraction_per_axis": _per_axis(
            names, at_bound(ts.v, ts.u_bound).mean(axis=0) if ts.saturated else np.zeros(ts.n_axes)
        ),
        "input_total_variation_per_s": dict(none),
        "input_reversals_per_s": dict(none),
        "observer_rms_error": None,
        "observer_rms_error_by_subsystem": None,
        "observed_subsystems": [],
        "steps": ts.n_samples - 1,
        "sim_seconds": float(ts.t[-1] - ts.t[0]),
        "wall_seconds": wall_seconds,
    }


def _require(metrics: Mapping[str, Any], key: str) -> Any:
    if key not in metrics:
        raise KeyError(f"metrics dict lacks required key '{key}' (was it made by compute_metrics?)")
    return metrics[key]


def _fmt(x: float | None, spec: str = ".4g") -> str:
    return "-" if x is None else format(x, spec)


def summary_table(metrics: Mapping[str, Any]) -> str:
    """Fixed-width text table of a `compute_metrics` result, for printing.

    One row per axis (windowed RMS and max |e| in rad, funnel margin, max |u|,
    observer RMS of the last observed subsystem), then a funnel verdict line
    and a saturation line.
    """
    names = _require(metrics, "axis_names")
    rms = _require(metrics, "rms_error_rad")
    emax = _require(metrics, "max_abs_error_rad")
    margin = _require(metrics, "min_funnel_margin_per_axis")
    umax = _require(metrics, "max_abs_u")
    obs = _require(metrics, "observer_rms_error")
    transient = _require(metrics, "transient_s")

    header = (
        f"{'axis':<10} {'rms e [rad]':>12} {'max|e| [rad]':>13} "
        f"{'margin [-]':>10} {'max|u| [*]':>10} {'obs rms [rad/s2]':>16}"
    )
    lines = [f"window t >= {transient:g} s", header, "-" * len(header)]
    for name in names:
        obs_val = None if obs is None else obs[name]
        lines.append(
            f"{name:<10} {_fmt(rms[name]):>12} {_fmt(emax[name]):>13} "
            f"{_fmt(margin[name], '.3f'):>10} {_fmt(umax[name]):>10} {_fmt(obs_val):>16}"
        )
    lines.append(
        "margin: 1 - |z1|, 0 at the bound; [*] u in the model's input units (the paper's rig: N, N, "
        "N m); obs rms: observer error on Delta2"
    )

    if metrics.get("diverged"):
        lines.append(
            f"funnel held: NO (diverged at t = {_fmt(metrics.get('diverged_at_s'), '.4f')} s"
            + (
                f"; first violation at t = {_fmt(metrics['first_violation_s'], '.4f')} s)"
                if metrics.get("first_violation_s") is not None
                else ")"
            )
        )
    elif _require(metrics, "funnel_held"):
        lines.append(f"funnel held: yes (min margin {_fmt(_require(metrics, 'min_funnel_margin'), '.3f')})")
    else:
        lines.append(
            f"funnel held: NO (first violation at t = "
            f"{_fmt(_require(metrics, 'first_violation_s'), '.4f')} s, "
            f"{100.0 * _require(metrics, 'violation_fraction'):.2f}% of samples)"
        )
    lines.append(f"saturation: {100.0 * _require(metrics, 'saturation_fraction'):.2f}% of samples x axes")
    return "\n".join(lines)
