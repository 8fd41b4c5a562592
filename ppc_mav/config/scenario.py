"""A scenario: everything one closed-loop run needs, loaded from one TOML file.

Tables (see ``configs/paper_case1.toml`` for a commented example)::

    [run]            RunParams: duration, control rate, physics sub-steps, ...
    [vehicle]        model = <sitl.dynamics.PLANTS name, or "package.module:Name">; [vehicle.params]
                     the controller's nominal model parameters
    [plant]          the truth: initial_state, disturbance = <name>,
                     [plant.disturbance_params], and [plant.params] with the
                     fields where the true plant differs from the vehicle model
    [reference]      kind = <ppc_mav.trajectories.REFERENCES name>; [reference.params]
    [performance]    PerformanceParams: the prescribed bounds, used by the PPC
                     law and by the analysis of any controller
    [controller]     kind = "ppc" | "baseline"; [controller.ppc] or
                     [controller.baseline] (only the table of the chosen kind);
                     or kind = "package.module:Class" and [controller.params]
                     (ppc_mav.config.registry, docs/extending.md)
    [autopilot]      optional, AutopilotConfig: ports, telemetry rates, timeouts
    [sitl]           optional, SitlConfig: pacing, lockstep, noise, delay
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from sitl.disturbances import DISTURBANCES
from sitl.dynamics import PLANTS
from sitl.wind import WIND

from ..autopilot.config import AutopilotConfig, SitlConfig
from ..control.baseline import BaselineParams
from ..control.params import ObserverParams, PerformanceParams, PPCParams, SaturationParams
from ..trajectories import REFERENCES
from .loader import ConfigError, Where, build, located, read_toml
from .registry import PluginError, controller_class, is_plugin, plant_entry

MAX_CONTROL_RATE_HZ = 10000.0  # the autopilot's PPC_RATE_HZ range is [1, 10000] Hz
MAX_DURATION_S = 86400.0  # a day of simulated time
MAX_SUBSTEPS = 1000  # RK4 sub-steps per control period


@dataclass(frozen=True)
class RunParams:
    """How the run is integrated and recorded."""

    name: str = field(metadata={"doc": "scenario name, used in titles and folder names"})
    duration_s: float = field(
        metadata={
            "doc": "simulated time (s), at most a day (86400). Not given by the paper; its figures suggest tens of seconds."
        }
    )
    control_rate_hz: float = field(
        default=1000.0,
        metadata={
            "doc": "controller update rate (Hz), zero-order hold in between, in [1, 10000]. Not given by the paper: 1 kHz."
        },
    )
    physics_substeps: int = field(
        default=1,
        metadata={
            "doc": "RK4 sub-steps per control period, 1-1000. Not given by the paper: 1 (RK4 at 1 kHz is converged for this model, see tests)."
        },
    )
    transient_s: float = field(
        default=5.0,
        metadata={
            "doc": "start of the window for steady-state metrics (s): about 4.5 time constants of the funnel (1/l = 1.1 s)."
        },
    )
    record_every: int = field(default=1, metadata={"doc": "keep every k-th control step in the time series"})

    def __post_init__(self):
        if not (math.isfinite(self.control_rate_hz) and 1.0 <= self.control_rate_hz <= MAX_CONTROL_RATE_HZ):
            raise ValueError(
                f"control_rate_hz: must be in [1, {MAX_CONTROL_RATE_HZ:g}] Hz (PPC_RATE_HZ's range), "
                f"got {self.control_rate_hz!r}"
            )
        if not (math.isfinite(self.duration_s) and 0.0 < self.duration_s <= MAX_DURATION_S):
            raise ValueError(f"duration_s: must be in (0, {MAX_DURATION_S:g}] s, got {self.duration_s!r}")
        if not 1 <= self.physics_substeps <= MAX_SUBSTEPS:
            raise ValueError(f"physics_substeps: must be in [1, {MAX_SUBSTEPS}], got {self.physics_substeps!r}")
        for name in ("duration_s", "control_rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: must be > 0, got {v!r}")
        if not (math.isfinite(self.transient_s) and 0.0 <= self.transient_s < self.duration_s):
            raise ValueError(f"transient_s: must be in [0, duration_s), got {self.transient_s!r}")
        for name in ("physics_substeps", "record_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)!r}")

    @property
    def steps(self) -> int:
        return int(round(self.duration_s * self.control_rate_hz))


@dataclass(frozen=True)
class PPCSection:
    """[controller.ppc]: the PPC law without the performance spec (that is [performance])."""

    gains: tuple[tuple[float, ...], ...]
    observer: ObserverParams
    saturation: SaturationParams = field(default_factory=SaturationParams)
    law: Literal["projection", "inverse"] = "projection"
    projection_threshold: float = 1e-6
    max_dt_s: float = 0.02


@dataclass(frozen=True)
class Scenario:
    """A loaded, validated scenario. ``make_*`` build fresh run-time objects."""

    source: str
    run: RunParams
    vehicle_model: str
    nominal_params: object
    plant_params: object
    disturbance: object
    initial_state: tuple[float, ...]
    reference: object
    performance: PerformanceParams
    controller_kind: str
    controller_params: object
    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)
    sitl: SitlConfig = field(default_factory=SitlConfig)
    wind: object = None  #: the quadrotor's torque disturbance (sitl.wind), or None

    def make_model(self):
        return plant_entry(self.vehicle_model).model(self.nominal_params)

    def make_plant(self):
        return plant_entry(self.vehicle_model).plant(self.plant_params, self.disturbance)

    def make_controller(self):
        return controller_class(self.controller_kind)(self.controller_params, self.make_model())


def _tagged(table: dict, where: Where, tag: str, registry: dict, params_key: str = "params", plugins: bool = False):
    """Resolve ``tag = "name"`` against ``registry`` (or, with ``plugins``, a
    ``module:Name``, resolved by the caller) and build its params table."""
    unknown = sorted(set(table) - {tag, params_key})
    if unknown:
        raise where.error(f"unknown key {unknown[0]!r}; expected {tag!r} and [{where.key(params_key)}]", unknown[0])
    if tag not in table:
        raise where.error(f"is required; one of: {', '.join(sorted(registry))}", tag)
    name = table[tag]
    if name not in registry and not (plugins and is_plugin(name)):
        also = ", or 'package.module:Name'" if plugins else ""
        raise where.error(f"unknown {tag} {name!r}; one of: {', '.join(sorted(registry))}{also}", tag)
    return name, table.get(params_key, {})  # the params table itself is optional


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; every error names the file and key."""
    return scenario_from_table(read_toml(path), str(path))


