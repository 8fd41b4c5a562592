"""Controller and physics in one process, no sockets: one loop, fixed steps.

Each control period ``dt = 1/control_rate_hz``: the controller sees the exact
state at ``t_k``, its command is held over ``[t_k, t_k + dt)`` while the
plant advances with ``physics_substeps`` RK4 sub-steps (zero-order hold).
The recorded time series has every signal the analysis and figures use; the
bounds in it come from the scenario's performance spec, not from the
controller, so a baseline controller is judged against the same funnel.

Two engines run the same loop: ``"numpy"``, the reference (any plant, order
and controller), and ``"compiled"`` (:mod:`ppc_mav.sim.compiled`, the paper's
quadrotor case, about 100 times faster). ``"auto"`` takes the compiled one
when it covers the scenario and numba is installed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sitl.integrators import zoh_step

from ..analysis.timeseries import Timeseries
from ..config.scenario import Scenario
from ..control import funnel
from . import compiled


@dataclass(frozen=True)
class RunResult:
    """What :func:`simulate` returns: the time series and the wall time it took."""

    timeseries: Timeseries
    wall_seconds: float
    steps: int
    diverged_at_s: float | None = None  #: time of the first non-finite command or state
    engine: str = "numpy"  #: which engine ran it


ENGINES = ("auto", "numpy", "compiled")


def simulate(
    scenario: Scenario, progress: Callable[[int, int], None] | None = None, engine: str = "numpy"
) -> RunResult:
    """Fly ``scenario`` offline; ``progress(done, total)`` is called now and then.

    ``engine``: ``"numpy"`` (reference), ``"compiled"`` (raises
    :class:`~ppc_mav.sim.compiled.NotCompilable` with the reason when it does
    not cover the scenario) or ``"auto"``.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine: must be one of {', '.join(ENGINES)}, got {engine!r}")
    if engine != "numpy":
        try:
            return simulate_compiled([scenario], progress=progress)[0]
        except compiled.NotCompilable:
            if engine == "compiled":
                raise
    return _simulate_numpy(scenario, progress)


def _simulate_numpy(scenario: Scenario, progress) -> RunResult:
    run = scenario.run
    model = scenario.make_model()
    plant = scenario.make_plant()
    ctrl = scenario.make_controller()
    n, m = model.order, model.width
    dt = 1.0 / run.control_rate_hz
    steps = run.steps
    rec = np.arange(0, steps + 1, run.record_every)
    nrec = rec.size
    out = {
        "t": np.empty(nrec),
        "y": np.empty((nrec, m)),
        "yd": np.empty((nrec, m)),
        "v": np.empty((nrec, m)),
        "u": np.empty((nrec, m)),
        "z": np.empty((nrec, n, m)),
        "delta_hat": np.empty((nrec, n, m)),
        "delta_true": np.empty((nrec, n, m)),
        "w_norm": np.empty((nrec, n, m)),
    }
    ref = scenario.reference
    x = np.array(scenario.initial_state, dtype=float)
    state = ctrl.init(0.0, x.reshape(n, m), ref.derivatives(0.0, n))
    every = run.record_every
    report = max(1, steps // 100)
    wall0 = time.perf_counter()
    j = 0
    diverged_at = None
    for k in range(steps + 1):
        t = k * dt
        xs = x.reshape(n, m)
        r = ref.derivatives(t, n)
        u, state, diag = ctrl.step(state, t, xs, r)
        # v as well as u: under saturation the command can be infinite while u is clipped
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(diag.v)) and np.all(np.isfinite(x))):
            diverged_at = t  # keep what was recorded before; the metrics say so
            break
        if k % every == 0:
            out["t"][j] = t
            out["y"][j] = xs[0]
            out["yd"][j] = r[0]
            out["v"][j] = diag.v
            out["u"][j] = u
            out["z"][j] = diag.z
            out["delta_hat"][j] = diag.delta_hat
            out["w_norm"][j] = diag.w_norm
            out["delta_true"][j] = plant.true_lumped(t, x, u, model)
            j += 1
        if k == steps:
            break
        x = zoh_step(plant.derivative, t, x, u, dt, run.physics_substeps)
        if progress is not None and k % report == 0:
            progress(k, steps)
    wall = time.perf_counter() - wall0
    if progress is not None:
        progress(steps, steps)
    for key in out:
        out[key] = out[key][:j]
    ts = _timeseries(scenario, out)
    return RunResult(timeseries=ts, wall_seconds=wall, steps=j - 1, diverged_at_s=diverged_at)


