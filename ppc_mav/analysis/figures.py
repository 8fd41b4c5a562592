"""The paper's figures (Figs. 2-10 of Wang, Wang, Sun, FITEE 2021) from a Timeseries.

Rendered off-screen with the Agg backend to PNG files, one per figure. Long
records are reduced to at most about `MAX_POINTS` points per line with a
per-bucket min/max decimation, which keeps spikes and chatter visible (plain
striding would alias them away) while keeping plotting fast.

Units: angles and errors in rad; the lumped disturbance of subsystem k in
rad/s^k (subsystem k's state is the (k-1)-th derivative of the angle);
inputs in `input_unit`.
"""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # must precede the pyplot import; never open a window

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from ppc_mav.analysis.metrics import transformed_error  # noqa: E402
from ppc_mav.analysis.timeseries import Timeseries  # noqa: E402

MAX_POINTS = 5000
#: Seconds shown by the "start" columns: the paper's transients (the yaw
#: funnel's tightest point, the high-gain input spike) last about 0.1-0.3 s.
ZOOM_S = 0.5
#: Seconds shown by the "steady state" columns, at the end of the run.
LAST_S = 10.0
DPI = 110
_ROW_HEIGHT_IN = 2.2
_WIDTH_IN = 8.0
_COL_WIDTH_IN = 4.2
_NBINS = 6
_STEPS = (1, 2, 2.5, 5, 10)