def scenario_from_table(doc: dict, source: str) -> Scenario:
    """Validate a scenario's parsed TOML table ``doc``; errors name ``source`` and the key.

    The same checks as :func:`load_scenario`, for tables built in memory (a
    sweep applies its parameter values to the base scenario's table and
    validates the result here). ``doc`` is not modified.
    """
    top = Where(source)
    expected = {"run", "vehicle", "plant", "reference", "performance", "controller"}
    optional = {"autopilot", "sitl"}
    for key in sorted(set(doc) - expected - optional):
        raise top.error(f"unknown table {key!r}; expected: {', '.join(sorted(expected | optional))}", key)
    for key in sorted(expected - set(doc)):
        raise top.error("is required", key)
    autopilot = build(AutopilotConfig, doc.get("autopilot", {}), top.child("autopilot"))
    sitl_doc = dict(doc.get("sitl", {}))
    wind_params = sitl_doc.pop("wind_params", {})
    sitl = build(SitlConfig, sitl_doc, top.child("sitl"))
    if sitl.wind != "none" and sitl.wind not in WIND:
        raise top.child("sitl").error(f"unknown wind {sitl.wind!r}; one of: none, {', '.join(sorted(WIND))}", "wind")
    wind = None if sitl.wind == "none" else build(WIND[sitl.wind], wind_params, top.child("sitl").child("wind_params"))

    run = build(RunParams, doc["run"], top.child("run"))

    vw = top.child("vehicle")
    vehicle, vparams = _tagged(doc["vehicle"], vw, "model", PLANTS, plugins=True)
    entry = _resolved(plant_entry, vehicle, vw, "model")
    nominal = build(entry.params, vparams, vw.child("params"))

    pw = top.child("plant")
    plant_doc = dict(doc["plant"])
    allowed = {"initial_state", "disturbance", "disturbance_params", "params"}
    for key in sorted(set(plant_doc) - allowed):
        raise pw.error(f"unknown key {key!r}; expected one of: {', '.join(sorted(allowed))}", key)
    overrides = plant_doc.get("params", {})
    plant_params = build(entry.params, {**vparams, **overrides}, pw.child("params"))
    if "disturbance" in plant_doc:
        dist_name = plant_doc["disturbance"]
        if dist_name not in DISTURBANCES:
            raise pw.error(
                f"unknown disturbance {dist_name!r}; one of: {', '.join(sorted(DISTURBANCES))}", "disturbance"
            )
        disturbance = build(
            DISTURBANCES[dist_name], plant_doc.get("disturbance_params", {}), pw.child("disturbance_params")
        )
    elif "disturbance_params" in plant_doc:
        raise pw.error("needs 'disturbance' to say which model the parameters are for", "disturbance_params")
    else:
        disturbance = DISTURBANCES["none"](width=entry.model(nominal).width)
    if "initial_state" not in plant_doc:
        raise pw.error("is required", "initial_state")
    initial = _numbers(plant_doc["initial_state"], pw, "initial_state")

    rw = top.child("reference")
    ref_kind, ref_params = _tagged(doc["reference"], rw, "kind", REFERENCES)
    reference = build(REFERENCES[ref_kind], ref_params, rw.child("params"))

    m = entry.model(nominal).width
    # each per-channel key against the vehicle's width first, so that the key
    # that is wrong is named (PerformanceParams alone takes rho0's length as
    # the width and would blame the next key)
    pdoc = doc["performance"]
    for key, value in pdoc.items() if isinstance(pdoc, dict) else ():
        if isinstance(value, list) and len(value) != m:
            raise top.child("performance").error(
                f"needs {m} values (one per channel of {vehicle!r}), got {len(value)}", key
            )
    performance = build(PerformanceParams, doc["performance"], top.child("performance"))

    if performance.width != m:
        raise top.child("performance").error(f"has {performance.width} channels, the vehicle {vehicle!r} has {m}")

    cw = top.child("controller")
    ctrl = doc["controller"]
    kind = ctrl.get("kind") if isinstance(ctrl, dict) else None
    if is_plugin(kind):
        ctrl_params = _plugin_controller_params(ctrl, kind, cw)
    else:
        ctrl_params = _builtin_controller_params(ctrl, kind, cw, performance)

    scenario = Scenario(
        source=source,
        run=run,
        vehicle_model=vehicle,
        nominal_params=nominal,
        plant_params=plant_params,
        disturbance=disturbance,
        initial_state=initial,
        reference=reference,
        performance=performance,
        controller_kind=kind,
        controller_params=ctrl_params,
        autopilot=autopilot,
        sitl=sitl,
        wind=wind,
    )
    _check_consistency(scenario, top)
    return scenario


