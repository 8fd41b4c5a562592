"""The SITL rig's step of the paper's plant, compiled and cached.

Nothing is written here but the entry points: the plant's right-hand side and
the integrator are :func:`sitl.dynamics.paper_attitude.rk4_zoh_kernel` and
the ``sitl.integrators`` loop it calls, the ATTITUDE values
``sitl.frames.body_rate_map``, compiled by :mod:`.law`.
"""

from __future__ import annotations

from . import law, scalar_kernel


@scalar_kernel
def rig_step(t, x, u, dt, substeps, coef, out):
    """``paper_attitude.rk4_zoh_kernel(t, x, u, dt, substeps, coef, out)``, compiled."""
    law.rk4_zoh_kernel(t, x, u, dt, substeps, coef, out)


@scalar_kernel
def rig_step_within(t, x, u, dt, substeps, coef, limit, out):
    """:func:`rig_step` into ``out[:6]``; then True when every value of that
    state is within ``limit`` in magnitude (False for NaN), and then the
    state's ATTITUDE values in ``out[6:]``: the angles, and the body rates of
    their rates (``sitl.frames.body_rates_of``). The SITL's step, its
    divergence test and its next state's values in one call."""
    law.rk4_zoh_kernel(t, x, u, dt, substeps, coef, out[:6])
    for i in range(6):
        if not abs(out[i]) < limit:
            return False
    p, q, r = law.body_rate_map(out[0], out[1], out[3], out[4], out[5])
    out[6], out[7], out[8], out[9], out[10], out[11] = out[0], out[1], out[2], p, q, r
    return True