def decimate(t: np.ndarray, x: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Min/max decimation of one line (t, x), both shape (N,).

    Returns at most about `max_points` samples (kept in time order, with both
    end points) such that each bucket's extremes survive. NaN samples are kept
    as NaN so gaps remain gaps.
    """
    n = x.shape[0]
    if n <= max_points:
        return t, x
    n_buckets = max(1, max_points // 2 - 1)
    size = -(-n // n_buckets)  # ceil
    n_full = n // size
    body = x[: n_full * size].reshape(n_full, size)
    starts = np.arange(n_full) * size
    parts = [starts + np.argmin(body, axis=1), starts + np.argmax(body, axis=1), np.array([0, n - 1])]
    if n_full * size < n:
        rest = x[n_full * size :]
        parts.append(n_full * size + np.array([np.argmin(rest), np.argmax(rest)]))
    idx = np.unique(np.concatenate(parts))
    return t[idx], x[idx]


def _plot(ax, t: np.ndarray, x: np.ndarray, *args, **kwargs) -> None:
    ax.plot(*decimate(t, x), *args, **kwargs)


def _new_figure(rows: int, cols: int, title: str):
    fig, axes = plt.subplots(
        rows,
        cols,
        sharex=True,
        squeeze=False,
        figsize=(max(_WIDTH_IN, _COL_WIDTH_IN * cols), _ROW_HEIGHT_IN * rows + 0.6),
    )
    fig.suptitle(title)
    return fig, axes


def _finish(fig, axes, path: Path, legend_axes=None) -> Path:
    """Label, lay out, save at `DPI` and close `fig`; returns `path`.

    Every panel of a row carries the same series, so one legend per row (one
    per figure when there is a single column) is enough and saves most of
    the text-layout time.
    """
    for ax in axes[-1, :]:
        ax.set_xlabel("time [s]")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        # A fixed tick count keeps tick labels independent of the axes size,
        # so a single tight_layout pass is final (the default auto count can
        # widen the labels after the resize and clip the y-labels).
        ax.xaxis.set_major_locator(MaxNLocator(nbins=_NBINS, steps=_STEPS))
        ax.yaxis.set_major_locator(MaxNLocator(nbins=_NBINS, steps=_STEPS))
    if legend_axes is None:
        legend_axes = axes[:1, 0] if axes.shape[1] == 1 else axes[:, 0]
    for ax in legend_axes:
        ax.legend(loc="upper right", fontsize="small" if axes.shape[1] == 1 else "x-small")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _rate_unit(order: int) -> str:
    """'rad' for order 0, 'rad/s' for 1, 'rad/s^k' beyond."""
    return "rad" if order == 0 else "rad/s" if order == 1 else f"rad/s^{order}"


def _observed(arr: np.ndarray | None) -> list[int]:
    """0-based subsystems of an (N, n, m) array that hold any finite value."""
    if arr is None:
        return []
    return [k for k in range(arr.shape[1]) if np.any(np.isfinite(arr[:, k, :]))]


def _fig_attitude(ts: Timeseries, out: Path, title: str) -> Path:
    """Paper Fig. 2 (Fig. 9 under saturation): output against reference."""
    sat = ts.saturated
    fig, axes = _new_figure(
        ts.n_axes, 1, f"{title}: attitude tracking" + (" under saturation (paper Fig. 9)" if sat else " (paper Fig. 2)")
    )
    for j, name in enumerate(ts.axis_names):
        ax = axes[j, 0]
        _plot(ax, ts.t, ts.y[:, j], label="y (output)")
        _plot(ax, ts.t, ts.yd[:, j], "--", label="y_d (reference)")
        ax.set_ylabel(f"{name} [rad]")
    return _finish(fig, axes, out / ("fig09_attitude_saturated.png" if sat else "fig02_attitude.png"))


def _zoom_s(ts: Timeseries) -> float:
    """Length of the "start" column: the first `ZOOM_S` s, or a tenth of a short run."""
    return min(ZOOM_S, 0.1 * float(ts.t[-1] - ts.t[0])) or float(ts.t[-1] - ts.t[0])


def _steady_from(ts: Timeseries, steady_from_s: float | None) -> float:
    """Start of the "steady state" column: the last `LAST_S` seconds, not
    before `steady_from_s` (the metrics window) when that leaves samples, and
    never more than the record's last half. (Case 2's window from 5 s still
    holds its slow saturated transient, 100 times the later error.)"""
    t0, t1 = float(ts.t[0]), float(ts.t[-1])
    start = max(t1 - LAST_S, t0 + 0.5 * (t1 - t0))
    if steady_from_s is not None and t0 <= steady_from_s < t1:
        start = max(start, float(steady_from_s))
    return start


def _span(ax, t, x, lo_t, hi_t, *, floor: float = 0.0, pad: float = 0.08) -> None:
    """y-limits of `ax` to the finite values of `x` on lo_t <= t <= hi_t, padded."""
    sel = (t >= lo_t) & (t <= hi_t)
    vals = np.concatenate([np.ravel(v[sel]) for v in x]) if isinstance(x, (list, tuple)) else x[sel]
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        return
    lo, hi = float(vals.min()), float(vals.max())
    half = max(0.5 * (hi - lo), floor, 1e-300)
    mid = 0.5 * (hi + lo)
    ax.set_ylim(mid - (1 + pad) * half, mid + (1 + pad) * half)


def _fig_tracking_error(ts: Timeseries, out: Path, title: str, steady_from_s: float | None) -> Path:
    """Paper Fig. 3 (Fig. 10 under saturation): e against the prescribed
    bounds, at three time scales per axis -- the whole run, the first
    `_zoom_s` seconds (where the funnel is tightest relative to the error)
    and the steady state on the error's own scale (about 1e-5 rad against
    bounds of 0.5 rad in the paper's cases, invisible at the full scale).
    The allowed region between the bounds is shaded."""
    sat = ts.saturated
    name = "fig10_tracking_error_saturated.png" if sat else "fig03_tracking_error.png"
    zoom = _zoom_s(ts)
    steady = _steady_from(ts, steady_from_s)
    fig, axes = plt.subplots(
        ts.n_axes, 3, squeeze=False, sharex="col", figsize=(12.0, _ROW_HEIGHT_IN * ts.n_axes + 0.8)
    )
    fig.suptitle(
        f"{title}: tracking error and prescribed bounds"
        + (" under saturation (paper Fig. 10)" if sat else " (paper Fig. 3)")
    )
    e = ts.e
    t = ts.t
    # The bounds are smooth: a plain stride keeps them exact enough, while
    # min/max bucketing would make fill_between zigzag across the funnel.
    keep = np.unique(
        np.concatenate([np.linspace(0, t.size - 1, min(t.size, 2000)).astype(int), np.flatnonzero(t <= t[0] + zoom)])
    )
    for j, axis in enumerate(ts.axis_names):
        lo_b, hi_b = ts.chi_lower[:, j], ts.chi_upper[:, j]
        for c, ax in enumerate(axes[j]):
            ax.fill_between(
                t[keep],
                lo_b[keep],
                hi_b[keep],
                color="tab:green",
                alpha=0.10,
                linewidth=0,
                label="allowed: chi_lower < e < chi_upper",
            )
            ax.plot(t[keep], hi_b[keep], color="tab:red", linewidth=1.0, label="chi_upper")
            ax.plot(t[keep], lo_b[keep], color="tab:red", linewidth=1.0, linestyle="--", label="chi_lower")
            if c == 1:
                sel = t <= t[0] + zoom
                ax.plot(t[sel], e[sel, j], color="tab:blue", label="e = y - y_d")
                ax.set_xlim(t[0], t[0] + zoom)
                _span(ax, t, [lo_b, hi_b, e[:, j]], t[0], t[0] + zoom)
            else:
                _plot(ax, t, e[:, j], color="tab:blue", label="e = y - y_d")
            if c == 0:
                _span(ax, t, [lo_b, hi_b, e[:, j]], t[0], t[-1])
                ax.set_ylabel(f"e {axis} [rad]")
            if c == 2:
                ax.set_xlim(steady, t[-1])
                _span(ax, t, e[:, j], steady, t[-1], floor=1e-9)
                bound = float(np.min(hi_b[t >= steady]))
                ax.text(
                    0.02,
                    0.04,
                    f"bounds +-{bound:.3g} rad, off this scale" if bound > ax.get_ylim()[1] else "",
                    transform=ax.transAxes,
                    fontsize="x-small",
                    color="tab:red",
                )
            if j == 0:
                ax.set_title(
                    ("whole run", f"first {zoom:g} s", f"t >= {steady:g} s, on the error's own scale")[c],
                    fontsize="small",
                )
    return _finish(fig, axes, out / name, legend_axes=axes[:1, 0])


def _fig_transformed_error(ts: Timeseries, out: Path, title: str) -> Path:
    """Paper Fig. 4: z1 recomputed from e and the bounds, against |z1| = 1,
    over the first `_zoom_s` seconds (where the paper's cases come closest to
    the bound) and over the whole run."""
    zoom = _zoom_s(ts)
    fig, axes = plt.subplots(
        ts.n_axes, 2, squeeze=False, sharex="col", figsize=(12.0, _ROW_HEIGHT_IN * ts.n_axes + 0.8)
    )
    fig.suptitle(f"{title}: transformed error z1 (recomputed, eq. 26; paper Fig. 4)")
    z1 = transformed_error(ts)
    t = ts.t
    first = t <= t[0] + zoom
    for j, name in enumerate(ts.axis_names):
        for c, ax in enumerate(axes[j]):
            if c == 0:
                ax.plot(t[first], z1[first, j], label="z1 from e and bounds")
                ax.set_xlim(t[0], t[0] + zoom)
                ax.set_ylabel(f"z1 {name} [-]")
            else:
                _plot(ax, t, z1[:, j], label="z1 from e and bounds")
            ax.axhline(1.0, color="tab:red", linewidth=1.0, label="|z1| = 1")
            ax.axhline(-1.0, color="tab:red", linewidth=1.0)
            if j == 0:
                ax.set_title((f"first {zoom:g} s", "whole run")[c], fontsize="small")
    return _finish(fig, axes, out / "fig04_transformed_error.png", legend_axes=axes[:1, 0])


def _fig_transformed_all(ts: Timeseries, out: Path, title: str, subs: list[int]) -> Path:
    fig, axes = _new_figure(len(subs), ts.n_axes, f"{title}: controller's transformed errors")
    z1 = transformed_error(ts)
    for r, k in enumerate(subs):
        for j, name in enumerate(ts.axis_names):
            ax = axes[r, j]
            _plot(ax, ts.t, ts.z[:, k, j], label=f"z{k + 1} (controller)")
            if k == 0:
                # Overlay the independent recomputation as a cross-check.
                _plot(ax, ts.t, z1[:, j], ":", label="z1 recomputed")
            ax.set_title(name, fontsize="small")
            ax.set_ylabel(f"z{k + 1} [-]" if k == 0 else f"z{k + 1} [{_rate_unit(k)}]")
    return _finish(fig, axes, out / "fig04b_transformed_errors_all.png")


def _fig_nn_weights(ts: Timeseries, out: Path, title: str, subs: list[int]) -> Path:
    fig, axes = _new_figure(len(subs), ts.n_axes, f"{title}: NN weight norms")
    for r, k in enumerate(subs):
        for j, name in enumerate(ts.axis_names):
            ax = axes[r, j]
            _plot(ax, ts.t, ts.w_norm[:, k, j], label=f"||W{k + 1}||_F")
            ax.set_title(name, fontsize="small")
            ax.set_ylabel(f"||W{k + 1}||_F [-]")
    return _finish(fig, axes, out / "fig05_nn_weights.png")


def _fig_disturbance(ts: Timeseries, out: Path, title: str, subs: list[int]) -> Path:
    fig, axes = _new_figure(len(subs), ts.n_axes, f"{title}: lumped disturbance and its estimate")
    for r, k in enumerate(subs):
        for j, name in enumerate(ts.axis_names):
            ax = axes[r, j]
            _plot(ax, ts.t, ts.delta_hat[:, k, j], color="tab:orange", label=f"Delta{k + 1} (estimate)")
            if ts.delta_true is not None:
                # Truth on top, thin and dark, so a noisy estimate cannot hide it.
                _plot(ax, ts.t, ts.delta_true[:, k, j], color="black", linewidth=1.0, label=f"Delta{k + 1} (true)")
            ax.set_title(name, fontsize="small")
            ax.set_ylabel(f"Delta{k + 1} [{_rate_unit(k + 1)}]")
    return _finish(fig, axes, out / "fig06_disturbance.png")


def _fig_control(ts: Timeseries, out: Path, title: str, units: tuple[str, ...], steady_from_s: float | None) -> Path:
    """Paper Fig. 7 (Fig. 8 under saturation): the input, in two columns per
    axis on linear scales -- the first `_zoom_s` seconds, which hold the
    high-gain start (thousands against a steady input of order 1), and the
    whole run with the y-range of the steady state, the start's peak written
    on the panel. (A symmetric-log axis would show both at once but prints
    unreadable, overlapping tick labels.) Under saturation both the commanded
    v and the applied u are drawn, with the bound."""
    sat = ts.saturated
    zoom = _zoom_s(ts)
    steady = _steady_from(ts, steady_from_s)
    fig, axes = plt.subplots(
        ts.n_axes, 2, squeeze=False, sharex="col", figsize=(12.0, _ROW_HEIGHT_IN * ts.n_axes + 0.8)
    )
    fig.suptitle(f"{title}: control input" + (" v and saturated u (paper Fig. 8)" if sat else " u (paper Fig. 7)"))
    t = ts.t
    first = t <= t[0] + zoom
    for j, axis in enumerate(ts.axis_names):
        for c, ax in enumerate(axes[j]):
            if c == 0:
                sel = first
                if sat:
                    ax.plot(t[sel], ts.v[sel, j], color="tab:orange", label="v (commanded)")
                ax.plot(t[sel], ts.u[sel, j], color="tab:blue", label="u (applied)" if sat else "u")
                ax.set_xlim(t[0], t[0] + zoom)
            else:
                if sat:
                    _plot(ax, t, ts.v[:, j], color="tab:orange", label="v (commanded)")
                _plot(ax, t, ts.u[:, j], color="tab:blue", label="u (applied)" if sat else "u")
                shown = [ts.u[:, j]] + ([ts.v[:, j]] if sat else [])
                _span(ax, t, shown, steady, t[-1], floor=(1.2 * ts.u_bound if sat else 0.0))
                peak = np.abs(shown[-1])
                k = int(np.nanargmax(peak))
                if peak[k] > ax.get_ylim()[1]:
                    ax.text(
                        0.98,
                        0.04,
                        f"peak |{'v' if sat else 'u'}| = {peak[k]:.4g} {units[j]} at t = {t[k]:.3g} s (left column)",
                        transform=ax.transAxes,
                        ha="right",
                        fontsize="x-small",
                    )
            if sat:
                ax.axhline(ts.u_bound, color="tab:red", linewidth=1.0, linestyle="--", label="+-u_bound")
                ax.axhline(-ts.u_bound, color="tab:red", linewidth=1.0, linestyle="--")
            if c == 0:
                ax.set_ylabel(f"{'v, u' if sat else 'u'} {axis} [{units[j]}]")
            if j == 0:
                ax.set_title((f"first {zoom:g} s", "whole run, the steady state's scale")[c], fontsize="small")
    name = "fig08_control_saturated.png" if sat else "fig07_control.png"
    return _finish(fig, axes, out / name, legend_axes=axes[:1, 0])


def flight_input_units(n_axes: int):
    """The units of u in a flight's log: the autopilot's law acts on the
    paper's attitude model (72), whose u is in N, N, N m."""
    from sitl.dynamics.paper_attitude import PaperAttitudeModel

    return PaperAttitudeModel.input_units if n_axes == 3 else "-"


