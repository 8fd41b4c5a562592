"""The compiled batch kernel's closed loop in plain numpy, N vehicles at once.

:mod:`ppc_mav.sim.compiled` flies the paper's quadrotor case -- the attitude
model (72)-(74), the PPC law with the observer on subsystem 2, either final
law, optional saturation -- as numba loops. This module is the same
computation -- the functions of :mod:`ppc_mav.control.attitude_law` and
``paper_attitude.acceleration_axis`` that the kernels compile, evaluated here
on arrays -- written as array operations over a leading axis of N vehicles: every signal is an
``(N, 3)`` array (``(N, 6)`` for the plant state, ``(N, 3, K)`` for the
observer weights and Gaussians, ``(N, 3, H)`` for harmonics), and one Python
loop runs over time for the whole batch.

It is the plain path the compiled kernel is checked and measured against: it
needs nothing beyond numpy, each function can be read beside the kernel
function it mirrors (named in its docstring), and its cost per vehicle-step
-- that of the single-vehicle reference at N = 1, a few microseconds at N in
the thousands -- says what compilation buys at each batch size.
``tests/test_batch_numpy.py`` holds it to the single-vehicle reference
(:func:`ppc_mav.sim.closed_loop.simulate` with ``engine="numpy"``) and to
:func:`ppc_mav.sim.compiled.run`.

:func:`run` takes the arrays of :func:`ppc_mav.sim.compiled.pack` and returns
the time series of :func:`ppc_mav.sim.compiled.run`, key for key and shape
for shape, with ``recorded`` and ``t`` (not the kernel's metric
accumulators). A vehicle whose command or state becomes non-finite stops
there, as in the kernel: it is no longer advanced, ``recorded[i]`` counts the
samples it recorded, its later samples stay NaN, and the others go on
unaffected -- no operation mixes vehicles, so a vehicle's rows do not depend
on the batch it flies in.
"""

from __future__ import annotations

import numpy as np

from sitl.dynamics.paper_attitude import acceleration_axis, known_drift_axis
from sitl.integrators import rk4_substeps

from ..control import attitude_law as law
from ..control.observer import signed_power
from ..kernels.layout import SCALAR, SCALARS
from ..trajectories import harmonic
from . import compiled
from .compiled import NotCompilable

__all__ = ["NotCompilable", "pack_arrays", "run"]

#: x2 index pairs of the products in f2 (eq. 74) and of the gyroscopic term.
_B0 = np.array([1, 2, 0])
_B1 = np.array([2, 0, 1])
_GYRO = np.array([1, 0, 2])


def pack_arrays(scenarios) -> dict:
    """The per-vehicle arrays of :func:`ppc_mav.sim.compiled.pack` for ``scenarios``.

    Packing lives in :mod:`ppc_mav.sim.compiled`, which needs numba; without
    it, or for a scenario outside the covered case, this raises
    :class:`NotCompilable` with the reason.
    """
    if not compiled.available():
        raise NotCompilable("packing the arrays needs numba (pip install 'ppc-mav[fast]')")
    return compiled.pack(scenarios).arrays


def _sines(off, amp, om, ph, t):
    """c + sum_h a_h sin(w_h t + p_h), shape (N, 3), summed in the kernel's order."""
    s = amp * np.sin(om * t + ph)
    acc = off.copy()
    for h in range(s.shape[2]):
        acc += s[:, :, h]
    return acc


def _reference(p, t):
    """lanes._reference: y_d and its first two derivatives, each (N, 3)."""
    arg = p["r_w"] * t + p["r_p"]
    sn, cs = np.sin(arg), np.cos(arg)
    y0, y1, y2 = harmonic(p["r_a"], p["r_w"], sn, cs)
    yd, yd1, yd2 = p["r_off"].copy(), np.zeros_like(p["r_off"]), np.zeros_like(p["r_off"])
    for h in range(arg.shape[2]):
        yd += y0[:, :, h]
        yd1 += y1[:, :, h]
        yd2 += y2[:, :, h]
    return yd, yd1, yd2


def _accel(x, u, d, p):
    """x2' of eq. (72): ``paper_attitude.acceleration_axis`` on every vehicle and axis."""
    x2 = x[:, 3:]
    return acceleration_axis(p["p_gain"], u, x2[:, _B0], x2[:, _B1], p["p_drift"], x2[:, _GYRO], p["p_gyro"], d)


def _rate(t, x, held):
    """X' of eq. (72) for every vehicle, (N, 6): the right-hand side that
    ``sitl.integrators.rk4_substeps`` integrates (``held`` = (u, p))."""
    u, p = held
    d = _sines(p["d_off"], p["d_a"], p["d_w"], p["d_p"], t)
    return np.concatenate([x[:, 3:], _accel(x, u, d, p)], axis=1)


