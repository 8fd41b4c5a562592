"""A compiled closed loop for the paper's quadrotor case, N vehicles at once.

The numpy path (:mod:`ppc_mav.control.ppc` with :mod:`sitl`) is the
reference: readable, any order and width, jets for exact derivatives. It
costs about 150 us per closed-loop step, most of it numpy's per-call overhead
on 3-vectors. This module is the same computation for the case that matters
most -- the attitude model (72)-(74), order 2, width 3, the observer on
subsystem 2, either final law, optional saturation -- written as plain loops
and compiled with numba: :func:`pack` puts N scenarios into the arrays of
:mod:`ppc_mav.kernels.layout` and :func:`run` flies them in the SIMD kernel
of :mod:`ppc_mav.kernels.lanes`. (One controller update, the autopilot's hot
path, is :class:`ppc_mav.kernels.controller.CompiledPPC`.)
``tests/test_compiled.py`` and ``tests/test_lanes.py`` check that they
reproduce the reference trajectories.

numba is an optional dependency (the ``fast`` extra). Without it, or for a
scenario outside that case, :func:`pack` raises :class:`NotCompilable` with the
reason and callers use the reference path.

The kernels compile the per-axis law of :mod:`ppc_mav.control.attitude_law`;
nothing here writes a formula of the law.
"""

from __future__ import annotations

import functools
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .. import kernels
from ..control import funnel
from ..control.observer import rbf_centres
from ..kernels import NotCompilable, available
from ..kernels.layout import AXIS_ROWS, axis_rows, metric_accumulators, scalar_row
from ..trajectories import Hold, SumOfSines

__all__ = ["NotCompilable", "Packed", "available", "empty_record", "pack", "run"]


@dataclass(frozen=True)
class Packed:
    """Per-vehicle parameters as arrays with a leading axis of N vehicles,
    and what :func:`run` derives from them (:func:`_derive`), made at the
    first run rather than at every run: a sweep or a bench flies one pack
    many times, and the numpy batch, which reads only ``arrays``, none."""

    arrays: dict
    n_vehicles: int

    @functools.cached_property
    def derived(self) -> dict:
        return _derive(self.arrays)


def _harmonics(rows_a, rows_w, rows_p, offset, m=3):
    h = max(1, max(len(r) for r in rows_a))
    a, w, p = np.zeros((m, h)), np.zeros((m, h)), np.zeros((m, h))
    for j in range(m):
        k = len(rows_a[j])
        a[j, :k], w[j, :k] = rows_a[j], rows_w[j]
        if rows_p is not None:
            p[j, :k] = rows_p[j]
    return np.asarray(offset, dtype=float), a, w, p


def _reference_arrays(ref):
    if isinstance(ref, SumOfSines):
        return _harmonics(ref.amplitude, ref.frequency_rad_s, ref.phase_rad or None, ref.offset or np.zeros(ref.width))
    if isinstance(ref, Hold):
        z = np.zeros((3, 1))
        return np.asarray(ref.value, dtype=float), z, z.copy(), z.copy()
    raise NotCompilable(f"reference {type(ref).__name__} has no compiled form")


def pack(scenarios) -> Packed:
    """Arrays for the kernel from a list of scenarios (one per vehicle)."""
    kernels.require()
    cols: dict[str, list] = {}

    def put(name, value):
        cols.setdefault(name, []).append(np.asarray(value, dtype=float))

    for s in scenarios:
        if s.vehicle_model != "paper_attitude":
            raise NotCompilable(f"vehicle model {s.vehicle_model!r}: only 'paper_attitude' is compiled")
        if s.controller_kind != "ppc":
            raise NotCompilable(f"controller {s.controller_kind!r}: only 'ppc' is compiled")
        c = s.controller_params
        if tuple(c.observer.observed) != (False, True):
            raise NotCompilable("only the observer on subsystem 2 (observed = [false, true]) is compiled")
        if not hasattr(s.disturbance, "as_sinusoids"):
            raise NotCompilable(f"disturbance {type(s.disturbance).__name__} has no compiled form")
        pp, pn = s.plant_params, s.nominal_params
        put("p_gain", pp.input_gains)
        put("p_drift", pp.drift_coefficients)
        put("p_gyro", pp.gyro_coefficients)
        for name, value in axis_rows(c, pn, s.performance).items():
            put(name, value)
        d = s.disturbance.as_sinusoids()
        for name, v in zip(("d_off", "d_a", "d_w", "d_p"), d):
            put(name, v)
        for name, v in zip(("r_off", "r_a", "r_w", "r_p"), _reference_arrays(s.reference)):
            put(name, v)
        perf = s.performance
        x0 = np.asarray(s.initial_state, dtype=float)
        e0 = x0[:3] - s.reference.derivatives(0.0, 0)[0]
        cl, cu = funnel.bound_scales(e0, np.asarray(perf.sigma_lower), np.asarray(perf.sigma_upper))
        put("c_lower", cl)
        put("c_upper", cu)
        put("centres", rbf_centres(c.observer.centres, 2))
        put("scalars", scalar_row(c))
        put("x0", x0)
    arrays = {}
    for name, values in cols.items():
        shapes = {v.shape for v in values}
        if len(shapes) != 1:
            # harmonics or grids of different sizes: pad with zeros
            if name in ("d_a", "d_w", "d_p", "r_a", "r_w", "r_p"):
                h = max(v.shape[1] for v in values)
                values = [np.pad(v, ((0, 0), (0, h - v.shape[1]))) for v in values]
            else:
                raise NotCompilable(f"{name}: differs in shape between vehicles ({sorted(shapes)})")
        arrays[name] = np.ascontiguousarray(np.stack(values))
    return Packed(arrays=arrays, n_vehicles=len(scenarios))


