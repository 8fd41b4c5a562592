"""One vehicle's PPC step, compiled: :class:`CompiledPPC`, the autopilot's hot path.

:class:`CompiledPPC` is :class:`~ppc_mav.control.ppc.PPCController` for the
attitude case (order 2, width 3, the observer on subsystem 2, b diagonal):
the same ``init / restart_funnel / step`` and the same results, to rounding
(``tests/test_compiled.py`` holds it to the reference). :func:`ppc_step` is
the law of :mod:`ppc_mav.control.attitude_law`, called axis by axis through
:mod:`.law`; what is written here is only the order of evaluation and where
each number is kept (:mod:`.layout`).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..control.observer import rbf_centres
from . import NotCompilable, inline, require, scalar_kernel
from . import law as L
from .layout import (
    AXIS,
    AXIS_ROWS,
    OUT,
    OUT_ROWS,
    SCALAR,
    SCALARS,
    axis_rows,
    scalar_row,
    state_offsets,
    state_slots,
)

_offsets = inline(state_offsets)
# the (2, 3) fields of Diagnostics in the output block (layout.OUT_ROWS)
_Z, _DELTA_HAT, _W_NORM = (
    slice(OUT.z1, OUT.z2 + 1),
    slice(OUT.nan_1, OUT.delta_hat + 1),
    slice(OUT.nan_2, OUT.w_norm + 1),
)


@scalar_kernel
def ppc_step(P, sc, grid, state, t, x, ref, scratch, out):
    """One PPC update in place: ``PPCController.step`` for one vehicle.

    ``P[AXIS.row, axis]`` and ``sc[SCALAR.name]`` the parameters
    (:mod:`.layout`), ``grid`` (2, L) the values of the RBF centre grid on
    each of its two inputs (the neurons are its L x L points, in
    ``observer.rbf_centres``' order), ``state`` the buffer of
    :func:`~.layout.state_offsets` (advanced to ``t``), ``x`` (6,) [angles
    (rad), rates (rad/s)], ``ref`` (3, 3) [yd, yd', yd''], ``scratch``
    (3, L^2 + 1 + 2 L), ``out`` the rows of :data:`~.layout.OUT_ROWS`. Returns
    False when the command or the state is not finite; ``state`` has then
    moved forward and is the caller's to restore.
    """
    side = grid.shape[1]
    k = side * side
    T0, TP, CL, CU, XH, GM, WW, XR, GR, WR, _end = _offsets(k)
    alpha, theta, cw = sc[SCALAR.alpha], sc[SCALAR.tanh_width], sc[SCALAR.centre_width]
    projection, threshold = sc[SCALAR.projection] > 0.5, sc[SCALAR.projection_threshold]
    saturated, bound = sc[SCALAR.saturated] > 0.5, sc[SCALAR.bound]
    gamma_in_error = sc[SCALAR.gamma_in_error] > 0.5
    dt = L.elapsed(t, state[TP], sc[SCALAR.max_dt], L.minimum, L.maximum)
    for i in range(XH, XR):  # observer, compensator and weights to t (forward Euler)
        state[i] = L.propagate(state[i], state[i + XR - XH], dt)
    # observer estimate, eq. (14) read as (15): W^T S + nu tanh(s/theta) + k0 sig(s),
    # the Gaussians (11) as products of one factor per input (law.rbf_factor)
    scale = -1.0 / (cw * cw)
    f0, f1 = k + 1, k + 1 + side  # where the factors are kept in scratch
    for a in range(3):
        rate = x[3 + a]
        s = rate - state[XH + a]
        scratch[a, k] = s
        for p in range(side):
            scratch[a, f0 + p] = L.rbf_factor(rate, grid[0, p], scale, L.exp)
            scratch[a, f1 + p] = L.rbf_factor(state[XR + a], grid[1, p], scale, L.exp)
        nn = 0.0
        for p in range(side):
            for r in range(side):
                q = p * side + r
                act = scratch[a, f0 + p] * scratch[a, f1 + r]
                scratch[a, q] = act
                nn += state[WW + a * k + q] * act
        out[OUT.delta_hat, a] = L.disturbance_estimate(nn, s, P[AXIS.nu, a], theta, P[AXIS.k0, a], alpha, L.tanh, L.sig)
    # the law, per axis: funnel, step 1 in closed form, the last step
    tau = t - state[T0]
    zz = zw = zbz = 0.0
    for a in range(3):
        lo, hi, lo_d, hi_d, lo_dd, hi_dd = L.bounds(
            tau, P[AXIS.rho0, a], P[AXIS.rho_inf, a], P[AXIS.decay, a], state[CL + a], state[CU + a], L.exp
        )
        width = hi - lo
        e = x[a] - ref[0, a]
        z1 = L.transform(e, lo, hi)
        k1 = P[AXIS.k1, a]
        alpha1 = L.virtual_control_first(0.0, 0.0, ref[1, a], z1, L.iota(e, lo, hi, lo_d, hi_d), width, k1)
        _, alpha1_rate = L.first_step_rates(
            x[3 + a], 0.0, ref[1, a], ref[2, a], z1, width, hi_d - lo_d, hi_dd - lo_dd, lo_d + hi_d, lo_dd + hi_dd, k1
        )
        gam = state[GM + a]
        z2 = L.last_error(x[3 + a], alpha1, gam, gamma_in_error)
        b0, b1 = (1, 2) if a == 0 else ((2, 0) if a == 1 else (0, 1))
        f2 = L.known_drift_axis(x[3 + b0], x[3 + b1], P[AXIS.m_drift, a])
        w = L.last_step(
            L.first_step_coupling(z1, width), P[AXIS.k2, a], z2, f2, out[OUT.delta_hat, a], alpha1_rate, gam, saturated
        )
        out[OUT.e, a], out[OUT.lower, a], out[OUT.upper, a] = e, lo, hi
        out[OUT.z1, a], out[OUT.z2, a], out[OUT.v, a] = z1, z2, w  # v holds w until the final law
        dz, dw, db = L.projection_terms(z2, w, P[AXIS.m_gain, a])
        zz += dz
        zw += dw
        zbz += db
    projecting = L.projects(zz, threshold, projection)
    ratio = zw / zbz if projecting else 0.0
    for a in range(3):
        v = L.final_command(out[OUT.z2, a], out[OUT.v, a], P[AXIS.m_gain, a], ratio, projecting)
        out[OUT.v, a] = v
        out[OUT.u, a] = L.clip(v, bound, L.minimum, L.maximum) if saturated else v
    for a in range(3):
        if not (math.isfinite(out[OUT.u, a]) and math.isfinite(x[a]) and math.isfinite(x[3 + a])):
            return False
    # rates for the next propagation: observer (14), adaptive law (16), compensator (61)
    for a in range(3):
        b0, b1 = (1, 2) if a == 0 else ((2, 0) if a == 1 else (0, 1))
        gain = P[AXIS.m_gain, a]
        f2 = L.known_drift_axis(x[3 + b0], x[3 + b1], P[AXIS.m_drift, a])
        state[XR + a] = L.observer_rate(gain * out[OUT.u, a], f2, out[OUT.delta_hat, a])
        s = scratch[a, k]
        norm = 0.0
        for q in range(k):
            wq = state[WW + a * k + q]
            state[WR + a * k + q] = L.weight_rate(P[AXIS.learn, a], scratch[a, q], s, P[AXIS.kappa, a], wq)
            norm += wq * wq
        out[OUT.w_norm, a] = math.sqrt(norm)
        if saturated:
            state[GR + a] = L.compensator_rate(state[GM + a], gain, bound, out[OUT.v, a], L.tanh)
        out[OUT.gamma, a] = state[GM + a]
    state[TP] = t
    return True


_N_AXIS, _N_SCALAR, _N_OUT = len(AXIS_ROWS), len(SCALARS), len(OUT_ROWS)


def workspace_offsets(side, state_size):
    """Where :class:`CompiledPPC` keeps its arrays in one buffer, for a centre
    grid of ``side`` values per input: the parameters ``P`` (AXIS rows x 3),
    ``sc``, the grid (2, side), the scratch (3, side^2 + 1 + 2 side), the
    outputs (OUT rows x 3), the saved state (``state_size``); and the end. One buffer, so a
    step entered from Python passes one array for all of them: numba's
    dispatcher unboxes each array argument, and that cost more than the step.
    Plain arithmetic: the kernel inlines it, the controller lays out by it."""
    k = side * side
    sc = _N_AXIS * 3
    grid = sc + _N_SCALAR
    scratch = grid + 2 * side
    out = scratch + 3 * (k + 1 + 2 * side)
    saved = out + _N_OUT * 3
    return 0, sc, grid, scratch, out, saved, saved + state_size


_workspace = inline(workspace_offsets)


@scalar_kernel
def _step_in_place(work, side, state, t, x, ref):
    """:func:`ppc_step` on the arrays of ``work`` (:func:`workspace_offsets`),
    putting ``state`` back as it was when the step is not finite."""
    o_p, o_sc, o_grid, o_scratch, o_out, o_saved, end = _workspace(side, state.size)
    P = work[o_p:o_sc].reshape((_N_AXIS, 3))
    grid = work[o_grid:o_scratch].reshape((2, side))
    scratch = work[o_scratch:o_out].reshape((3, side * side + 1 + 2 * side))
    out = work[o_out:o_saved].reshape((_N_OUT, 3))
    saved = work[o_saved:end]
    for i in range(state.size):
        saved[i] = state[i]
    ok = ppc_step(P, work[o_sc:o_grid], grid, state, t, x, ref, scratch, out)
    if not ok:
        for i in range(state.size):
            state[i] = saved[i]
    return ok


@scalar_kernel
def _step_checked(work, side, state, t, x, ref):
    """:func:`_step_in_place` and then the funnel check of
    :meth:`~ppc_mav.autopilot.attitude.AttitudeControl.step`: 0 stepped, 1
    not finite, 2 a normalised error outside (-1, 1) (NaN too). On 1 and 2
    ``state`` is as it was."""
    if not _step_in_place(work, side, state, t, x, ref):
        return 1
    o_out, o_saved = _workspace(side, state.size)[4:6]
    for a in range(3):
        if not abs(work[o_out + OUT.z1 * 3 + a]) < 1.0:
            for i in range(state.size):
                state[i] = work[o_saved + i]
            return 2
    return 0


@scalar_kernel
def measured_state(prev, first, roll, pitch, yaw, p, q, r, out):
    """The law's measurement of one ATTITUDE, into ``out`` (9,): the angles
    unwrapped against ``prev`` (3,), the last measurement's (taken as they
    come on the ``first``), their rates from the body rates ``p, q, r``, then
    the body rates. 0, or 1 with ``out`` not written when a value is not
    finite or the pitch is at gimbal lock: the caller's plain path says which."""
    for v in (roll, pitch, yaw, p, q, r):
        if not math.isfinite(v):
            return 1
    if first:
        a0, a1, a2 = roll, pitch, yaw
    else:
        for i in range(3):
            if not math.isfinite(prev[i]):
                return 1
        a0, a1, a2 = L.unwrapped(prev[0], roll), L.unwrapped(prev[1], pitch), L.unwrapped(prev[2], yaw)
    ct = math.cos(a1)
    if L.gimbal_locked(ct):
        return 1
    d0, d1, d2 = L.euler_rate_map(a0, a1, ct, p, q, r)
    out[0], out[1], out[2], out[3], out[4], out[5] = a0, a1, a2, d0, d1, d2
    out[6], out[7], out[8] = p, q, r
    return 0


@scalar_kernel
def mission_reference(rows, t, out):
    """``trajectories.harmonic_sums`` compiled: the autopilot's AUTO.MISSION
    reference (:class:`~ppc_mav.autopilot.setpoint.MissionReference`)."""
    L.harmonic_sums(rows, t, out)


@functools.cache
def _views(k: int) -> tuple:
    """``(name, slice, shape)`` of every named view of a state buffer for ``k`` neurons."""
    return tuple((name, where, (3, k) if name in ("W", "W_rate") else None) for name, where in state_slots(k).items())


class CompiledPPCState:
    """The state of :class:`CompiledPPC`: one buffer, ``buf``, laid out by
    :func:`~.layout.state_offsets`, so a copy is one array copy. Named views
    of it (``t0``, ``t_prev``, ``c_lower``, ``c_upper``, ``xhat``, ``gam``,
    ``W``, their rates, ``propagated`` and ``rates``) are made when read."""

    __slots__ = ("buf", "k")

    def __init__(self, buf: np.ndarray, k: int):
        self.buf, self.k = buf, k

    def __getattr__(self, name):
        for view, where, shape in _views(self.k):
            if view == name:
                v = self.buf[where]
                return float(v[0]) if name == "t0" else (v.reshape(shape) if shape else v)
        raise AttributeError(name)

    def copy(self) -> CompiledPPCState:
        return CompiledPPCState(self.buf.copy(), self.k)


class CompiledPPC:
    """:class:`~ppc_mav.control.ppc.PPCController` for the attitude case,
    compiled (see the module docstring). ``step`` is pure, as the reference's:
    it copies the state buffer once and steps the copy in place.
    :meth:`step_into` steps a state in place, for callers that keep no old
    states."""

    #: ``step`` raises no numpy floating-point warnings: the compiled step is
    #: not numpy's, numpy only copies around it, and a non-finite step's
    #: arithmetic is done with them silenced (callers need not silence them)
    numpy_free = True

    def __init__(self, params, model):
        require()
        if tuple(params.observer.observed) != (False, True) or params.order != 2 or params.width != 3:
            raise NotCompilable("only order 2, width 3, observer on subsystem 2 is compiled")
        if not (hasattr(model, "params") and hasattr(model.params, "input_gains")):
            raise NotCompilable(f"model {type(model).__name__} has no compiled form")
        from ..control.ppc import Diagnostics, PPCController

        self._Diagnostics = Diagnostics
        self.reference_controller = PPCController(params, model)  # validation, init's bound scales
        self.params, self.model = params, model
        values = np.asarray(params.observer.centres, dtype=float)
        self._side = values.size
        self.k = rbf_centres(values, 2).shape[0]
        at = workspace_offsets(self._side, state_offsets(self.k)[-1])
        self._work = np.zeros(at[-1])
        self.P = self._work[at[0] : at[1]].reshape(_N_AXIS, 3)
        for name, value in axis_rows(params, model.params).items():
            self.P[getattr(AXIS, name)] = value
        self.sc = self._work[at[1] : at[2]]
        self.sc[:] = scalar_row(params)
        self.grid = self._work[at[2] : at[3]].reshape(2, self._side)
        self.grid[:] = values  # the grid of observer.rbf_centres(values, 2): the same values on both inputs
        self._scratch = self._work[at[3] : at[4]].reshape(3, self.k + 1 + 2 * self._side)
        #: outputs of the last step_into, rows as layout.OUT_ROWS
        self.out = self._work[at[4] : at[5]].reshape(_N_OUT, 3)
        self.out[[OUT.nan_1, OUT.nan_2]] = np.nan

    def warm_up(self) -> None:
        """One step on a harmless state, so numba compiles (or loads its
        cache) before the first real step needs it."""
        x = np.zeros((2, 3))
        ref = np.zeros((3, 3))
        try:
            state = self.init(0.0, x, ref)
        except ValueError:
            return  # an initial bound that excludes zero error: nothing to warm
        self.step(state, 0.001, x, ref)
        self.step_checked(state, 0.001, np.zeros(6), ref)  # the autopilot's hot path

    def init(self, t, x, ref) -> CompiledPPCState:
        ref_state = self.reference_controller.init(t, x, ref)
        st = CompiledPPCState(np.zeros(state_offsets(self.k)[-1]), self.k)
        st.buf[0] = float(t)
        st.t_prev[:] = float(t)
        st.c_lower[:], st.c_upper[:] = ref_state.c_lower, ref_state.c_upper
        st.xhat[:] = np.asarray(x, dtype=float)[1]
        return st

    def restart_funnel(self, state: CompiledPPCState, t, x, ref) -> CompiledPPCState:
        fresh = self.init(t, x, ref)
        new = state.copy()
        new.buf[0] = fresh.buf[0]
        new.c_lower[:], new.c_upper[:] = fresh.c_lower, fresh.c_upper
        return new

    def step(self, state: CompiledPPCState, t, x, ref):
        """``(u, new_state, diagnostics)``; ``state`` is not changed. A
        non-finite step returns NaN for ``u`` and the old state."""
        buf = state.buf.copy()
        xs = np.ascontiguousarray(x, dtype=float).reshape(6)
        ref = np.ascontiguousarray(ref, dtype=float)
        if ppc_step(self.P, self.sc, self.grid, buf, float(t), xs, ref, self._scratch, self.out):
            rows = self.out.copy()
            return rows[OUT.u], CompiledPPCState(buf, self.k), self._diagnostics(rows)
        rows = self.out.copy()
        rows[OUT.z1 : OUT.u + 1] = np.nan
        with np.errstate(all="ignore"):  # a non-finite step: numpy's arithmetic on what it left
            rows[OUT.e], rows[OUT.gamma] = xs[:3] - ref[0], CompiledPPCState(buf, self.k).gam
        return rows[OUT.u], state, self._diagnostics(rows)

    #: the output block's rows of Diagnostics' vector fields (e, lower, upper, v, u, gamma)
    _ROWS = (OUT.e, OUT.lower, OUT.upper, OUT.v, OUT.u, OUT.gamma)

    def _diagnostics(self, r: np.ndarray):
        """The :class:`~ppc_mav.control.ppc.Diagnostics` of an output block: views of ``r``."""
        e, lower, upper, v, u, gamma = self._ROWS
        # the tuple itself, without the NamedTuple constructor's Python-level call (every step)
        return tuple.__new__(
            self._Diagnostics, (r[e], r[lower], r[upper], r[_Z], r[_DELTA_HAT], r[_W_NORM], r[v], r[u], r[gamma])
        )

    def step_into(self, state: CompiledPPCState, t: float, x: np.ndarray, ref: np.ndarray) -> bool:
        """:meth:`step` in place: ``state`` advances to ``t`` and the outputs
        go to :attr:`out` (the same numbers as :meth:`step`, bit for bit).

        ``x``: (6,) float64, contiguous; ``ref``: (3, 3) float64, contiguous.
        Returns False when the command or the state is not finite; ``state``
        is then exactly as it was and :attr:`out` holds no meaningful values.
        """
        if x.shape != (6,) or ref.shape != (3, 3):
            raise ValueError(f"step_into takes x of shape (6,) and ref of shape (3, 3), got {x.shape} and {ref.shape}")
        return _step_in_place(self._work, self._side, state.buf, float(t), x, ref)

    def step_checked(self, state: CompiledPPCState, t: float, x: np.ndarray, ref: np.ndarray) -> int:
        """:meth:`step_into` with the autopilot's funnel check in the same
        compiled call: 0 stepped (the outputs in :attr:`out`), 1 not finite,
        2 a normalised error outside (-1, 1); ``state`` moves only on 0.
        ``x``, ``ref`` as :meth:`step_into` takes them (unchecked: the hot path's)."""
        return _step_checked(self._work, self._side, state.buf, t, x, ref)

    def snapshot(self, state: CompiledPPCState, x: np.ndarray, ref: np.ndarray):
        """The diagnostics of the last successful :meth:`step_into` (a copy)."""
        return self._diagnostics(self.out.copy())


def ppc_controller(params, model):
    """The PPC controller for ``params`` and ``model``: :class:`CompiledPPC`,
    compiled (or loaded from the cache) now, where it covers the case; the
    numpy :class:`~ppc_mav.control.ppc.PPCController` otherwise. Both follow
    the same protocol (``init``, ``restart_funnel``, ``step``)."""
    try:
        ctrl = CompiledPPC(params, model)
    except NotCompilable:
        from ..control.ppc import PPCController

        return PPCController(params, model)
    ctrl.warm_up()
    return ctrl