def _constants(a: dict) -> dict:
    """Per-vehicle parameters, with the scalars split into named columns."""
    p = {k: np.asarray(v, dtype=float) for k, v in a.items()}
    sc = p.pop("scalars")
    col = {name: sc[:, getattr(SCALAR, name)] for name in SCALARS}
    p["alpha"], p["theta"], cw = col["alpha"][:, None], col["tanh_width"][:, None], col["centre_width"]
    p["rbf_scale"] = (-1.0 / (cw * cw))[:, None, None]  # -1/b^2 of attitude_law.gaussian
    p["proj"] = col["projection"] > 0.5
    p["thr2"] = col["projection_threshold"] * col["projection_threshold"]
    p["sat"] = col["saturated"] > 0.5
    p["ub"] = col["bound"][:, None]
    p["gie"] = col["gamma_in_error"] > 0.5
    p["max_dt"] = col["max_dt"]
    p["cen0"] = p["centres"][:, None, :, 0]
    p["cen1"] = p["centres"][:, None, :, 1]
    return p


def _ppc(p, st, t, x, yd, yd1, yd2):
    """The law of ``control.attitude_law`` on arrays of every vehicle's axes, as
    ``kernels.controller.ppc_step`` evaluates it per axis: new controller state
    and outputs. Where a vehicle's flag picks a branch (saturation, the
    compensator in the error, the projection), both are evaluated and
    ``np.where`` picks.

    ``st``: (xhat, xhat_rate, W, W_rate, gam, gam_rate) and the time of the
    last step ``t_prev``, common to the batch (every vehicle still flying
    steps at the same times). Returns ``(state, v, u, z1, z2, dh, ok)``;
    ``ok[i]`` is False where the command or the state is not finite.
    """
    xhat, xhat_rate, W, W_rate, gam, gam_rate, t_prev = st
    dtc = law.elapsed(t, t_prev, p["max_dt"], np.minimum, max)
    xhat = law.propagate(xhat, xhat_rate, dtc[:, None])
    gam = law.propagate(gam, gam_rate, dtc[:, None])
    W = law.propagate(W, W_rate, dtc[:, None, None])
    x1, x2 = x[:, :3], x[:, 3:]
    # observer estimate, control.observer.estimate (eq. 14 read as 15)
    s = x2 - xhat
    d0 = x2[:, :, None] - p["cen0"]
    d1 = xhat_rate[:, :, None] - p["cen1"]
    S = law.gaussian(d0 * d0 + d1 * d1, p["rbf_scale"], np.exp)  # eq. (11) on the squared distance, as observer.rbf
    nn = np.einsum("nak,nak->na", W, S)
    dh = law.disturbance_estimate(nn, s, p["nu"], p["theta"], p["k0"], p["alpha"], np.tanh, signed_power)
    # funnel (eq. 25) and step 1, PPCController._chain_two
    lo, hi, lo_d, hi_d, lo_dd, hi_dd = law.bounds(
        t, p["rho0"], p["rho_inf"], p["decay"], p["c_lower"], p["c_upper"], np.exp
    )
    width = hi - lo
    e = x1 - yd
    z1 = law.transform(e, lo, hi)
    k1 = p["k1"]
    alpha1 = law.virtual_control_first(0.0, 0.0, yd1, z1, law.iota(e, lo, hi, lo_d, hi_d), width, k1)
    _, alpha1_rate = law.first_step_rates(
        x2, 0.0, yd1, yd2, z1, width, hi_d - lo_d, hi_dd - lo_dd, lo_d + hi_d, lo_dd + hi_dd, k1
    )
    qc = law.first_step_coupling(z1, width)
    # last step (46)-(48), or (60)-(64) with saturation
    sat, gie = p["sat"], p["gie"]
    z2 = law.last_error(x2, alpha1, gam, False)
    if gie.any():
        z2 = np.where(gie[:, None], law.last_error(x2, alpha1, gam, True), z2)
    fn = known_drift_axis(x2[:, _B0], x2[:, _B1], p["m_drift"])
    m_gain = p["m_gain"]
    w = law.last_step(qc, p["k2"], z2, fn, dh, alpha1_rate, gam, False)
    if sat.any():
        w = np.where(sat[:, None], law.last_step(qc, p["k2"], z2, fn, dh, alpha1_rate, gam, True), w)
    v = law.final_command(z2, w, m_gain, None, False)
    if p["proj"].any():
        zz, zw, zb = law.projection_terms(z2, w, m_gain)
        ratio = (zw[:, 0] + zw[:, 1] + zw[:, 2]) / (zb[:, 0] + zb[:, 1] + zb[:, 2])
        use_proj = p["proj"] & (zz[:, 0] + zz[:, 1] + zz[:, 2] > p["thr2"])
        v = np.where(use_proj[:, None], law.final_command(z2, w, m_gain, ratio[:, None], True), v)
    ub = p["ub"]
    u = np.where(sat[:, None], law.clip(v, ub, np.minimum, np.maximum), v) if sat.any() else v
    ok = np.isfinite(u).all(axis=1) & np.isfinite(x).all(axis=1)
    # rates for the next propagation: observer (14), adaptive law (16), eq. (61)
    xhat_rate = law.observer_rate(m_gain * u, fn, dh)
    W_rate = law.weight_rate(p["learn"][:, :, None], S, s[:, :, None], p["kappa"][:, :, None], W)
    if sat.any():
        gam_rate = np.where(sat[:, None], law.compensator_rate(gam, m_gain, ub, v, np.tanh), gam_rate)
    state = (xhat, xhat_rate, W, W_rate, gam, gam_rate, t)
    return state, v, u, z1, z2, dh, ok


