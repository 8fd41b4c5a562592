"""Controller and physics in one process, no sockets: one loop, fixed steps.

Each control period ``dt = 1/control_rate_hz``: the controller sees the exact
state at ``t_k``, its command is held over ``[t_k, t_k + dt)`` while the
plant advances with ``physics_substeps`` RK4 sub-steps (zero-order hold).
The recorded time series has every signal the analysis and figures use; the
bounds in it come from the scenario's performance spec, not from the
controller, so a baseline controller is judged against the same funnel.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from sitl.integrators import zoh_step

from ..analysis.timeseries import Timeseries
from ..control import funnel
from ..config.scenario import Scenario


@dataclass(frozen=True)
class RunResult:
    """What :func:`simulate` returns: the time series and the wall time it took."""

    timeseries: Timeseries
    wall_seconds: float
    steps: int
    diverged_at_s: float | None = None  #: time of the first non-finite command or state


def simulate(scenario: Scenario, progress: Callable[[int, int], None] | None = None) -> RunResult:
    """Fly ``scenario`` offline; ``progress(done, total)`` is called now and then."""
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
        "t": np.empty(nrec), "y": np.empty((nrec, m)), "yd": np.empty((nrec, m)),
        "v": np.empty((nrec, m)), "u": np.empty((nrec, m)),
        "z": np.empty((nrec, n, m)), "delta_hat": np.empty((nrec, n, m)),
        "delta_true": np.empty((nrec, n, m)), "w_norm": np.empty((nrec, n, m)),
        "x": np.empty((nrec, n, m)),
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
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(x))):
            diverged_at = t  # keep what was recorded before; the metrics say so
            break
        if k % every == 0:
            out["t"][j] = t
            out["x"][j] = xs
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
    lower, upper = scenario_bounds(scenario, out["t"], x0=np.array(scenario.initial_state).reshape(n, m)[0])
    u_bound = _u_bound(scenario)
    ts = Timeseries.from_arrays(
        t=out["t"], y=out["y"], yd=out["yd"], chi_lower=lower, chi_upper=upper,
        v=out["v"], u=out["u"], u_bound=np.float64(u_bound), z=out["z"],
        delta_hat=out["delta_hat"], delta_true=out["delta_true"], w_norm=out["w_norm"],
        axis_names=np.array(axis_names(m)),
    )
    return RunResult(timeseries=ts, wall_seconds=wall, steps=j - 1, diverged_at_s=diverged_at)


def scenario_bounds(scenario: Scenario, t: np.ndarray, x0: np.ndarray):
    """chi_lower, chi_upper of the scenario's funnel at times ``t`` (eq. 25)."""
    p = scenario.performance
    e0 = x0 - scenario.reference.derivatives(0.0, 0)[0]
    c_lower, c_upper = funnel.bound_scales(e0, np.asarray(p.sigma_lower), np.asarray(p.sigma_upper))
    b = funnel.bounds(t[:, None], np.asarray(p.rho0), np.asarray(p.rho_inf), np.asarray(p.decay_per_s), c_lower, c_upper)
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
