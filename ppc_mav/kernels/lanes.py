"""The batch kernel: blocks of vehicles stepped together, one SIMD lane each.

:mod:`ppc_mav.sim.compiled` packs N scenarios into arrays; this module flies
them. Vehicles are taken up to ``LANES`` at a time (a block width of
:data:`WIDTHS`, fixed when the kernel is compiled); a block keeps every quantity as
an array whose last axis is the lane, and each operation of the closed loop
-- the observer's Gaussians, the law, the RK4 stages -- is a loop over the
lanes that LLVM turns into vector instructions (hence :mod:`lanemath` for
exp, log, pow and tanh, and ``error_model="numpy"`` so a division carries no
Python zero check). Blocks run on every core, on threads of their own (:func:`fly`).

The computation is the law of :mod:`ppc_mav.control.attitude_law` (compiled
by :mod:`.law`), called as :func:`ppc_mav.kernels.controller.ppc_step` calls
it, with the lanes' elementary functions and three changes of evaluation order,
none of substance: the observer's Gaussians
on the centre grid are products of one exponential per grid axis
(:func:`.law.rbf_factor`, as in the single-vehicle step); sines of time that every vehicle
shares -- the reference's and the disturbance's, when their frequencies and
phases agree -- are tabulated once per run instead of once per vehicle; and
the observer's weights are propagated to the next step's time at the end of
the pass that computes their rates, not at the start of the next step (the
same operations on the same values, bit for bit: the rates then need no array
of their own, and 4096 vehicles flew about a tenth faster: 0.96-1.22x,
in six runs side by side on one core each).
``tests/test_compiled.py`` holds the result to the numpy reference, and a
vehicle's trajectory does not depend on the batch it flies in.

The parts of a step (:func:`_reference`, :func:`_disturbance`, :func:`_ppc`,
:func:`_rk4`, :func:`_plant_rate`, :func:`_metrics`) are inlined into the
block's loop (``inline="always"``), not called. Called, each was passed every
array as a dozen fields, and the compiler, seeing one part at a time, could
not know that the block's scratch arrays never overlap (the likely reasons;
what was measured is the cost). Called, one vehicle's step took about twice
as long (1.32-1.40 against 0.68-0.75 us on a 2-core AMD EPYC, alternated) and
4096 vehicles about a tenth longer; a one-vehicle flight's first, cold call
(the compile included) took 9.5 s instead of 13.6. The results are bit for
bit the same.

Besides optional time series, the kernel accumulates each vehicle's metrics
as it flies (the funnel margin, violations, windowed RMS error, effort,
saturation), so a sweep of thousands of runs records nothing per step.
"""

from __future__ import annotations

import math

import numpy as np

from . import inline as _inline
from . import lane_kernel as _kernel
from . import law
from .lanemath import vexp, vtanh
from .layout import AXIS, MA, MS, SCALAR

LANES = 128  #: vehicles per block at most (below)
#: The block widths the kernel is compiled for. The width is a constant of each
#: compilation (:func:`lane_tag`), so every loop over the lanes has a trip count
#: LLVM knows: the loops vectorise without run-time checks and remainders, and
#: a one-lane block has no loops at all. Against the width read at run time,
#: one vehicle's step lost most of its cost, the set-up of its ~150 loops.
#: Wider blocks spread each loop's fixed cost over more vehicles, narrower ones
#: keep more of a block's state near the core. On one core of a 2-core AMD
#: EPYC, 4096 vehicles in blocks of 128 flew 1.00-1.12 times as fast as in
#: blocks of 256 (four runs, side by side), 1.00-1.17 times as in blocks of 64,
#: and blocks of 96, 192 and 512 were no faster; 256 had been the best while the
#: weights' rates had an array of their own (1.3 times 64; 16 was 2.5 times slower).
WIDTHS = (1, 16, 32, 64, LANES)


