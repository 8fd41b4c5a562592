"""A compiled closed loop for the paper's quadrotor case, N vehicles at once.

The numpy path (:mod:`ppc_mav.control.ppc` with :mod:`sitl`) is the
reference: readable, any order and width, jets for exact derivatives. It
costs about 150 us per closed-loop step, most of it numpy's per-call overhead
on 3-vectors. This module is the same computation for the case that matters
most -- the attitude model (72)-(74), order 2, width 3, the observer on
subsystem 2, either final law, optional saturation -- written as plain loops
and compiled with numba: :func:`pack` and :func:`run` fly a batch in the
SIMD kernel of :mod:`ppc_mav.sim.lanes`; :func:`ppc_step` and
:class:`CompiledPPC` are one controller update, the autopilot's hot path.
``tests/test_compiled.py`` and ``tests/test_lanes.py`` check that they
reproduce the reference trajectories.

numba is an optional dependency (the ``fast`` extra). Without it, or for a
scenario outside that case, :func:`pack` raises :class:`NotCompilable` with the
reason and callers use the reference path.

Every formula below is the one of the reference module named beside it; see
those docstrings for the equations and the decisions on the printed forms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

try:  # optional: the `fast` extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

from ..control import funnel
from ..control.observer import rbf_centres
from ..trajectories import Hold, SumOfSines


class NotCompilable(Exception):
    """The scenario is outside what the compiled engine covers (says why)."""


def available() -> bool:
    return numba is not None


@dataclass(frozen=True)
class Packed:
    """Per-vehicle parameters as arrays with a leading axis of N vehicles."""

    arrays: dict
    n_vehicles: int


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
        return _harmonics(ref.amplitude, ref.frequency_rad_s, ref.phase_rad or None,
                          ref.offset or np.zeros(ref.width))
    if isinstance(ref, Hold):
        z = np.zeros((3, 1))
        return np.asarray(ref.value, dtype=float), z, z.copy(), z.copy()
    raise NotCompilable(f"reference {type(ref).__name__} has no compiled form")


def pack(scenarios) -> Packed:
    """Arrays for the kernel from a list of scenarios (one per vehicle)."""
    if numba is None:
        raise NotCompilable("numba is not installed (pip install 'ppc-mav[fast]')")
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
        put("m_gain", pn.input_gains)
        put("m_drift", pn.drift_coefficients)
        d = s.disturbance.as_sinusoids()
        for name, v in zip(("d_off", "d_a", "d_w", "d_p"), d):
            put(name, v)
        for name, v in zip(("r_off", "r_a", "r_w", "r_p"), _reference_arrays(s.reference)):
            put(name, v)
        put("k1", c.gains[0])
        put("k2", c.gains[1])
        perf = s.performance
        put("rho0", perf.rho0)
        put("rho_inf", perf.rho_inf)
        put("decay", perf.decay_per_s)
        x0 = np.asarray(s.initial_state, dtype=float)
        e0 = x0[:3] - s.reference.derivatives(0.0, 0)[0]
        cl, cu = funnel.bound_scales(e0, np.asarray(perf.sigma_lower), np.asarray(perf.sigma_upper))
        put("c_lower", cl)
        put("c_upper", cu)
        o = c.observer
        put("nu", o.nu)
        put("k0", o.k0)
        put("learn", o.learning_rate)
        put("kappa", o.sigma_mod)
        put("centres", rbf_centres(o.centres, 2))
        sat = c.saturation
        put("scalars", [
            o.alpha, o.tanh_width, o.centre_width,
            1.0 if c.law == "projection" else 0.0, c.projection_threshold,
            1.0 if sat.enabled else 0.0, sat.bound if sat.enabled else 1.0,
            1.0 if (sat.enabled and sat.gamma_in_error) else 0.0, c.max_dt_s,
        ])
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
    shapes = {"y": (3,), "yd": (3,), "v": (3,), "u": (3,), "z": (2, 3), "delta_hat": (3,), "w_norm": (3,),
              "delta_true": (3,)}
    out = {key: np.full((n, samples, *shape), np.nan) for key, shape in shapes.items()}
    out["recorded"] = np.zeros(n, dtype=np.int64)
    return out


def run(packed: Packed, *, steps: int, dt: float, substeps: int, record_every: int,
        record: bool = True, transient_s: float = 0.0):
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
    P = np.ascontiguousarray(np.stack([a[name] for name in lanes.P_ROWS], axis=1))
    c0, c1 = _grid_axes(a["centres"])
    r_first, r_group = _groups(a["r_w"], a["r_p"])
    d_first, d_group = _groups(a["d_w"], a["d_p"])
    hr, hd = a["r_w"].shape[2], a["d_w"].shape[2]
    if 2 * 8 * r_first.size * (steps + 1) * 3 * hr > TABLE_BYTES:
        r_first = r_first[:0]
    if 8 * d_first.size * (steps + 1) * substeps * 9 * hd > TABLE_BYTES:
        d_first = d_first[:0]
    rsn = np.zeros((r_first.size, steps + 1, 3, hr))
    rcs = np.zeros_like(rsn)
    dsn = np.zeros((d_first.size, steps + 1, substeps, 3, 3, hd))
    lanes.sine_tables(np.ascontiguousarray(a["r_w"][r_first]), np.ascontiguousarray(a["r_p"][r_first]),
                      np.ascontiguousarray(a["d_w"][d_first]), np.ascontiguousarray(a["d_p"][d_first]),
                      steps, dt, substeps, rsn, rcs, dsn)
    mf = np.zeros((n, lanes.M_SCALARS))
    mf[:, [lanes.M_FIRST_VIOLATION, lanes.M_WINDOW_T0, lanes.M_WINDOW_T1, lanes.M_DIVERGED]] = np.nan
    ma = np.zeros((n, 3, lanes.A_COLUMNS))
    ma[:, :, lanes.A_MARGIN] = np.inf
    ma[:, :, lanes.A_LAST_U] = np.nan
    lanes.fly(lanes.block_width(n, numba.get_num_threads()), P, a["scalars"], c0, c1, a["x0"], a["r_a"], a["r_w"], a["r_p"], r_group, rsn, rcs,
              a["d_a"], a["d_w"], a["d_p"], d_group, dsn, steps, dt, substeps, record_every, float(transient_s),
              out["y"], out["yd"], out["v"], out["u"], out["z"], out["delta_hat"], out["w_norm"],
              out["delta_true"], out["recorded"], mf, ma)
    out["t"] = np.arange(nrec) * (record_every * dt)
    out["metrics_scalar"], out["metrics_axis"] = mf, ma
    return out


if numba is not None:
    _jit = numba.njit(cache=True, nogil=True)
else:  # plain Python stand-ins; pack() refuses before they could be called
    def _jit(f):
        return f




@_jit
def ppc_step(i, m_gain, m_drift, k1g, k2g, rho0, rho_inf, decay, c_lower, c_upper,
             nu, k0, learn, kappa, centres, scalars, t0, t, x, yd, yd1, yd2,
             xhat, xhat_rate, W, W_rate, gam, gam_rate, t_prev, S, s, dh, v, u, z1, z2, w, lo_out, hi_out):
    """One PPC update for vehicle ``i``: PPCController.step, in place.

    State (updated): ``xhat, xhat_rate, W, W_rate, gam, gam_rate`` and
    ``t_prev[0]``. Outputs: ``v, u, z1, z2, dh, lo_out, hi_out``; ``S, s, w``
    are scratch. Returns False (and changes no state) if the command or the
    state is not finite.
    """
    alpha, theta, cw = scalars[i, 0], scalars[i, 1], scalars[i, 2]
    proj, thr, sat, ub, gie, max_dt = (scalars[i, 3] > 0.5, scalars[i, 4], scalars[i, 5] > 0.5,
                                       scalars[i, 6], scalars[i, 7] > 0.5, scalars[i, 8])
    K = centres.shape[1]
    cen = centres[i]
    dtc = min(max(t - t_prev[0], 0.0), max_dt)
    for a in range(3):
        xhat[a] += dtc * xhat_rate[a]
        gam[a] += dtc * gam_rate[a]
        for q in range(K):
            W[a, q] += dtc * W_rate[a, q]
    # observer estimate, control.observer.estimate (eq. 14 read as 15)
    for a in range(3):
        s[a] = x[3 + a] - xhat[a]
        acc = 0.0
        for q in range(K):
            dx0 = x[3 + a] - cen[q, 0]
            dx1 = xhat_rate[a] - cen[q, 1]
            S[a, q] = math.exp(-(dx0 * dx0 + dx1 * dx1) / (cw * cw))
            acc += W[a, q] * S[a, q]
        sa = s[a]
        sig = 0.0
        if sa > 0.0:
            sig = sa ** alpha
        elif sa < 0.0:
            sig = -((-sa) ** alpha)
        dh[a] = acc + nu[i, a] * math.tanh(sa / theta) + k0[i, a] * sig
    # law: PPCController._chain_two and law
    tau = t - t0
    zz = 0.0
    zw = 0.0
    zbz = 0.0
    for a in range(3):
        dec = math.exp(-decay[i, a] * tau)
        gap = (rho0[i, a] - rho_inf[i, a]) * dec
        rho = gap + rho_inf[i, a]
        rho_d = -decay[i, a] * gap
        rho_dd = decay[i, a] * decay[i, a] * gap
        lo, hi = c_lower[i, a] * rho, c_upper[i, a] * rho
        lo_d, hi_d = c_lower[i, a] * rho_d, c_upper[i, a] * rho_d
        lo_dd, hi_dd = c_lower[i, a] * rho_dd, c_upper[i, a] * rho_dd
        lo_out[a], hi_out[a] = lo, hi
        width = hi - lo
        width_d = hi_d - lo_d
        width_dd = hi_dd - lo_dd
        e = x[a] - yd[a]
        zq = (2.0 * e - (lo + hi)) / width
        z1[a] = zq
        iota = (lo_d + hi_d) / width + ((2.0 * e - (lo + hi)) * (hi_d - lo_d)) / (width * width)
        kk = k1g[i, a]
        alpha1 = yd1[a] + 0.5 * width * (iota - kk * zq)
        x1_rate = x[3 + a]
        z1_rate = (2.0 * (x1_rate - yd1[a]) - (lo_d + hi_d) - zq * width_d) / width
        alpha1_rate = (yd2[a] + 0.5 * (lo_dd + hi_dd) + 0.5 * z1_rate * (width_d - kk * width)
                       + 0.5 * zq * (width_dd - kk * width_d))
        qc = 2.0 * zq / (width * (1.0 - zq * zq))
        xn = x[3 + a]
        zn = xn - alpha1 - gam[a] if gie else xn - alpha1
        z2[a] = zn
        b0, b1 = (1, 2) if a == 0 else ((2, 0) if a == 1 else (0, 1))
        fn = x[3 + b0] * x[3 + b1] * m_drift[i, a]
        wa = -qc - k2g[i, a] * zn - fn - dh[a] + alpha1_rate
        if sat:
            wa -= gam[a]
        w[a] = wa
        zz += zn * zn
        zw += zn * wa
        zbz += zn * m_gain[i, a] * zn
    use_proj = proj and zz > thr * thr
    for a in range(3):
        v[a] = z2[a] * (zw / zbz) if use_proj else w[a] / m_gain[i, a]
        u[a] = min(max(v[a], -ub), ub) if sat else v[a]
    for a in range(3):
        if not (math.isfinite(u[a]) and math.isfinite(x[a]) and math.isfinite(x[3 + a])):
            return False
    # rates for the next propagation (observer 14, adaptive law 16, eq. 61)
    for a in range(3):
        b0, b1 = (1, 2) if a == 0 else ((2, 0) if a == 1 else (0, 1))
        fn = x[3 + b0] * x[3 + b1] * m_drift[i, a]
        xhat_rate[a] = m_gain[i, a] * u[a] + fn + dh[a]
        for q in range(K):
            W_rate[a, q] = learn[i, a] * (S[a, q] * s[a] - kappa[i, a] * W[a, q])
        if sat:
            gam_rate[a] = -gam[a] + m_gain[i, a] * (ub * math.tanh(v[a] / ub) - v[a])
    t_prev[0] = t
    return True


class CompiledPPCState:
    """The state of :class:`CompiledPPC`: the arrays :func:`ppc_step` updates.

    ``xhat``, ``gam`` and ``W`` are views of one buffer, ``propagated``, and
    their rates of another, ``rates`` (both (6 + 3 K,): 3, 3, then 3 x K).
    ``propagated`` is what :func:`ppc_step` moves forward before it knows
    whether the step is finite, so :meth:`CompiledPPC.step_into` saves and
    restores it with one copy; and two buffers pass to the kernel faster than
    six arrays.
    """

    __slots__ = ("t0", "c_lower", "c_upper", "xhat", "xhat_rate", "W", "W_rate", "gam", "gam_rate", "t_prev",
                 "propagated", "rates")

    def _bind(self) -> None:
        """Point ``xhat, gam, W`` into ``propagated`` and their rates into ``rates``."""
        p, r = self.propagated, self.rates
        self.xhat, self.gam, self.W = p[0:3], p[3:6], p[6:].reshape(3, -1)
        self.xhat_rate, self.gam_rate, self.W_rate = r[0:3], r[3:6], r[6:].reshape(3, -1)

    def copy(self) -> "CompiledPPCState":
        new = CompiledPPCState()
        for name in ("t0", "c_lower", "c_upper", "t_prev", "propagated", "rates"):
            value = getattr(self, name)
            setattr(new, name, value.copy() if isinstance(value, np.ndarray) else value)
        new._bind()
        return new


class CompiledDiagnostics:
    """The :class:`~ppc_mav.control.ppc.Diagnostics` of one
    :meth:`CompiledPPC.step_into`, from a copy of that step's outputs taken
    when it is made; the arrays are built when a field is first read.

    Building the ten arrays costs more than the compiled step itself, and the
    autopilot reads them only when a telemetry message is due. ``u`` and
    ``v`` are views of the copy, ready at once.
    """

    __slots__ = ("_rows", "_propagated", "_e", "_full", "u", "v")

    def __init__(self, rows: np.ndarray, propagated: np.ndarray, e: np.ndarray):
        self._rows, self._propagated, self._e = rows, propagated, e
        self._full = None
        self.v, self.u = rows[CompiledPPC.V], rows[CompiledPPC.U]

    def full(self):
        """All fields as a :class:`~ppc_mav.control.ppc.Diagnostics`."""
        if self._full is None:
            from ..control.ppc import Diagnostics

            r = self._rows
            w = self._propagated[6:].reshape(3, -1)
            nan_row = np.full(3, np.nan)
            self._full = Diagnostics(
                e=self._e, lower=r[CompiledPPC.LOWER], upper=r[CompiledPPC.UPPER],
                z=r[CompiledPPC.Z1:CompiledPPC.Z2 + 1], delta_hat=np.array([nan_row, r[CompiledPPC.DELTA_HAT]]),
                w_norm=np.array([nan_row, np.sqrt((w * w).sum(axis=1))]), v=self.v, u=self.u,
                gamma=self._propagated[3:6])
        return self._full

    e = property(lambda self: self.full().e)
    lower = property(lambda self: self.full().lower)
    upper = property(lambda self: self.full().upper)
    z = property(lambda self: self.full().z)
    delta_hat = property(lambda self: self.full().delta_hat)
    w_norm = property(lambda self: self.full().w_norm)
    gamma = property(lambda self: self.full().gamma)


class CompiledPPC:
    """:class:`~ppc_mav.control.ppc.PPCController` for the attitude case
    (order 2, width 3, observer on subsystem 2), compiled: the autopilot's
    hot path. Same ``init / restart_funnel / step`` interface and results;
    ``tests/test_compiled.py`` holds it to the reference.

    :meth:`step_into` is the same step without the functional interface's
    copies: it advances the state in place and leaves its outputs in
    :attr:`out`, rows ``LOWER, UPPER, Z1, Z2, DELTA_HAT, V, U``.
    """

    LOWER, UPPER, Z1, Z2, DELTA_HAT, V, U = range(7)

    @staticmethod
    @_jit
    def _step_in_place(params, c_lower, c_upper, centres, scalars, t0, t, x, ref, propagated, rates, t_prev,
                       S, sw, out, saved):
        """:func:`ppc_step` on packed arguments (``params`` rows as in
        ``__init__``), saving ``propagated`` first and restoring it when the
        step is not finite. A numba call costs about 80 ns per array passed:
        this passes 13 instead of 33."""
        k = centres.shape[1]
        n = propagated.shape[0]
        for i in range(n):
            saved[i] = propagated[i]
        ok = ppc_step(0, params[0:1], params[1:2], params[2:3], params[3:4], params[4:5], params[5:6],
                      params[6:7], c_lower, c_upper, params[7:8], params[8:9], params[9:10], params[10:11],
                      centres, scalars, t0, t, x, ref[0], ref[1], ref[2],
                      propagated[0:3], rates[0:3], propagated[6:].reshape(3, k), rates[6:].reshape(3, k),
                      propagated[3:6], rates[3:6], t_prev, S, sw[0], out[4], out[5], out[6], out[2], out[3], sw[1],
                      out[0], out[1])
        if not ok:
            for i in range(n):
                propagated[i] = saved[i]
        return ok

    def __init__(self, params, model):
        if numba is None:
            raise NotCompilable("numba is not installed (pip install 'ppc-mav[fast]')")
        if tuple(params.observer.observed) != (False, True) or params.order != 2 or params.width != 3:
            raise NotCompilable("only order 2, width 3, observer on subsystem 2 is compiled")
        if not (hasattr(model, "params") and hasattr(model.params, "input_gains")):
            raise NotCompilable(f"model {type(model).__name__} has no compiled form")
        from ..control.ppc import Diagnostics, PPCController

        self._Diagnostics = Diagnostics
        self.reference_controller = PPCController(params, model)  # validation, init, c_lower/c_upper
        self.params = params
        self.model = model
        o, f, sat = params.observer, params.performance, params.saturation
        row = lambda v: np.ascontiguousarray(np.asarray(v, dtype=float)[None, :])
        self.m_gain, self.m_drift = row(model.params.input_gains), row(model.params.drift_coefficients)
        self.k1, self.k2 = row(params.gains[0]), row(params.gains[1])
        self.rho0, self.rho_inf, self.decay = row(f.rho0), row(f.rho_inf), row(f.decay_per_s)
        self.nu, self.k0, self.learn, self.kappa = row(o.nu), row(o.k0), row(o.learning_rate), row(o.sigma_mod)
        self.centres = np.ascontiguousarray(rbf_centres(o.centres, 2)[None, :, :])
        self.scalars = np.array([[o.alpha, o.tanh_width, o.centre_width,
                                  1.0 if params.law == "projection" else 0.0, params.projection_threshold,
                                  1.0 if sat.enabled else 0.0, sat.bound if sat.enabled else 1.0,
                                  1.0 if (sat.enabled and sat.gamma_in_error) else 0.0, params.max_dt_s]])
        k = self.centres.shape[1]
        self._scratch = [np.zeros((3, k))] + [np.zeros(3) for _ in range(9)]
        #: outputs of the last step_into, rows LOWER .. U
        self.out = np.zeros((7, 3))
        # rows m_gain, m_drift, k1, k2, rho0, rho_inf, decay, nu, k0, learn, kappa (see _step_in_place)
        self._params = np.ascontiguousarray(np.concatenate([
            self.m_gain, self.m_drift, self.k1, self.k2, self.rho0, self.rho_inf, self.decay,
            self.nu, self.k0, self.learn, self.kappa]))
        self._step_scratch = (np.zeros((3, k)), np.zeros((2, 3)))  # S; s and w
        self._saved = np.zeros(6 + 3 * k)

    def warm_up(self) -> None:
        """One step on a harmless state, so numba compiles (or loads its
        cache) before the first real step needs it."""
        x = np.zeros((2, 3))
        ref = np.zeros((3, 3))
        try:
            self.step(self.init(0.0, x, ref), 0.001, x, ref)
        except ValueError:
            pass  # an initial bound that excludes zero error: nothing to warm

    def init(self, t, x, ref) -> CompiledPPCState:
        ref_state = self.reference_controller.init(t, x, ref)
        st = CompiledPPCState()
        st.t0 = float(t)
        st.c_lower = np.ascontiguousarray(ref_state.c_lower[None, :], dtype=float)
        st.c_upper = np.ascontiguousarray(ref_state.c_upper[None, :], dtype=float)
        st.propagated = np.zeros(6 + 3 * self.centres.shape[1])
        st.rates = np.zeros_like(st.propagated)
        st._bind()
        st.xhat[:] = np.asarray(x, dtype=float)[1]
        st.t_prev = np.array([float(t)])
        return st

    def restart_funnel(self, state: CompiledPPCState, t, x, ref) -> CompiledPPCState:
        fresh = self.init(t, x, ref)
        new = state.copy()
        new.t0, new.c_lower, new.c_upper = fresh.t0, fresh.c_lower, fresh.c_upper
        return new

    def step(self, state: CompiledPPCState, t, x, ref):
        st = state.copy()
        xs = np.asarray(x, dtype=float).reshape(6)
        ref = np.ascontiguousarray(ref, dtype=float)
        S, s, dh, v, u, z1, z2, w, lo, hi = self._scratch
        ok = ppc_step(0, self.m_gain, self.m_drift, self.k1, self.k2, self.rho0, self.rho_inf, self.decay,
                      st.c_lower, st.c_upper, self.nu, self.k0, self.learn, self.kappa, self.centres, self.scalars,
                      st.t0, float(t), xs, ref[0], ref[1], ref[2], st.xhat, st.xhat_rate, st.W, st.W_rate,
                      st.gam, st.gam_rate, st.t_prev, S, s, dh, v, u, z1, z2, w, lo, hi)
        nan_row = np.full(3, np.nan)
        if not ok:
            return nan_row, state, self._Diagnostics(
                e=xs[:3] - ref[0], lower=lo.copy(), upper=hi.copy(), z=np.full((2, 3), np.nan),
                delta_hat=np.full((2, 3), np.nan), w_norm=np.full((2, 3), np.nan), v=nan_row, u=nan_row,
                gamma=st.gam.copy())
        diag = self._Diagnostics(
            e=xs[:3] - ref[0], lower=lo.copy(), upper=hi.copy(), z=np.array([z1, z2]),
            delta_hat=np.array([nan_row, dh]), w_norm=np.array([nan_row, np.sqrt((st.W * st.W).sum(axis=1))]),
            v=v.copy(), u=u.copy(), gamma=st.gam.copy(),
        )
        return diag.u, st, diag

    def step_into(self, state: CompiledPPCState, t: float, x: np.ndarray, ref: np.ndarray) -> bool:
        """:meth:`step` in place: ``state`` advances to ``t`` and the outputs
        go to :attr:`out` (the same numbers as :meth:`step`, bit for bit).

        ``x``: (6,) float64, contiguous, [angles (rad), their rates (rad/s)];
        ``ref``: (3, 3) float64, contiguous, [yd, yd', yd''].

        Returns False when the command or the state is not finite; ``state``
        is then exactly as it was (the kernel moves the observer, the weights
        and the compensator forward before it can tell, so they are saved
        first and put back) and :attr:`out` holds no meaningful values.
        """
        if x.shape != (6,) or ref.shape != (3, 3):
            raise ValueError(f"step_into takes x of shape (6,) and ref of shape (3, 3), got {x.shape} and {ref.shape}")
        S, sw = self._step_scratch
        return self._step_in_place(self._params, state.c_lower, state.c_upper, self.centres, self.scalars,
                                   state.t0, float(t), x, ref, state.propagated, state.rates, state.t_prev,
                                   S, sw, self.out, self._saved)

    def snapshot(self, state: CompiledPPCState, x: np.ndarray, ref: np.ndarray) -> CompiledDiagnostics:
        """The diagnostics of the last successful :meth:`step_into` with these ``state``, ``x``, ``ref``."""
        return CompiledDiagnostics(self.out.copy(), state.propagated.copy(), x[:3] - ref[0])