def simulate_compiled(scenarios, progress=None) -> list[RunResult]:
    """Fly a batch of paper-attitude scenarios in the compiled engine.

    They must share duration, control rate, sub-steps and recording; each
    vehicle may differ in every parameter and initial state.
    """
    packed = compiled.pack(scenarios)
    runs = {(s.run.steps, s.run.control_rate_hz, s.run.physics_substeps, s.run.record_every) for s in scenarios}
    if len(runs) != 1:
        raise compiled.NotCompilable("a batch must share steps, control rate, sub-steps and record_every")
    steps, rate, substeps, every = runs.pop()
    # Load (or compile) the machine code first, so the wall time is the run's.
    compiled.run(packed, steps=0, dt=1.0 / rate, substeps=substeps, record_every=every)
    wall0 = time.perf_counter()
    out = compiled.run(packed, steps=steps, dt=1.0 / rate, substeps=substeps, record_every=every)
    wall = time.perf_counter() - wall0
    if progress is not None:
        progress(steps, steps)
    results = []
    nan_row = np.full((out["t"].size, 1, 3), np.nan)
    for i, s in enumerate(scenarios):
        j = int(out["recorded"][i])
        arrays = {
            "t": out["t"],
            "y": out["y"][i],
            "yd": out["yd"][i],
            "v": out["v"][i],
            "u": out["u"][i],
            "z": out["z"][i],
            "delta_hat": np.concatenate([nan_row, out["delta_hat"][i][:, None, :]], axis=1),
            "w_norm": np.concatenate([nan_row, out["w_norm"][i][:, None, :]], axis=1),
            "delta_true": np.concatenate([np.zeros_like(nan_row), out["delta_true"][i][:, None, :]], axis=1),
        }
        arrays = {k: v[:j] for k, v in arrays.items()}
        diverged = None if j == out["t"].size else float(out["t"][j])
        results.append(
            RunResult(
                timeseries=_timeseries(s, arrays),
                wall_seconds=wall / len(scenarios),
                steps=j - 1,
                diverged_at_s=diverged,
                engine="compiled",
            )
        )
    return results


def _timeseries(scenario: Scenario, out: dict) -> Timeseries:
    m = scenario.reference.width
    x0 = np.array(scenario.initial_state)[:m]
    lower, upper = scenario_bounds(scenario, out["t"], x0=x0)
    return Timeseries.from_arrays(
        t=out["t"],
        y=out["y"],
        yd=out["yd"],
        chi_lower=lower,
        chi_upper=upper,
        v=out["v"],
        u=out["u"],
        u_bound=np.float64(_u_bound(scenario)),
        z=out["z"],
        delta_hat=out["delta_hat"],
        delta_true=out["delta_true"],
        w_norm=out["w_norm"],
        axis_names=np.array(axis_names(m)),
    )


def scenario_bounds(scenario: Scenario, t: np.ndarray, x0: np.ndarray):
    """chi_lower, chi_upper of the scenario's funnel at times ``t`` (eq. 25)."""
    p = scenario.performance
    e0 = x0 - scenario.reference.derivatives(0.0, 0)[0]
    c_lower, c_upper = funnel.bound_scales(e0, np.asarray(p.sigma_lower), np.asarray(p.sigma_upper))
    b = funnel.bounds(
        t[:, None], np.asarray(p.rho0), np.asarray(p.rho_inf), np.asarray(p.decay_per_s), c_lower, c_upper
    )
    return b.lower, b.upper


def _u_bound(scenario: Scenario) -> float:
    params = scenario.controller_params
    sat = getattr(params, "saturation", None)
    if sat is not None and sat.enabled:
        return float(sat.bound)
    limit = getattr(params, "output_limit", np.inf)
    return float(limit) if np.isfinite(limit) else float("nan")


def axis_names(m: int) -> list[str]:
    return ["roll", "pitch", "yaw"] if m == 3 else [f"ch{i + 1}" for i in range(m)]
