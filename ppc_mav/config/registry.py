"""Controllers and plants by name: the built-in ones, and user code as ``module:Class``.

A scenario names its controller (``[controller] kind``) and its airframe
(``[vehicle] model``) either by a built-in name or as ``"package.module:Name"``,
which is imported and checked against the protocol below; a name that does
not fit is a :class:`~ppc_mav.config.loader.ConfigError` naming the key and
what is missing. ``docs/extending.md`` walks through both.

Controller protocol (what ``Name`` must be)
    A class with a ``Params`` attribute -- a dataclass built from the
    scenario's ``[controller.params]`` table (unknown keys and wrong types
    are errors, as for every table) and given a ``width`` (channels) -- and
    ``Name(params, model)`` an object with

    - ``init(t, x, ref) -> state``,
    - ``step(state, t, x, ref) -> (u, new_state, diagnostics)``, pure,

    ``x`` of shape (n, m), ``ref`` (n + 1, m) (``y_d`` and its derivatives),
    ``u`` (m,), ``diagnostics`` a :class:`ppc_mav.control.ppc.Diagnostics`
    (NaN where a field means nothing for the law). ``restart_funnel(state,
    t, x, ref) -> state`` is for funnel controllers only: without it a mode
    change keeps the state. The autopilot flies any controller of an
    order-2, width-3 model that fits (:func:`check_first_step` tries one
    step before it is flown).

Airframe protocol
    An object with attributes ``params`` (a dataclass of the
    ``[vehicle.params]`` table), ``plant`` and ``model`` (classes), as
    :class:`sitl.dynamics.PlantEntry`: ``plant(params, disturbance)`` with
    ``state_size``, ``order``, ``width``, ``derivative(t, x, u)`` and
    ``true_lumped(t, x, u, model)``; ``model(params)`` with ``order``,
    ``width``, ``drift(i, x_i)``, ``drift_is_zero(i)`` and ``input_matrix()``.
"""

from __future__ import annotations

import dataclasses
import importlib

import numpy as np

from sitl.dynamics import PLANTS

from ..control.baseline import BaselineController
from ..control.ppc import Diagnostics, PPCController

#: The built-in controllers, by ``[controller] kind``; their parameters have tables of their own name.
CONTROLLERS = {"ppc": PPCController, "baseline": BaselineController}

CONTROLLER_METHODS = ("init", "step")
PLANT_MEMBERS = ("derivative", "true_lumped", "state_size", "order", "width")
MODEL_MEMBERS = ("drift", "drift_is_zero", "input_matrix", "order", "width")


class PluginError(ValueError):
    """A ``module:Name`` that cannot be imported or does not fit its protocol; says what is wrong."""


def is_plugin(name) -> bool:
    """True for a ``module:Name`` reference (built-in names have no colon)."""
    return isinstance(name, str) and ":" in name


def _import(spec: str):
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise PluginError(f"{spec!r} is not of the form 'package.module:Name'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise PluginError(f"cannot import {module_name!r} ({exc})") from None
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise PluginError(f"module {module_name!r} has no {attr!r}")
        obj = getattr(obj, part)
    return obj


def controller_class(kind: str):
    """The controller class ``kind`` names: a built-in or a checked ``module:Class``."""
    if not is_plugin(kind):
        if kind not in CONTROLLERS:
            raise PluginError(
                f"unknown controller {kind!r}; one of: {', '.join(sorted(CONTROLLERS))}, or 'package.module:Class'"
            )
        return CONTROLLERS[kind]
    cls = _import(kind)
    if not isinstance(cls, type):
        raise PluginError(f"{kind!r} is not a class")
    missing = [name for name in CONTROLLER_METHODS if not callable(getattr(cls, name, None))]
    if missing:
        raise PluginError(f"{kind!r} does not fit the controller protocol: no {', '.join(missing)}")
    params = getattr(cls, "Params", None)
    if not (isinstance(params, type) and dataclasses.is_dataclass(params)):
        raise PluginError(f"{kind!r} does not fit the controller protocol: its 'Params' must be a dataclass")
    return cls


def plant_entry(model: str):
    """The airframe ``model`` names: a :data:`sitl.dynamics.PLANTS` entry or a checked ``module:Name``."""
    if not is_plugin(model):
        if model not in PLANTS:
            raise PluginError(f"unknown model {model!r}; one of: {', '.join(sorted(PLANTS))}, or 'package.module:Name'")
        return PLANTS[model]
    entry = _import(model)
    for role, members in (("plant", PLANT_MEMBERS), ("model", MODEL_MEMBERS)):
        cls = getattr(entry, role, None)
        if not isinstance(cls, type):
            raise PluginError(f"{model!r} does not fit the airframe protocol: no '{role}' class")
        missing = [name for name in members if not hasattr(cls, name)]
        if missing:
            raise PluginError(f"{model!r} does not fit the airframe protocol: its {role} has no {', '.join(missing)}")
    params = getattr(entry, "params", None)
    if not (isinstance(params, type) and dataclasses.is_dataclass(params)):
        raise PluginError(f"{model!r} does not fit the airframe protocol: its 'params' must be a dataclass")
    return entry


def check_first_step(ctrl, kind: str, x, ref) -> None:
    """PluginError unless ``ctrl``'s ``init(0, x, ref)`` and one ``step`` return
    what the controller protocol says: ``u`` an array of shape (m,) and the
    diagnostics a :class:`~ppc_mav.control.ppc.Diagnostics` of the protocol's shapes."""
    x, ref = np.asarray(x, dtype=float), np.asarray(ref, dtype=float)
    n, m = x.shape
    misfit = f"{kind!r} does not fit the controller protocol:"
    try:
        out = ctrl.step(ctrl.init(0.0, x, ref), 0.001, x, ref)
    except Exception as exc:  # noqa: BLE001  (the user's code: what it raised, in one line)
        raise PluginError(f"{misfit} its first step raised {type(exc).__name__}: {exc}") from None
    if not (isinstance(out, tuple) and len(out) == 3):
        raise PluginError(f"{misfit} step must return (u, new_state, diagnostics), got {type(out).__name__}")
    u, _, diag = out
    if not (isinstance(u, np.ndarray) and u.shape == (m,)):
        raise PluginError(f"{misfit} step's u must be an array of shape ({m},), got {np.shape(u)}")
    if not isinstance(diag, Diagnostics):
        raise PluginError(f"{misfit} step's diagnostics must be a Diagnostics, got {type(diag).__name__}")
    for name, value in diag._asdict().items():
        shape = (n, m) if name in ("z", "delta_hat", "w_norm") else (m,)
        if np.shape(value) != shape:
            raise PluginError(f"{misfit} Diagnostics.{name} must have shape {shape}, got {np.shape(value)}")