def _derive(a: dict) -> dict:
    """The kernel's per-axis parameter block, the centre grids' axes, and the
    vehicles' groups of shared reference and disturbance frequencies."""
    c0, c1 = _grid_axes(a["centres"])
    r_first, r_group = _groups(a["r_w"], a["r_p"])
    d_first, d_group = _groups(a["d_w"], a["d_p"])
    return {
        "P": np.ascontiguousarray(np.stack([a[name] for name in AXIS_ROWS], axis=1)),
        "c0": c0,
        "c1": c1,
        "r_first": r_first,
        "r_group": r_group,
        "d_first": d_first,
        "d_group": d_group,
    }


#: Sine tables larger than this (bytes) are not built; the kernel then
#: evaluates the sines per vehicle, as it must when every vehicle has its own.
TABLE_BYTES = 256 * 2**20


def _groups(*arrays):
    """Index of each vehicle's row among the distinct rows of ``arrays``."""
    key = np.concatenate([a.reshape(a.shape[0], -1) for a in arrays], axis=1)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return first, np.ascontiguousarray(inverse.reshape(-1), dtype=np.int64)


def _grid_axes(centres):
    """The two axes of each vehicle's centre grid (``observer.rbf_centres``, ij order)."""
    k = centres.shape[1]
    side = round(math.sqrt(k))
    c0 = np.ascontiguousarray(centres[:, ::side, 0][:, :side])
    c1 = np.ascontiguousarray(centres[:, :side, 1])
    rebuilt = np.stack([np.repeat(c0, side, axis=1), np.tile(c1, (1, side))], axis=-1)
    if side * side != k or not np.array_equal(rebuilt, centres):
        raise NotCompilable("the observer's centres are not a square grid")
    return c0, c1


def empty_record(n: int, samples: int) -> dict:
    """The time series of ``n`` vehicles, ``samples`` long, all NaN, and
    ``recorded`` (samples each vehicle filled) at zero."""
    shapes = {
        "y": (3,),
        "yd": (3,),
        "v": (3,),
        "u": (3,),
        "z": (2, 3),
        "delta_hat": (3,),
        "w_norm": (3,),
        "delta_true": (3,),
    }
    out = {key: np.full((n, samples, *shape), np.nan) for key, shape in shapes.items()}
    out["recorded"] = np.zeros(n, dtype=np.int64)
    return out


def run(
    packed: Packed,
    *,
    steps: int,
    dt: float,
    substeps: int,
    record_every: int,
    record: bool = True,
    transient_s: float = 0.0,
):
    """Fly the packed vehicles in the batch kernel (:mod:`ppc_mav.sim.lanes`).

    Returns a dict of arrays with a leading axis of N: the time series
    (``y, yd, v, u, z, delta_hat, w_norm, delta_true``, NaN after a vehicle
    diverged; empty when ``record`` is False), ``recorded`` (samples each
    vehicle recorded), ``t``, and the metric accumulators ``metrics_scalar``
    / ``metrics_axis`` (see :func:`metrics_rows`) over the samples, the
    window starting at ``transient_s``.
    """
    from ..kernels import lanes

    a = packed.arrays
    n = packed.n_vehicles
    nrec = steps // record_every + 1
    kept = nrec if record else 0
    out = empty_record(n, kept)
    pre = packed.derived
    P, c0, c1 = pre["P"], pre["c0"], pre["c1"]
    r_first, r_group, d_first, d_group = pre["r_first"], pre["r_group"], pre["d_first"], pre["d_group"]
    hr, hd = a["r_w"].shape[2], a["d_w"].shape[2]
    if 2 * 8 * r_first.size * (steps + 1) * 3 * hr > TABLE_BYTES:
        r_first = r_first[:0]
    if 8 * d_first.size * (steps + 1) * substeps * 9 * hd > TABLE_BYTES:
        d_first = d_first[:0]
    rsn = np.zeros((r_first.size, steps + 1, 3, hr))
    rcs = np.zeros_like(rsn)
    dsn = np.zeros((d_first.size, steps + 1, substeps, 3, 3, hd))
    lanes.sine_tables(
        np.ascontiguousarray(a["r_w"][r_first]),
        np.ascontiguousarray(a["r_p"][r_first]),
        np.ascontiguousarray(a["d_w"][d_first]),
        np.ascontiguousarray(a["d_p"][d_first]),
        steps,
        dt,
        substeps,
        rsn,
        rcs,
        dsn,
    )
    mf, ma = metric_accumulators(n)
    record_arrays = tuple(
        out[key] for key in ("y", "yd", "v", "u", "z", "delta_hat", "w_norm", "delta_true", "recorded")
    )
    threads = kernels.threads()
    width = lanes.block_width(n, threads)
    blocks = -(-n // width)
    args = (
        (P, a["scalars"], c0, c1, a["x0"]),
        (a["r_a"], a["r_w"], a["r_p"], r_group, rsn, rcs),
        (a["d_a"], a["d_w"], a["d_p"], d_group, dsn),
        (int(steps), float(dt), int(substeps), int(record_every), float(transient_s)),
        record_arrays,
        (mf, ma),
    )
    tag = lanes.lane_tag(width, c0.shape[1])
    parts = max(1, min(threads, blocks))
    spans = [(blocks * i // parts, blocks * (i + 1) // parts) for i in range(parts)]
    if parts == 1:
        lanes.fly(tag, spans[0], *args)
    else:  # the kernel releases the GIL: one thread per core, each its own run of blocks
        with ThreadPoolExecutor(parts) as pool:
            for job in [pool.submit(lanes.fly, tag, span, *args) for span in spans]:
                job.result()
    out["t"] = np.arange(nrec) * (record_every * dt)
    out["metrics_scalar"], out["metrics_axis"] = mf, ma
    return out