def run(arrays: dict, n_vehicles: int, *, steps: int, dt: float, substeps: int, record_every: int) -> dict:
    """Fly the packed vehicles; the same dict as :func:`ppc_mav.sim.compiled.run`.

    ``arrays``: :func:`pack_arrays` of N scenarios (leading axis N).
    ``steps`` control periods of ``dt`` s, each with ``substeps`` RK4
    sub-steps under a zero-order hold, a sample every ``record_every`` steps.

    Returns ``y, yd, v, u, delta_hat, w_norm, delta_true`` of shape
    ``(N, R, 3)`` and ``z`` of ``(N, R, 2, 3)`` with ``R = steps //
    record_every + 1`` (``delta_hat``, ``w_norm``, ``delta_true`` are the
    observed subsystem 2's), NaN after a vehicle's divergence; ``recorded``
    ``(N,)`` int64, the samples each vehicle recorded; ``t`` ``(R,)`` s.
    """
    if isinstance(steps, bool) or int(steps) != steps or steps < 0:
        raise ValueError(f"steps: must be an integer >= 0, got {steps!r}")
    for name, value in (("substeps", substeps), ("record_every", record_every)):
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")
    if not (dt > 0.0 and np.isfinite(dt)):
        raise ValueError(f"dt: must be finite and > 0, got {dt!r}")
    steps, substeps, every = int(steps), int(substeps), int(record_every)
    n = int(n_vehicles)
    wrong = sorted(k for k, v in arrays.items() if np.shape(v)[:1] != (n,))
    if wrong:
        raise ValueError(f"arrays {', '.join(wrong)}: leading axis must be n_vehicles = {n}")
    nrec = steps // every + 1
    out = compiled.empty_record(n, nrec)
    if n:
        with np.errstate(all="ignore"):  # a diverging vehicle overflows before it is dropped
            _fly(_constants(arrays), out, steps, float(dt), substeps, every)
    out["t"] = np.arange(nrec) * (every * dt)
    return out


def _fly(p, out, steps, dt, substeps, every):
    """The time loop of lanes._fly_block, for the whole batch."""
    x = p["x0"].copy()
    n, k_centres = x.shape[0], p["centres"].shape[1]
    zeros = np.zeros((n, 3))
    st = (
        x[:, 3:].copy(),
        zeros.copy(),
        np.zeros((n, 3, k_centres)),
        np.zeros((n, 3, k_centres)),
        zeros.copy(),
        zeros.copy(),
        0.0,
    )
    rows = np.arange(n)  # original index of each vehicle still flying
    j = 0
    for k in range(steps + 1):
        t = k * dt
        yd, yd1, yd2 = _reference(p, t)
        st, v, u, z1, z2, dh, ok = _ppc(p, st, t, x, yd, yd1, yd2)
        if not ok.all():
            out["recorded"][rows[~ok]] = j
            rows = rows[ok]
            if rows.size == 0:
                return
            p = {key: (val[ok] if isinstance(val, np.ndarray) and val.ndim else val) for key, val in p.items()}
            st = tuple(s[ok] if isinstance(s, np.ndarray) else s for s in st)
            x, yd, v, u, z1, z2, dh = (a[ok] for a in (x, yd, v, u, z1, z2, dh))
        if k % every == 0:
            accel = _accel(x, u, _sines(p["d_off"], p["d_a"], p["d_w"], p["d_p"], t), p)
            x2 = x[:, 3:]
            out["y"][rows, j] = x[:, :3]
            out["yd"][rows, j] = yd
            out["v"][rows, j] = v
            out["u"][rows, j] = u
            out["z"][rows, j, 0] = z1
            out["z"][rows, j, 1] = z2
            out["delta_hat"][rows, j] = dh
            out["w_norm"][rows, j] = np.sqrt(np.einsum("nak,nak->na", st[2], st[2]))
            out["delta_true"][rows, j] = accel - (
                p["m_gain"] * u + known_drift_axis(x2[:, _B0], x2[:, _B1], p["m_drift"])
            )
            j += 1
        if k == steps:
            break
        x = rk4_substeps(_rate, t, x, (u, p), dt, substeps)
    out["recorded"][rows] = j
