"""The SITL rig's step of the paper's plant, compiled and cached.

Nothing is written here but the entry point: the plant's right-hand side and
the integrator are :func:`sitl.dynamics.paper_attitude.rk4_zoh_kernel` and
the ``sitl.integrators`` loop it calls, compiled by :mod:`.law`.
"""

from __future__ import annotations

from . import law, scalar_kernel


@scalar_kernel
def rig_step(t, x, u, dt, substeps, coef, out):
    """``paper_attitude.rk4_zoh_kernel(t, x, u, dt, substeps, coef, out)``, compiled."""
    law.rk4_zoh_kernel(t, x, u, dt, substeps, coef, out)
