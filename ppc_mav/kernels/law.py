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

from sitl import integrators
from sitl.dynamics import paper_attitude

from .. import trajectories
from ..analysis import metrics
from ..control import attitude_law as law
from . import inline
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
    "disturbance_estimate",
    "observer_rate",
    "weight_rate",
)
PLANT = ("known_drift_axis", "acceleration_axis")
#: the rig's RK4 of the paper's plant (:func:`ppc_mav.kernels.rig_step`)
RIG = ("kernel_disturbance", "kernel_derivative", "rk4_zoh_kernel")
METRICS = ("funnel_margin", "violates", "at_bound", "variation")
REFERENCE = ("harmonic",)
INTEGRATOR = ("rk4_combine", "rk4_step", "rk4_substeps")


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


globals().update(_compiled(law, LAW))
globals().update(_compiled(metrics, METRICS))
globals().update(_compiled(trajectories, REFERENCE))
globals().update(_compiled(integrators, INTEGRATOR))
globals().update(
    _compiled(
        paper_attitude,
        PLANT + RIG,
        rk4_substeps=rk4_substeps,  # noqa: F821 - compiled above
    )
)


@inline
def rbf_factor(x, centre, scale, exp):
    """One input's factor of an observer neuron's Gaussian, eq. (11):
    ``exp((x - c)^2 scale)`` with ``scale = -1/b^2``. The neuron on the grid
    point ``(c0_p, c1_r)`` is the product of two factors,

        S_q = exp(-|varsigma - c_q|^2 / b^2)
            = exp(-(varsigma_0 - c0_p)^2 / b^2) exp(-(varsigma_1 - c1_r)^2 / b^2),

    so a grid of L x L neurons takes 2 L exponentials, not L^2. The numpy
    reference (``control.observer.rbf``) evaluates the left side; the two
    agree to rounding (``tests/test_lanes.py`` measures it). Both compiled
    kernels evaluate the right side through this function, with their own
    ``exp``."""
    d = x - centre
    return exp((d * d) * scale)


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