def write_figures(
    ts: Timeseries,
    out_dir: str | PathLike[str],
    *,
    title: str,
    input_unit: str | Sequence[str] = "N m",
    steady_from_s: float | None = None,
) -> list[Path]:
    """Write the paper's figures for `ts` as PNGs into `out_dir` (created if needed).

    Always: fig02_attitude, fig03_tracking_error, fig04_transformed_error, and
    fig07_control; under saturation (`ts.u_bound` finite) they carry the
    paper's numbers of its Case 2, fig09_attitude_saturated,
    fig10_tracking_error_saturated and fig08_control_saturated.
    When the data exist: fig04b_transformed_errors_all (`z` has finite data),
    fig05_nn_weights (`w_norm` observed), fig06_disturbance (`delta_hat`
    observed; `delta_true` drawn when present). `title` heads every figure;
    `input_unit` labels the input axes, one string for all or one per axis
    (the paper's attitude model takes N, N, N m: l u is the roll and pitch
    torque). `steady_from_s` starts the steady-state panels (the metrics
    window; default the last half). Returns the written paths in order.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    units = (input_unit,) * ts.n_axes if isinstance(input_unit, str) else tuple(input_unit)
    if len(units) != ts.n_axes:
        raise ValueError(f"input_unit: {len(units)} units for {ts.n_axes} axes")
    paths = [
        _fig_attitude(ts, out, title),
        _fig_tracking_error(ts, out, title, steady_from_s),
        _fig_transformed_error(ts, out, title),
    ]
    z_subs = _observed(ts.z)
    if z_subs:
        paths.append(_fig_transformed_all(ts, out, title, z_subs))
    w_subs = _observed(ts.w_norm)
    if w_subs:
        paths.append(_fig_nn_weights(ts, out, title, w_subs))
    d_subs = _observed(ts.delta_hat)
    if d_subs:
        paths.append(_fig_disturbance(ts, out, title, d_subs))
    paths.append(_fig_control(ts, out, title, units, steady_from_s))
    return paths


#: the modes of a takeoff-mission-landing flight, shaded in the altitude figure
_MODE_COLOURS = {
    "AUTO.TAKEOFF": "tab:green",
    "AUTO.LOITER": "tab:grey",
    "AUTO.MISSION": "tab:blue",
    "AUTO.LAND": "tab:orange",
}


def write_mission_figures(
    track, items, out_dir: str | PathLike[str], *, title: str, takeoff_alt_m: float, mode_phases: dict
) -> list[Path]:
    """The path of a takeoff-mission-landing flight: ``mission_path.png``, top
    down (east right, north up) with home and each waypoint (numbered, its
    acceptance radius drawn), and ``mission_altitude.png``, the height above
    home against time with the modes shaded and MIS_TAKEOFF_ALT and the
    waypoints' altitudes marked. ``track``: :class:`ppc_mav.analysis.mission.Track`;
    ``items``: the waypoints uploaded; ``mode_phases``: mode -> (start, end) s,
    as :func:`ppc_mav.analysis.mission.phases` gives them."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    north, east = track.ned[:, 0], track.ned[:, 1]
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    fig.suptitle(f"{title}: path, top down")
    ax.plot(east, north, color="tab:blue", linewidth=1.2, label="path (LOCAL_POSITION_NED)")
    hx, hy = track.home[4], track.home[3]
    ax.plot(hx, hy, marker="^", markersize=11, color="black", linestyle="none", label="home")
    for k, item in enumerate(items):
        n, e = track.local_of(item.lat_deg, item.lon_deg)
        ax.add_patch(plt.Circle((e, n), item.param2, fill=False, color="tab:red", linewidth=1.0))
        ax.plot(
            e, n, marker="o", color="tab:red", linestyle="none", label="waypoint, acceptance radius" if k == 0 else None
        )
        ax.annotate(f"{item.seq}", (e, n), textcoords="offset points", xytext=(6, 6), color="tab:red")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    path_png = out / "mission_path.png"
    fig.savefig(path_png, dpi=DPI)
    plt.close(fig)

    fig, axes = _new_figure(1, 1, f"{title}: height above home")
    ax = axes[0, 0]
    t = track.t
    for mode, (t0, t1) in mode_phases.items():
        ax.axvspan(t0, min(t1, float(t[-1])), color=_MODE_COLOURS.get(mode, "tab:purple"), alpha=0.12, label=mode)
    _plot(ax, t, track.height(), color="black", linewidth=1.2, label="height (LOCAL_POSITION_NED)")
    ax.axhline(takeoff_alt_m, color="tab:green", linestyle="--", linewidth=1.0, label="MIS_TAKEOFF_ALT")
    for alt in sorted({item.alt_m for item in items}):
        ax.axhline(alt, color="tab:red", linestyle=":", linewidth=1.0, label="waypoint altitude")
    ax.set_ylabel("height [m]")
    fig.set_size_inches(_WIDTH_IN + 2.6, _ROW_HEIGHT_IN * 1.6 + 0.6)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")  # beside the plot, off the line
    return [path_png, _finish(fig, axes, out / "mission_altitude.png", legend_axes=[])]