def block_width(n: int, threads: int) -> int:
    """Vehicles per block for a batch of ``n`` on ``threads`` cores: the
    widest of :data:`WIDTHS` that still gives every core a block, one lane
    when even 16 would not. A vehicle's results do not depend on it."""
    share = -(-n // max(1, threads))
    return max(w for w in WIDTHS if w <= max(1, share))


def lane_tag(width: int, side: int) -> tuple:
    """The argument that carries a block's width, and the side of its vehicles'
    observer grid, into the kernel as its type: tuples of ``width`` and of
    ``side`` zeros, whose lengths numba knows at compile time (one compilation
    per width of :data:`WIDTHS` and grid side flown; :func:`_width` and
    :func:`_side` read them).

    The side is a constant so the weight pass can step a lane through one row
    of the grid inside the loop over lanes: with the row's length known, the
    compiler unrolls it and the loop keeps the lane's running sum and
    parameters in registers instead of loading them again for every weight
    (4096 vehicles 3.00-3.24e7 against 2.67-3.05e7 vehicle-steps/s, one
    vehicle 0.56-0.67 against 0.71-0.74 us a step, alternated; bit for bit the
    same). Every configuration shipped has a side of 5: another side compiles
    once more."""
    if width not in WIDTHS:
        raise ValueError(f"block width {width} is not one the kernel is compiled for ({WIDTHS})")
    if side < 1:
        raise ValueError(f"an observer grid needs at least one centre a side, got {side}")
    return (0,) * width, (0,) * side


@_inline
def _width(tag):
    """The block width :func:`lane_tag` carries: a constant of each compilation."""
    return len(tag[0])


@_inline
def _side(tag):
    """The observer grid's side :func:`lane_tag` carries: a constant of each compilation."""
    return len(tag[1])


@_kernel
def sine_tables(r_w, r_p, d_w, d_p, steps, dt, substeps, rsn, rcs, dsn):
    """Sines shared by a group of vehicles: ``rsn/rcs[g, k, axis, h]`` of the
    reference at ``t_k``; ``dsn[g, k, sub, stage, axis, h]`` of the
    disturbance at the RK4 stage times of each sub-step. The time arguments
    are formed exactly as the per-vehicle code forms them."""
    hstep = dt / substeps
    for g in range(rsn.shape[0]):
        for k in range(steps + 1):
            t = k * dt
            for a in range(3):
                for h in range(r_w.shape[2]):
                    arg = r_w[g, a, h] * t + r_p[g, a, h]
                    rsn[g, k, a, h] = math.sin(arg)
                    rcs[g, k, a, h] = math.cos(arg)
    for g in range(dsn.shape[0]):
        for k in range(steps + 1):
            t = k * dt
            for sub in range(substeps):
                ts = t + sub * hstep
                for stage in range(3):
                    tt = ts if stage == 0 else (ts + 0.5 * hstep if stage == 1 else ts + hstep)
                    for a in range(3):
                        for h in range(d_w.shape[2]):
                            dsn[g, k, sub, stage, a, h] = math.sin(d_w[g, a, h] * tt + d_p[g, a, h])


@_inline
def _disturbance(k, sub, stage, t, d_off, harmonics, g, dsn, out, tag):
    """The disturbance of every lane at a stage time, into ``out[axis, lane]``:
    from the shared sine table when the block shares one (``g >= 0``), else
    each lane's own sines. ``harmonics``: amplitude, frequency, phase, each ``[axis, h, lane]``."""
    da, dw, dp = harmonics
    nb = _width(tag)
    for a in range(3):
        for b in range(nb):
            out[a, b] = d_off[a, b]
        for h in range(da.shape[1]):
            if g >= 0:
                sn = dsn[g, k, sub, stage, a, h]
                for b in range(nb):
                    out[a, b] += da[a, h, b] * sn
            else:
                for b in range(nb):
                    out[a, b] += da[a, h, b] * math.sin(dw[a, h, b] * t + dp[a, h, b])


@_inline
def _reference(k, t, r_off, harmonics, g, tables, ref, tag):
    """y_d and its first two derivatives for every lane (``trajectories.SumOfSines.derivatives``),
    from the shared sine table when the block shares one (``g >= 0``).
    ``harmonics``: amplitude, frequency, phase ``[axis, h, lane]``; ``tables``:
    the sine and cosine tables; ``ref`` receives ``(yd, yd', yd'')``."""
    ra, rw, rp = harmonics
    rsn, rcs = tables
    yd, yd1, yd2 = ref
    nb = _width(tag)
    for a in range(3):
        for b in range(nb):
            yd[a, b] = r_off[a, b]
            yd1[a, b] = 0.0
            yd2[a, b] = 0.0
        for h in range(ra.shape[1]):
            if g >= 0:
                sn, cs = rsn[g, k, a, h], rcs[g, k, a, h]
                for b in range(nb):
                    d0, d1, d2 = law.harmonic(ra[a, h, b], rw[a, h, b], sn, cs)
                    yd[a, b] += d0
                    yd1[a, b] += d1
                    yd2[a, b] += d2
            else:
                for b in range(nb):
                    arg = rw[a, h, b] * t + rp[a, h, b]
                    d0, d1, d2 = law.harmonic(ra[a, h, b], rw[a, h, b], math.sin(arg), math.cos(arg))
                    yd[a, b] += d0
                    yd1[a, b] += d1
                    yd2[a, b] += d2


@_kernel
def _lanes_of(src, idx):
    """``src[idx[b], axis, h]`` as ``out[axis, h, b]``."""
    out = np.empty((src.shape[1], src.shape[2], idx.size))
    for b in range(idx.size):
        for a in range(src.shape[1]):
            for h in range(src.shape[2]):
                out[a, h, b] = src[idx[b], a, h]
    return out


@_kernel
def _shared_group(groups, idx, table_rows):
    """The table row every lane of the block uses, or -1 (no table, or mixed)."""
    if table_rows == 0:
        return -1
    g = groups[idx[0]]
    for b in range(idx.size):
        if groups[idx[b]] != g:
            return -1
    return g


@_inline
def _plant_rate(x, u, plant, d, out, tag):
    """sitl.dynamics.paper_attitude.derivative, eq. (72), for every lane (its
    ``acceleration_axis``); ``plant``: the (gain, drift, gyro) rows ``[axis, lane]``."""
    pg, pd, py = plant
    for b in range(_width(tag)):
        r0, r1, r2 = x[3, b], x[4, b], x[5, b]
        out[0, b], out[1, b], out[2, b] = r0, r1, r2
        out[3, b] = law.acceleration_axis(pg[0, b], u[0, b], r1, r2, pd[0, b], r1, py[0, b], d[0, b])
        out[4, b] = law.acceleration_axis(pg[1, b], u[1, b], r2, r0, pd[1, b], r0, py[1, b], d[1, b])
        out[5, b] = law.acceleration_axis(pg[2, b], u[2, b], r0, r1, pd[2, b], r2, py[2, b], d[2, b])


@_inline
def _rk4(x, u, h, plant, dist, slopes, tag):
    """sitl.integrators.rk4_step with the input held, every lane; ``d0, d1,
    d2`` (``dist``) the disturbance at the start, middle and end of the
    step; ``slopes``: the scratch ``(k1, k2, k3, k4, stage state)``."""
    d0, d1, d2 = dist
    k1, k2, k3, k4, tmp = slopes
    nb = _width(tag)
    _plant_rate(x, u, plant, d0, k1, tag)
    for i in range(6):
        for b in range(nb):
            tmp[i, b] = law.rk4_stage(x[i, b], h, k1[i, b], 0.5)
    _plant_rate(tmp, u, plant, d1, k2, tag)
    for i in range(6):
        for b in range(nb):
            tmp[i, b] = law.rk4_stage(x[i, b], h, k2[i, b], 0.5)
    _plant_rate(tmp, u, plant, d1, k3, tag)
    for i in range(6):
        for b in range(nb):
            tmp[i, b] = law.rk4_stage(x[i, b], h, k3[i, b], 1.0)
    _plant_rate(tmp, u, plant, d2, k4, tag)
    for i in range(6):
        for b in range(nb):
            x[i, b] = law.rk4_combine(x[i, b], h, k1[i, b], k2[i, b], k3[i, b], k4[i, b])


@_inline
def _ppc(t, t_next, P, sc, grid, x, ref, obs, out, scratch, tag):
    """One PPC update for every lane: the law of :mod:`ppc_mav.control.attitude_law`
    through :mod:`.law`, as :func:`.controller.ppc_step` calls it, with the lanes'
    elementary functions and three choices of evaluation order (module docstring).

    ``P[row, axis, lane]`` holds the per-axis parameters (``AXIS`` rows);
    ``sc[row, lane]`` the ``SCALAR`` columns. A batch's funnel starts at
    ``t = 0``, so the time since it started is ``t``. A lane whose result is
    not finite is the caller's to retire: nothing here stops on it.

    ``grid`` the centre grid's two axes and each lane's Gaussian scale
    ``-1/b^2`` ``(c0, c1, scale)``; ``ref`` ``(yd, yd', yd'')``;
    ``obs`` the controller state ``(xhat, xhat_rate, W, gamma, gamma_rate,
    t_prev)`` (advanced to ``t``; the weights ``W`` come in already propagated
    to ``t`` and leave propagated to ``t_next``, the next step's time);
    ``out`` receives ``(delta_hat, v, u, z1, z2, w, lower, upper)``;
    ``scratch`` ``(g0, g1, s, acc3, ratio, ahead)``."""
    c0, c1, scale = grid
    yd, yd1, yd2 = ref
    xhat, xhr, W, gam, gamr, tprev = obs
    dh, v, u, z1, z2, w, lo, hi = out
    g0, g1, s, acc3, ratio, ahead = scratch
    nb = _width(tag)
    L = _side(tag)  # c0.shape[0], as a constant
    # propagate the observer and gamma to t (PPCController.step); the
    # weights were propagated to t by the step before, at the end of its pass
    for b in range(nb):
        # the next step's elapsed time, as it will compute it (its t_prev is this t)
        ahead[b] = law.elapsed(t_next, t, sc[SCALAR.max_dt, b], law.minimum, law.maximum)
        tprev[b] = law.elapsed(t, tprev[b], sc[SCALAR.max_dt, b], law.minimum, law.maximum)  # set to t at the end
    for a in range(3):
        for b in range(nb):
            xhat[a, b] = law.propagate(xhat[a, b], xhr[a, b], tprev[b])
            gam[a, b] = law.propagate(gam[a, b], gamr[a, b], tprev[b])
            s[a, b] = x[3 + a, b] - xhat[a, b]
    # observer estimate (eq. 14 read as 15), Gaussians separable on the grid (law.rbf_factor);
    # one pass over the weights: estimate, rate (eq. 16), propagate to the next step's time.
    # PPCController.step propagates at the start of the next step instead: the same
    # operations on the same values, but the rates need no array of their own (the
    # pass read and wrote two arrays of 75 a lane; it now reads and writes one)
    for a in range(3):
        for p in range(L):
            for b in range(nb):
                g0[p, b] = law.rbf_factor(x[3 + a, b], c0[p, b], scale[b], vexp)
                g1[p, b] = law.rbf_factor(xhr[a, b], c1[p, b], scale[b], vexp)
        for b in range(nb):
            acc3[b] = 0.0
        for p in range(L):  # a row of the grid a lane at a time: the sum runs over q = p L + r in order
            for b in range(nb):
                acc = acc3[b]
                g0p, dtn, sa = g0[p, b], ahead[b], s[a, b]
                learn, kappa = P[AXIS.learn, a, b], P[AXIS.kappa, a, b]
                for r in range(L):
                    q = p * L + r
                    wq = W[a, q, b]
                    sq = g0p * g1[r, b]
                    acc += wq * sq
                    W[a, q, b] = law.propagate(wq, law.weight_rate(learn, sq, sa, kappa, wq), dtn)
                acc3[b] = acc
        for b in range(nb):
            dh[a, b] = law.disturbance_estimate(
                acc3[b],
                s[a, b],
                P[AXIS.nu, a, b],
                sc[SCALAR.tanh_width, b],
                P[AXIS.k0, a, b],
                sc[SCALAR.alpha, b],
                vtanh,
                law.vsig,
            )
    # the law: funnel, step 1 in closed form, the last step
    for a in range(3):
        b0, b1 = (1, 2) if a == 0 else ((2, 0) if a == 1 else (0, 1))
        for b in range(nb):
            lo_, hi_, lo_d, hi_d, lo_dd, hi_dd = law.bounds(
                t,
                P[AXIS.rho0, a, b],
                P[AXIS.rho_inf, a, b],
                P[AXIS.decay, a, b],
                P[AXIS.c_lower, a, b],
                P[AXIS.c_upper, a, b],
                vexp,
            )
            lo[a, b], hi[a, b] = lo_, hi_
            width = hi_ - lo_
            e = x[a, b] - yd[a, b]
            zq = law.transform(e, lo_, hi_)
            z1[a, b] = zq
            kk = P[AXIS.k1, a, b]
            alpha1 = law.virtual_control_first(0.0, 0.0, yd1[a, b], zq, law.iota(e, lo_, hi_, lo_d, hi_d), width, kk)
            _, alpha1_rate = law.first_step_rates(
                x[3 + a, b],
                0.0,
                yd1[a, b],
                yd2[a, b],
                zq,
                width,
                hi_d - lo_d,
                hi_dd - lo_dd,
                lo_d + hi_d,
                lo_dd + hi_dd,
                kk,
            )
            zn = law.last_error(x[3 + a, b], alpha1, gam[a, b], sc[SCALAR.gamma_in_error, b] > 0.5)
            z2[a, b] = zn
            fn = law.known_drift_axis(x[3 + b0, b], x[3 + b1, b], P[AXIS.m_drift, a, b])
            w[a, b] = law.last_step(
                law.first_step_coupling(zq, width),
                P[AXIS.k2, a, b],
                zn,
                fn,
                dh[a, b],
                alpha1_rate,
                gam[a, b],
                sc[SCALAR.saturated, b] > 0.5,
            )
    for b in range(nb):
        zz0, zw0, zb0 = law.projection_terms(z2[0, b], w[0, b], P[AXIS.m_gain, 0, b])
        zz1, zw1, zb1 = law.projection_terms(z2[1, b], w[1, b], P[AXIS.m_gain, 1, b])
        zz2, zw2, zb2 = law.projection_terms(z2[2, b], w[2, b], P[AXIS.m_gain, 2, b])
        projecting = law.projects(zz0 + zz1 + zz2, sc[SCALAR.projection_threshold, b], sc[SCALAR.projection, b] > 0.5)
        acc3[b] = 1.0 if projecting else 0.0
        ratio[b] = (zw0 + zw1 + zw2) / (zb0 + zb1 + zb2)
    for a in range(3):
        for b in range(nb):
            va = law.final_command(z2[a, b], w[a, b], P[AXIS.m_gain, a, b], ratio[b], acc3[b] > 0.5)
            v[a, b] = va
            ub = sc[SCALAR.bound, b]
            u[a, b] = law.saturate(va, ub) if sc[SCALAR.saturated, b] > 0.5 else va
    # rates for the next propagation (observer 14, adaptive law 16, eq. 61)
    saturating = 0  # lanes with saturation: a count, so the loop vectorises (an ``or`` would branch per lane)
    for b in range(nb):
        saturating += 1 if sc[SCALAR.saturated, b] > 0.5 else 0
    for a in range(3):
        b0, b1 = (1, 2) if a == 0 else ((2, 0) if a == 1 else (0, 1))
        for b in range(nb):
            fn = law.known_drift_axis(x[3 + b0, b], x[3 + b1, b], P[AXIS.m_drift, a, b])
            xhr[a, b] = law.observer_rate(P[AXIS.m_gain, a, b] * u[a, b], fn, dh[a, b])
        if saturating:  # a block without saturation keeps gamma at zero and skips its tanh
            for b in range(nb):
                gr = law.compensator_rate(gam[a, b], P[AXIS.m_gain, a, b], sc[SCALAR.bound, b], v[a, b], vtanh)
                gamr[a, b] = gr if sc[SCALAR.saturated, b] > 0.5 else gamr[a, b]
    for b in range(nb):
        tprev[b] = t


@_kernel
def _fly_block(blk, tag, vehicles, reference, disturbance, clock, record, metrics):
    """Fly block ``blk`` of :func:`fly`'s vehicles; arguments as there."""
    Pall, SCall, C0, C1, X0 = vehicles
    r_a, r_w, r_p, rgrp, rsn, rcs = reference
    d_a, d_w, d_p, dgrp, dsn = disturbance
    steps, dt, substeps, every, transient = clock
    oy, oyd, ov, ou, oz, odh, own, odt, orec = record
    mf, ma = metrics
    n = X0.shape[0]
    nb = _width(tag)  # the block's width, a constant of this compilation (lane_tag)
    i0 = blk * nb
    real = min(nb, n - i0)
    idx = np.empty(nb, dtype=np.int64)
    for b in range(nb):
        idx[b] = min(i0 + b, n - 1)  # a short last block repeats its last vehicle in the spare lanes
    L = _side(tag)  # C0.shape[1], as a constant
    K = L * L
    P = np.empty((Pall.shape[1], 3, nb))
    sc = np.empty((SCall.shape[1], nb))
    c0 = np.empty((L, nb))
    c1 = np.empty((L, nb))
    x = np.empty((6, nb))
    for b in range(nb):
        i = idx[b]
        for r in range(Pall.shape[1]):
            for a in range(3):
                P[r, a, b] = Pall[i, r, a]
        for r in range(SCall.shape[1]):
            sc[r, b] = SCall[i, r]
        for p in range(L):
            c0[p, b] = C0[i, p]
            c1[p, b] = C1[i, p]
        for r in range(6):
            x[r, b] = X0[i, r]
    ra, rw, rp = _lanes_of(r_a, idx), _lanes_of(r_w, idx), _lanes_of(r_p, idx)
    da, dw, dp = _lanes_of(d_a, idx), _lanes_of(d_w, idx), _lanes_of(d_p, idx)
    rg = _shared_group(rgrp, idx, rsn.shape[0])
    dg = _shared_group(dgrp, idx, dsn.shape[0])
    xhat = x[3:6].copy()
    xhr, gam, gamr = np.zeros((3, nb)), np.zeros((3, nb)), np.zeros((3, nb))
    W = np.zeros((3, K, nb))  # the weights, propagated to the next step's time (_ppc)
    g0, g1 = np.zeros((L, nb)), np.zeros((L, nb))
    tprev = np.zeros(nb)
    s, dh, v, u = np.zeros((3, nb)), np.zeros((3, nb)), np.zeros((3, nb)), np.zeros((3, nb))
    z1, z2, w = np.zeros((3, nb)), np.zeros((3, nb)), np.zeros((3, nb))
    lo, hi = np.zeros((3, nb)), np.zeros((3, nb))
    yd, yd1, yd2 = np.zeros((3, nb)), np.zeros((3, nb)), np.zeros((3, nb))
    acc3, ratio, ahead = np.zeros(nb), np.zeros(nb), np.zeros(nb)
    wn = np.zeros((3, nb))  # the weights' norms at a recorded step
    k1, k2, k3, k4, tmp = (
        np.zeros((6, nb)),
        np.zeros((6, nb)),
        np.zeros((6, nb)),
        np.zeros((6, nb)),
        np.zeros((6, nb)),
    )
    d0, d1, d2 = np.zeros((3, nb)), np.zeros((3, nb)), np.zeros((3, nb))
    scale = np.empty(nb)  # the Gaussians' -1/b^2 (law.rbf_factor), a constant of each lane's vehicle
    for b in range(nb):
        scale[b] = -1.0 / (sc[SCALAR.centre_width, b] * sc[SCALAR.centre_width, b])
    grid, ref = (c0, c1, scale), (yd, yd1, yd2)
    obs = (xhat, xhr, W, gam, gamr, tprev)
    law_out = (dh, v, u, z1, z2, w, lo, hi)
    law_scratch = (g0, g1, s, acc3, ratio, ahead)
    live = np.zeros(nb)  # 1.0 while the lane's vehicle flies; spare lanes of a short block never count
    live[:real] = 1.0
    check = np.zeros(nb)
    mS = np.empty((mf.shape[1], nb))
    mA = np.empty((ma.shape[2], 3, nb))
    for b in range(nb):
        i = idx[b]
        for c in range(mf.shape[1]):
            mS[c, b] = mf[i, c]
        for a in range(3):
            for c in range(ma.shape[2]):
                mA[c, a, b] = ma[i, a, c]
    plant = (P[AXIS.p_gain], P[AXIS.p_drift], P[AXIS.p_gyro])
    r_off, d_off = P[AXIS.r_off], P[AXIS.d_off]
    dharm, dist, slopes = (da, dw, dp), (d0, d1, d2), (k1, k2, k3, k4, tmp)
    record = oy.shape[1] > 0
    every_dt = every * dt
    hstep = dt / substeps
    j = 0
    for k in range(steps + 1):
        t = k * dt
        _reference(k, t, r_off, (ra, rw, rp), rg, (rsn, rcs), ref, tag)
        if record and k % every == 0:  # |W| at t: before the pass moves the weights on to the next step's time
            for a in range(3):
                for b in range(nb):
                    acc = 0.0
                    for q in range(K):
                        acc += W[a, q, b] * W[a, q, b]
                    wn[a, b] = math.sqrt(acc)
        _ppc(t, (k + 1) * dt, P, sc, grid, x, ref, obs, law_out, law_scratch, tag)
        # retire a lane whose command or state is not finite (x - x is NaN
        # exactly for NaN and infinity, so one vector loop finds them); the
        # commanded v too: under saturation it can be infinite while u is not
        bad = 0  # lanes not finite, counted in the same vector loop: the per-lane look below only then
        for b in range(nb):
            c = 0.0
            for a in range(3):
                c += (u[a, b] - u[a, b]) + (v[a, b] - v[a, b]) + (x[a, b] - x[a, b]) + (x[3 + a, b] - x[3 + a, b])
            check[b] = c
            bad += 1 if c != 0.0 else 0
        for b in range(real if bad else 0):
            if live[b] > 0.0 and check[b] != 0.0:
                live[b] = 0.0
                orec[i0 + b] = j
                mS[MS.diverged, b] = t
        if k % every == 0:
            t_rec = j * every_dt
            _metrics(t_rec, t_rec >= transient, live, x, yd, z1, u, v, sc, mS, mA, tag)
            if record:
                _disturbance(k, 0, 0, t, d_off, dharm, dg, dsn, d0, tag)
                _plant_rate(x, u, plant, d0, k1, tag)
            for b in range(real):
                if live[b] == 0.0:
                    continue
                i = i0 + b
                if record:
                    for a in range(3):
                        oy[i, j, a] = x[a, b]
                        oyd[i, j, a] = yd[a, b]
                        ov[i, j, a] = v[a, b]
                        ou[i, j, a] = u[a, b]
                        oz[i, j, 0, a] = z1[a, b]
                        oz[i, j, 1, a] = z2[a, b]
                        odh[i, j, a] = dh[a, b]
                        own[i, j, a] = wn[a, b]
                        b0, b1 = (1, 2) if a == 0 else ((2, 0) if a == 1 else (0, 1))
                        odt[i, j, a] = k1[3 + a, b] - (
                            P[AXIS.m_gain, a, b] * u[a, b]
                            + law.known_drift_axis(x[3 + b0, b], x[3 + b1, b], P[AXIS.m_drift, a, b])
                        )
            j += 1
        if k == steps:
            break
        for sub in range(substeps):
            ts = t + sub * hstep
            _disturbance(k, sub, 0, ts, d_off, dharm, dg, dsn, d0, tag)
            _disturbance(k, sub, 1, ts + 0.5 * hstep, d_off, dharm, dg, dsn, d1, tag)
            _disturbance(k, sub, 2, ts + hstep, d_off, dharm, dg, dsn, d2, tag)
            _rk4(x, u, hstep, plant, dist, slopes, tag)
    for b in range(real):
        if live[b] > 0.0:
            orec[i0 + b] = j
        for c in range(mf.shape[1]):
            mf[i0 + b, c] = mS[c, b]
        for a in range(3):
            for c in range(ma.shape[2]):
                ma[i0 + b, a, c] = mA[c, a, b]


@_inline
def _metrics(t, in_window, live, x, yd, z1, u, v, sc, mS, mA, tag):
    """Fold one recorded sample into every live lane's metrics, as
    ``analysis.metrics.compute_metrics`` reads a time series; lanes with
    ``live`` 0 keep theirs. ``mS[column, lane]``, ``mA[column, axis, lane]``."""
    nb = _width(tag)
    for b in range(nb):
        lv = live[b] > 0.0
        viol = 0.0
        for a in range(3):
            viol = 1.0 if law.violates(z1[a, b]) else viol
            mA[MA.margin, a, b] = min(mA[MA.margin, a, b], law.funnel_margin(z1[a, b])) if lv else mA[MA.margin, a, b]
            mA[MA.max_u, a, b] = max(mA[MA.max_u, a, b], abs(u[a, b])) if lv else mA[MA.max_u, a, b]
            mA[MA.max_v, a, b] = max(mA[MA.max_v, a, b], abs(v[a, b])) if lv else mA[MA.max_v, a, b]
            sat = lv and sc[SCALAR.saturated, b] > 0.5 and law.at_bound(v[a, b], sc[SCALAR.bound, b])
            mA[MA.saturated, a, b] += 1.0 if sat else 0.0
        mS[MS.samples, b] += 1.0 if lv else 0.0
        mS[MS.violations, b] += viol if lv else 0.0
        first = mS[MS.first_violation, b]
        mS[MS.first_violation, b] = t if (lv and viol > 0.0 and first != first) else first  # noqa: PLR0124
    if not in_window:
        return
    for b in range(nb):
        lv = live[b] > 0.0
        n = mS[MS.window, b] + (1.0 if lv else 0.0)
        mS[MS.window_t0, b] = t if (lv and n == 1.0) else mS[MS.window_t0, b]
        mS[MS.window_t1, b] = t if lv else mS[MS.window_t1, b]
        for a in range(3):
            e = x[a, b] - yd[a, b]
            mA[MA.sum_e2, a, b] += e * e if lv else 0.0
            mA[MA.max_e, a, b] = max(mA[MA.max_e, a, b], abs(e)) if lv else mA[MA.max_e, a, b]
            mA[MA.tv, a, b] += law.variation(u[a, b], mA[MA.last_u, a, b]) if (lv and n > 1.0) else 0.0
            mA[MA.last_u, a, b] = u[a, b] if lv else mA[MA.last_u, a, b]
        mS[MS.window, b] = n


@_kernel
def fly(tag, span, vehicles, reference, disturbance, clock, record, metrics):
    """Fly blocks ``span[0]`` to ``span[1] - 1`` of the vehicles, ``_width(tag)``
    vehicles a block, each with an observer grid of ``_side(tag)`` centres a
    side (``tag``: :func:`lane_tag`). The GIL is released
    (``nogil``): :func:`ppc_mav.sim.compiled.run` flies the spans of a batch
    on as many threads as cores, so the blocks share no state and a block's
    results do not depend on the thread it flies on. (Threads of our own,
    not numba's parallel pass: that pass took 40 % of the cold compile and
    cannot carry a block width past 100 lanes into its parallel region.)

    ``vehicles``: ``(P, sc, c0, c1, x0)`` per vehicle -- the ``AXIS`` rows
    ``P[i, row, axis]``, the ``SCALAR`` columns, the centre grid's axes, the
    initial state. ``reference``: ``(amplitude, frequency, phase, group,
    sin table, cos table)``; ``disturbance``: ``(amplitude, frequency, phase,
    group, sin table)`` (``ppc_mav.sim.compiled.run`` builds the tables).
    ``clock``: ``(steps, dt, substeps, record_every, transient_s)``.
    ``record``: the time series ``(y, yd, v, u, z, delta_hat, w_norm,
    delta_true, recorded)`` (empty second axis: none); ``metrics``: the
    accumulators ``(scalar, per axis)``."""
    for blk in range(span[0], span[1]):
        _fly_block(blk, tag, vehicles, reference, disturbance, clock, record, metrics)
