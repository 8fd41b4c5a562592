"""The inner ring's per-axis law, compiled for inlining into the kernels.

Each name here is a function of :mod:`ppc_mav.control.attitude_law` (or of
:mod:`sitl.dynamics.paper_attitude`) compiled as it stands, with
``inline="always"`` so a kernel's loop over lanes sees plain arithmetic and
vectorises. Nothing is rewritten: to change the law, edit the inner ring.

The elementary functions come in two flavours, passed to the law where it
needs one: ``math``'s (``exp, tanh, sig``) for the single-vehicle kernel, and
the branch-free polynomials of :mod:`.lanemath` (``vexp, vtanh, vsig``) for the
lanes, whose loops must vectorise; both clip with the builtin min and max
(``saturate``).
"""

from __future__ import annotations

import math
import types

import numpy as np

from sitl import disturbances, frames, integrators
from sitl.dynamics import paper_attitude

from .. import trajectories
from ..analysis import metrics
from ..control import attitude_law as law
from . import callable_both_ways, inline
from .lanemath import vpow

#: The inner-ring functions the kernels call, compiled below under the same names.
LAW = (
    "performance",
    "bounds",
    "transform",
    "iota",
    "virtual_control_first",
    "first_step_coupling",
    "first_step_rates",
    "last_error",
    "last_step",
    "projection_terms",
    "projects",
    "final_command",
    "clip",
    "smooth",
    "compensator_rate",
    "elapsed",
    "propagate",
    "signed_power",
    "rbf_factor",
    "disturbance_estimate",
    "observer_rate",
    "weight_rate",
)
PLANT = ("known_drift_axis", "acceleration_axis")
#: the rig's RK4 of the paper's plant (:func:`ppc_mav.kernels.rig_step`)
RIG = ("kernel_disturbance", "kernel_derivative", "rk4_zoh_kernel")
METRICS = ("funnel_margin", "violates", "at_bound", "variation")
REFERENCE = ("harmonic", "harmonic_sums")
INTEGRATOR = ("rk4_combine", "rk4_stage", "rk4_step", "rk4_substeps")
#: the autopilot's measurement of an ATTITUDE (:func:`ppc_mav.kernels.controller.measured_state`) and the
#: rig's (:func:`ppc_mav.kernels.rig.rig_step_within`)
FRAMES = ("wrap_pi_float", "unwrapped", "gimbal_locked", "euler_rate_map", "body_rate_map")


def _compiled(module, names, **given):
    """``names`` of ``module`` compiled for inlining: a copy of each function
    over a copy of the module's globals in which the named siblings (and the
    ``given`` names, already compiled) are replaced by their compiled copies,
    so a law function may call another. The inner-ring module itself stays
    plain Python."""
    space = dict(vars(module))
    space.update(given)
    out = {}
    for name in names:
        f = getattr(module, name)
        out[name] = inline(types.FunctionType(f.__code__, space, f.__name__, f.__defaults__, f.__closure__))
    space.update(out)
    return out


# rbf_factor calls gaussian, which the numpy reference calls too; compiled
# rbf_factor inlines it, and rbf_factor.py_func still runs with numpy's exp
callable_both_ways(law.gaussian)
# the rig kernel's disturbance is the disturbance classes' per-axis functions
for _axis in (disturbances.cosine, disturbances.sine, disturbances.phased_sine):
    callable_both_ways(_axis)
globals().update(_compiled(law, LAW))
globals().update(_compiled(metrics, METRICS))
globals().update(_compiled(trajectories, REFERENCE))
globals().update(_compiled(integrators, INTEGRATOR))
globals().update(_compiled(frames, FRAMES, fmod=np.fmod))  # math.fmod is not in numba; np.fmod is the same exact fmod
globals().update(
    _compiled(
        paper_attitude,
        PLANT + RIG,
        rk4_substeps=rk4_substeps,  # noqa: F821 - compiled above
    )
)


@inline
def exp(x):
    return math.exp(x)


@inline
def tanh(x):
    return math.tanh(x)


@inline
def _pow(x, a):
    return x**a


@inline
def _sign(s):
    return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)


@inline
def minimum(a, b):
    return min(a, b)


@inline
def maximum(a, b):
    return max(a, b)


@inline
def saturate(v, bound):
    """sat(v): the law's clip with the builtin min and max."""
    return clip(v, bound, minimum, maximum)  # noqa: F821 - compiled above


@inline
def sig(s, a):
    """sig^a(s) with the library's power."""
    return signed_power(s, a, _pow, _sign)  # noqa: F821 - compiled above


@inline
def vsig(s, a):
    """sig^a(s) with :func:`.lanemath.vpow`."""
    return signed_power(s, a, vpow, _sign)  # noqa: F821 - compiled above
