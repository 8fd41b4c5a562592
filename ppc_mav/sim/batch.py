"""Fly many scenarios and keep only their metrics: what sweeps are made of.

:func:`fly_metrics` takes a list of scenarios and returns one flat dict of
scalar metrics per scenario, in order. Scenarios the compiled engine covers
are flown together in its batch kernel; the rest go through the numpy
reference one by one. Either way the numbers are those of
:func:`ppc_mav.analysis.metrics.compute_metrics` on the run's time series,
flattened to one level (``rms_error_rad.roll`` and so on), so a row of a
sweep's table is the same whichever engine produced it.
"""

from __future__ import annotations

import math

import numpy as np

from ..analysis.metrics import compute_metrics
from ..kernels.layout import MA, MS
from . import compiled
from .closed_loop import axis_names, simulate

#: The metrics a sweep row keeps, with per-axis entries expanded by axis name.
SCALAR_KEYS = (
    "funnel_held",
    "diverged",
    "min_funnel_margin",
    "first_violation_s",
    "violation_fraction",
    "saturation_fraction",
)
PER_AXIS_KEYS = (
    "rms_error_rad",
    "max_abs_error_rad",
    "max_abs_u",
    "input_total_variation_per_s",
    "min_funnel_margin_per_axis",
)


def flatten(metrics: dict) -> dict:
    """The sweep columns of a :func:`compute_metrics` result."""
    row = {key: metrics[key] for key in SCALAR_KEYS}
    for key in PER_AXIS_KEYS:
        for axis, value in metrics[key].items():
            row[f"{key}.{axis}"] = value
    return row


def _diverged_row(axis_names, diverged_at_s) -> dict:
    row = {key: None for key in SCALAR_KEYS}
    row.update(funnel_held=False, diverged=diverged_at_s is not None, first_violation_s=diverged_at_s)
    for key in PER_AXIS_KEYS:
        for axis in axis_names:
            row[f"{key}.{axis}"] = None
    return row


def _mark_diverged(row: dict, diverged_at_s) -> dict:
    """A run that diverged did not hold its bounds, whatever it did before."""
    row["diverged_at_s"] = diverged_at_s
    row["diverged"] = diverged_at_s is not None
    if diverged_at_s is not None:
        row["funnel_held"] = False
        first = row.get("first_violation_s")
        row["first_violation_s"] = diverged_at_s if first is None else min(first, diverged_at_s)
    return row


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def kernel_rows(scenarios, out) -> list[dict]:
    """Rows from the batch kernel's metric accumulators (``compiled.run``):
    the same quantities :func:`compute_metrics` takes from a time series, on
    the same samples."""
    mf, ma = out["metrics_scalar"], out["metrics_axis"]
    names = axis_names(3)
    rows = []
    for i, s in enumerate(scenarios):
        diverged = _num(mf[i, MS.diverged])
        samples, window = mf[i, MS.samples], mf[i, MS.window]
        if samples < 2:
            row = _diverged_row(names, diverged)
        else:
            # a run that diverged before its window has whole-run metrics but no windowed ones,
            # as compute_metrics gives it
            gone = np.full(3, np.nan) if window < 2 else None
            seconds = mf[i, MS.window_t1] - mf[i, MS.window_t0]
            a = ma[i]
            sat = s.controller_params.saturation.enabled
            row = {
                "funnel_held": bool(mf[i, MS.violations] == 0),
                "diverged": diverged is not None,
                "min_funnel_margin": _num(a[:, MA.margin].min()),
                "first_violation_s": _num(mf[i, MS.first_violation]),
                "violation_fraction": float(mf[i, MS.violations] / samples),
                "saturation_fraction": float(a[:, MA.saturated].sum() / (3 * samples)) if sat else 0.0,
            }
            per_axis = {
                "rms_error_rad": gone if gone is not None else np.sqrt(a[:, MA.sum_e2] / window),
                "max_abs_error_rad": gone if gone is not None else a[:, MA.max_e],
                "max_abs_u": a[:, MA.max_u],
                "input_total_variation_per_s": gone if gone is not None else a[:, MA.tv] / seconds,
                "min_funnel_margin_per_axis": a[:, MA.margin],
            }
            for key in PER_AXIS_KEYS:
                for axis, value in zip(names, per_axis[key]):
                    row[f"{key}.{axis}"] = _num(value)
        row = _mark_diverged(row, diverged)
        row["engine"] = "compiled"
        rows.append(row)
    return rows


def fly_metrics(scenarios, *, engine: str = "auto") -> list[dict]:
    """Flat metrics of each scenario (see :func:`flatten`), plus
    ``diverged_at_s`` (None when the run finished) and ``engine``. A run that
    diverged counts as not holding its bounds, from the time it diverged.

    ``engine``: ``"auto"`` (compiled batch where it applies), ``"numpy"`` or
    ``"compiled"`` (raises :class:`~ppc_mav.sim.compiled.NotCompilable`).
    The compiled engine records no time series: its kernel folds each
    sample into the metrics as it flies, so memory does not grow with the
    length of the runs.
    """
    scenarios = list(scenarios)
    if not scenarios:
        return []
    if engine in ("auto", "compiled"):
        try:
            # one kernel batch per set of run settings (a sweep over the control rate mixes them)
            groups: dict[tuple, list[int]] = {}
            for i, s in enumerate(scenarios):
                groups.setdefault(_run_key(s), []).append(i)
            rows: list = [None] * len(scenarios)
            for members in groups.values():
                for i, row in zip(members, _fly_compiled([scenarios[i] for i in members])):
                    rows[i] = row
            return rows
        except compiled.NotCompilable:
            if engine == "compiled":
                raise
    rows = []
    for s in scenarios:
        r = simulate(s, engine="numpy")
        row = flatten(compute_metrics(r.timeseries, transient_s=s.run.transient_s, diverged_at_s=r.diverged_at_s))
        row = _mark_diverged(row, r.diverged_at_s)
        row["engine"] = r.engine
        rows.append(row)
    return rows


def _run_key(s) -> tuple:
    """The run settings a kernel batch must share."""
    return (s.run.steps, s.run.control_rate_hz, s.run.physics_substeps, s.run.record_every, s.run.transient_s)


def _fly_compiled(scenarios) -> list[dict]:
    packed = compiled.pack(scenarios)
    runs = {_run_key(s) for s in scenarios}
    if len(runs) != 1:
        raise compiled.NotCompilable("a batch must share steps, control rate, sub-steps, record_every and transient_s")
    steps, rate, substeps, every, transient = runs.pop()
    out = compiled.run(
        packed, steps=steps, dt=1.0 / rate, substeps=substeps, record_every=every, record=False, transient_s=transient
    )
    return kernel_rows(scenarios, out)