def _resolved(resolve, name: str, where: Where, key: str):
    """``resolve(name)``, its PluginError as a ConfigError naming the file and key."""
    try:
        return resolve(name)
    except PluginError as exc:
        raise where.error(str(exc), key) from None


def _builtin_controller_params(ctrl, kind, cw: Where, performance):
    """The parameters of ``[controller] kind = "ppc"`` or ``"baseline"``, from its own table."""
    if kind not in ("ppc", "baseline"):
        raise cw.error(f"must be 'ppc', 'baseline' or 'package.module:Class', got {kind!r}", "kind")
    extra = sorted(set(ctrl) - {"kind", kind})
    if extra:
        raise cw.error(f"unknown key {extra[0]!r} for kind {kind!r}", extra[0])
    if kind not in ctrl:
        raise cw.error("is required", kind)
    if kind == "ppc":
        section = build(PPCSection, ctrl["ppc"], cw.child("ppc"))
        try:
            ctrl_params = PPCParams(
                gains=section.gains,
                performance=performance,
                observer=section.observer,
                saturation=section.saturation,
                law=section.law,
                projection_threshold=section.projection_threshold,
                max_dt_s=section.max_dt_s,
            )
        except ValueError as exc:
            raise located(cw.child("ppc"), exc) from None
    else:
        ctrl_params = build(BaselineParams, ctrl["baseline"], cw.child("baseline"))
    return ctrl_params


def _plugin_controller_params(ctrl, kind, cw: Where):
    """The parameters of a ``[controller] kind = "module:Class"``: the
    ``[controller.params]`` table, built into ``Class.Params``."""
    cls = _resolved(controller_class, kind, cw, "kind")
    extra = sorted(set(ctrl) - {"kind", "params"})
    if extra:
        raise cw.error(
            f"unknown key {extra[0]!r}; a controller {kind!r} takes its values in [controller.params]", extra[0]
        )
    return build(cls.Params, ctrl.get("params", {}), cw.child("params"))


def _numbers(value, where: Where, key: str) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        raise where.error(f"must be a non-empty array of numbers, got {value!r}", key)
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise where.error(f"element {i} must be a finite number, got {v!r}", key)
        out.append(float(v))
    return tuple(out)


def _check_consistency(s: Scenario, top: Where) -> None:
    """Cross-table checks: sizes agree, the initial error is inside the funnel."""
    model = s.make_model()
    n, m = model.order, model.width
    if len(s.initial_state) != n * m:
        raise top.child("plant").error(
            f"needs {n * m} values (order {n} x width {m}), got {len(s.initial_state)}", "initial_state"
        )
    for name, obj in (
        ("reference.params", s.reference),
        ("performance", s.performance),
        ("plant.disturbance_params", s.disturbance),
    ):
        if obj.width != m:
            raise ConfigError(f"{s.source}: [{name}] has {obj.width} channels, the vehicle has {m}")
    if s.controller_params.width != m:
        raise ConfigError(
            f"{s.source}: [controller.{s.controller_kind}] has {s.controller_params.width} channels, the vehicle has {m}"
        )
    try:
        x0 = np.reshape(s.initial_state, (n, m))
        ref0 = s.reference.derivatives(0.0, n)
        if s.controller_kind == "ppc":
            s.make_controller().init(0.0, x0, ref0)
        else:
            s.make_controller()
    except ValueError as exc:
        raise ConfigError(f"{s.source}: [plant.initial_state] / [performance] {exc}") from None
