"""Controller and physics in one process, no sockets: one loop, fixed steps.

Each control period ``dt = 1/control_rate_hz``: the controller sees the exact
state at ``t_k``, its command is held over ``[t_k, t_k + dt)`` while the
plant advances with ``physics_substeps`` RK4 sub-steps (zero-order hold).
The recorded time series has every signal the analysis and figures use; the
bounds in it come from the scenario's performance spec, not from the
controller, so a baseline controller is judged against the same funnel.

``wire=True`` flies the loop as the SITL and the autopilot fly it over their
lockstep link, without the sockets: the state goes through the MAVLink fields
that carry it (ATTITUDE's float32 Euler angles and body rates, SYSTEM_TIME's
microseconds), the law reads what the autopilot reads of them, and the
command goes back through HIL_ACTUATOR_CONTROLS' float32 controls to the
SITL's rig. The time series then holds what the autopilot saw (its times and
angles), which is what its onboard log holds.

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

from sitl.airframes import Rig
from sitl.frames import body_rates_to_euler_rates
from sitl.integrators import zoh_step

from ..analysis.timeseries import Timeseries
from ..config.scenario import Scenario
from ..control import funnel
from ..mavlink import fastcodec
from ..mavlink.wire import sim_time_s, sim_time_us, time_boot_ms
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
    scenario: Scenario,
    progress: Callable[[int, int], None] | None = None,
    engine: str = "numpy",
    wire: bool = False,
) -> RunResult:
    """Fly ``scenario`` offline; ``progress(done, total)`` is called now and then.

    ``engine``: ``"numpy"`` (reference), ``"compiled"`` (raises
    :class:`~ppc_mav.sim.compiled.NotCompilable` with the reason when it does
    not cover the scenario) or ``"auto"``. ``wire``: through the pair's
    MAVLink fields (module docstring); the numpy engine and the SITL's rig only.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine: must be one of {', '.join(ENGINES)}, got {engine!r}")
    if wire:
        if engine == "compiled":
            raise ValueError("wire: the numpy engine only")
        return _simulate_numpy(scenario, progress, _Wire(scenario))
    if engine != "numpy":
        try:
            return simulate_compiled([scenario], progress=progress)[0]
        except compiled.NotCompilable:
            if engine == "compiled":
                raise
    return _simulate_numpy(scenario, progress)


class _Wire:
    """The pair's lockstep link without sockets, for the SITL's rig (see the module docstring).

    ``plant_x`` is the rig's true state; ``read(k, dt)`` gives what the
    autopilot reads at step ``k``, ``actuate(t, u)`` steps the rig with what
    the SITL reads of ``u``."""

    def __init__(self, scenario: Scenario):
        if scenario.vehicle_model != "paper_attitude":
            raise ValueError(f"wire: the SITL flies attitude models ('paper_attitude'); got {scenario.vehicle_model!r}")
        self.rig = Rig(scenario.make_plant(), scenario.make_model(), scenario.initial_state)
        self.run = scenario.run
        self.stamp = 0

    def read(self, k: int, dt: float) -> tuple[float, np.ndarray]:
        """(t, [angles; Euler-angle rates]) as the autopilot's law reads state ``k``."""
        t = k * dt  # the SITL's clock
        ms = time_boot_ms(t)
        euler, body_rates = self.rig.attitude()
        carried = fastcodec.as_carried(fastcodec.ATTITUDE, ms, *euler.tolist(), *body_rates.tolist())
        self.stamp = fastcodec.as_carried(fastcodec.SYSTEM_TIME, sim_time_us(t), ms)[0]
        # the rig's angles arrive unwrapped and move far less than pi a step, so
        # the autopilot's unwrapping returns them as they came
        angles, rates = carried[1:4], carried[4:7]
        return sim_time_s(self.stamp), np.array([angles, body_rates_to_euler_rates(angles, rates)])

    def actuate(self, t: float, u: np.ndarray) -> np.ndarray:
        """Step the rig from ``t`` with ``u`` as HIL_ACTUATOR_CONTROLS carries it; its state."""
        controls = [float(c) for c in u] + [0.0] * (16 - len(u))
        carried = fastcodec.as_carried(fastcodec.HIL_ACTUATOR_CONTROLS, self.stamp, controls, 0, 0)[1]
        self.rig.advance(
            t, np.array(carried[: len(u)]), 1.0 / self.run.control_rate_hz, self.run.physics_substeps, True
        )
        return self.rig.x


def _simulate_numpy(scenario: Scenario, progress, wire: _Wire | None = None) -> RunResult:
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
    t_law, x_law = wire.read(0, dt) if wire is not None else (0.0, x.reshape(n, m))
    state = ctrl.init(t_law, x_law, ref.derivatives(t_law, n))
    every = run.record_every
    report = max(1, steps // 100)
    wall0 = time.perf_counter()
    j = 0
    diverged_at = None
    for k in range(steps + 1):
        t = k * dt
        xs = x.reshape(n, m)
        t_law, x_law = wire.read(k, dt) if wire is not None else (t, xs)
        r = ref.derivatives(t_law, n)
        u, state, diag = ctrl.step(state, t_law, x_law, r)
        # v as well as u: under saturation the command can be infinite while u is clipped
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(diag.v)) and np.all(np.isfinite(x))):
            diverged_at = t  # keep what was recorded before; the metrics say so
            break
        if k % every == 0:
            out["t"][j] = t_law
            out["y"][j] = x_law[0]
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
        if wire is not None:
            x = wire.actuate(t, u)
        else:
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
