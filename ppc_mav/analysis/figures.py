"""The paper's figures (Figs. 2-8 of Wang, Wang, Sun, FITEE 2021) from a Timeseries.

Rendered off-screen with the Agg backend to PNG files, one per figure. Long
records are reduced to at most about `MAX_POINTS` points per line with a
per-bucket min/max decimation, which keeps spikes and chatter visible (plain
striding would alias them away) while keeping plotting fast.

Units: angles and errors in rad; the lumped disturbance of subsystem k in
rad/s^k (subsystem k's state is the (k-1)-th derivative of the angle);
inputs in `input_unit`.
"""

from __future__ import annotations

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
        rest = x[n_full * size:]
        parts.append(n_full * size + np.array([np.argmin(rest), np.argmax(rest)]))
    idx = np.unique(np.concatenate(parts))
    return t[idx], x[idx]


def _plot(ax, t: np.ndarray, x: np.ndarray, *args, **kwargs) -> None:
    ax.plot(*decimate(t, x), *args, **kwargs)


def _new_figure(rows: int, cols: int, title: str):
    fig, axes = plt.subplots(rows, cols, sharex=True, squeeze=False,
                             figsize=(max(_WIDTH_IN, _COL_WIDTH_IN * cols),
                                      _ROW_HEIGHT_IN * rows + 0.6))
    fig.suptitle(title)
    return fig, axes


def _finish(fig, axes, path: Path) -> Path:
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
    fig, axes = _new_figure(ts.n_axes, 1, f"{title}: attitude tracking")
    for j, name in enumerate(ts.axis_names):
        ax = axes[j, 0]
        _plot(ax, ts.t, ts.y[:, j], label="y (output)")
        _plot(ax, ts.t, ts.yd[:, j], "--", label="y_d (reference)")
        ax.set_ylabel(f"{name} [rad]")
    return _finish(fig, axes, out / "fig02_attitude.png")


def _fig_tracking_error(ts: Timeseries, out: Path, title: str) -> Path:
    fig, axes = _new_figure(ts.n_axes, 1, f"{title}: tracking error and prescribed bounds")
    e = ts.e
    for j, name in enumerate(ts.axis_names):
        ax = axes[j, 0]
        lo_b, hi_b = ts.chi_lower[:, j], ts.chi_upper[:, j]
        lo = min(lo_b.min(), e[:, j].min())
        hi = max(hi_b.max(), e[:, j].max())
        pad = 0.05 * (hi - lo)
        lo, hi = lo - pad, hi + pad
        # Shade the forbidden region so a crossing is obvious at a glance.
        # The bounds are smooth: a plain stride keeps them exact enough, while
        # min/max bucketing would make fill_between zigzag across the funnel.
        keep = np.unique(np.linspace(0, ts.t.size - 1, min(ts.t.size, 2000)).astype(int))
        tl, lb = ts.t[keep], lo_b[keep]
        tu, ub = ts.t[keep], hi_b[keep]
        ax.fill_between(tu, ub, hi, color="tab:red", alpha=0.12, linewidth=0)
        ax.fill_between(tl, lo, lb, color="tab:red", alpha=0.12, linewidth=0)
        ax.plot(tu, ub, color="tab:red", linewidth=1.0, label="chi_upper")
        ax.plot(tl, lb, color="tab:red", linewidth=1.0, linestyle="--", label="chi_lower")
        _plot(ax, ts.t, e[:, j], color="tab:blue", label="e = y - y_d")
        ax.set_ylim(lo, hi)
        ax.set_ylabel(f"e {name} [rad]")
    return _finish(fig, axes, out / "fig03_tracking_error.png")


def _fig_transformed_error(ts: Timeseries, out: Path, title: str) -> Path:
    fig, axes = _new_figure(ts.n_axes, 1, f"{title}: transformed error z1 (recomputed, eq. 26)")
    z1 = transformed_error(ts)
    for j, name in enumerate(ts.axis_names):
        ax = axes[j, 0]
        _plot(ax, ts.t, z1[:, j], label="z1 from e and bounds")
        ax.axhline(1.0, color="tab:red", linewidth=1.0, label="|z1| = 1")
        ax.axhline(-1.0, color="tab:red", linewidth=1.0)
        ax.set_ylabel(f"z1 {name} [-]")
    return _finish(fig, axes, out / "fig04_transformed_error.png")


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
                _plot(ax, ts.t, ts.delta_true[:, k, j], color="black", linewidth=1.0,
                      label=f"Delta{k + 1} (true)")
            ax.set_title(name, fontsize="small")
            ax.set_ylabel(f"Delta{k + 1} [{_rate_unit(k + 1)}]")
    return _finish(fig, axes, out / "fig06_disturbance.png")


def _spike_scale(ax, x: np.ndarray) -> None:
    """Symmetric-log y axis when an initial spike dwarfs the rest of the
    signal (the high-gain start of the paper's laws), so both stay visible."""
    a = np.abs(x[np.isfinite(x)])
    if a.size == 0:
        return
    typical = float(np.percentile(a, 95))
    if typical > 0.0 and a.max() > 50.0 * typical:
        ax.set_yscale("symlog", linthresh=2.0 * typical)


def _fig_control(ts: Timeseries, out: Path, title: str, unit: str) -> Path:
    sat = ts.saturated
    fig, axes = _new_figure(ts.n_axes, 1, f"{title}: control input" + (" (saturated)" if sat else ""))
    for j, name in enumerate(ts.axis_names):
        ax = axes[j, 0]
        if sat:
            _plot(ax, ts.t, ts.v[:, j], color="tab:orange", label="v (commanded)")
            _plot(ax, ts.t, ts.u[:, j], color="tab:blue", label="u (applied)")
            ax.axhline(ts.u_bound, color="tab:red", linewidth=1.0, linestyle="--", label="+-u_bound")
            ax.axhline(-ts.u_bound, color="tab:red", linewidth=1.0, linestyle="--")
        else:
            _plot(ax, ts.t, ts.u[:, j], color="tab:blue", label="u")
        _spike_scale(ax, ts.v[:, j] if sat else ts.u[:, j])
        ax.set_ylabel(f"u {name} [{unit}]")
    name = "fig08_control_saturated.png" if sat else "fig07_control.png"
    return _finish(fig, axes, out / name)


def write_figures(ts: Timeseries, out_dir: str | PathLike[str], *, title: str,
                  input_unit: str = "N m") -> list[Path]:
    """Write the paper's figures for `ts` as PNGs into `out_dir` (created if needed).

    Always: fig02_attitude, fig03_tracking_error, fig04_transformed_error, and
    fig07_control (fig08_control_saturated instead when `ts.u_bound` is finite).
    When the data exist: fig04b_transformed_errors_all (`z` has finite data),
    fig05_nn_weights (`w_norm` observed), fig06_disturbance (`delta_hat`
    observed; `delta_true` drawn when present). `title` heads every figure;
    `input_unit` labels the input axis. Returns the written paths in order.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [
        _fig_attitude(ts, out, title),
        _fig_tracking_error(ts, out, title),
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
    paths.append(_fig_control(ts, out, title, input_unit))
    return paths
