"""Input saturation and its auxiliary system, eqs. (56)-(61).

Decision on (56) (NOTES point 10)
---------------------------------
(56) is printed with the vector norm, ``sign(v) u_b if ||v|| >= u_b``. Read
literally, a vector whose norm exceeds ``u_b`` has *every* channel pushed to
``+-u_b``, which enlarges small channels (``v = (0.2, 0.25, 0)`` with
``u_b = 0.3`` becomes ``(0.3, 0.3, 0)``) and contradicts the per-channel
``h(v) = [h(v_1), ..., h(v_m)]`` of (57). Actuators saturate per channel, so
:func:`saturate` clips each channel. The bound (59) then holds per channel,
``|g_i(v)| <= u_b (1 - tanh 1)``, hence ``||g|| <= sqrt(m) u_b (1 - tanh 1)``.

Decision on where gamma enters (NOTES point 10)
-----------------------------------------------
(60) writes ``dz_n/dt = ... - dalpha_{n-1}/dt - dgamma/dt``, i.e. the last
error is measured against ``alpha_{n-1} + gamma``::

    z_n = x_n - alpha_{n-1} - gamma

Only then does ``-dgamma/dt = gamma - b (h(v) - v)`` turn ``b u_s = b (h + g)``
into the ``b v + gamma + b g`` of (63), which the control (64) cancels. The
backstepping module implements that definition; the other one
(``z_n = x_n - alpha_{n-1}``) is kept as a configuration option so its effect
can be measured, and the docs report it.
"""

from __future__ import annotations

import numpy as np

from . import attitude_law as law

TANH_1 = float(np.tanh(1.0))


def saturate(v, bound):
    """u_s = sat(v), per channel (eq. 56, see the module docstring): the law's
    :func:`~ppc_mav.control.attitude_law.clip` on arrays."""
    return law.clip(v, bound, np.minimum, np.maximum)


def smooth(v, bound):
    """h(v) = u_b tanh(v / u_b), eq. (57): :func:`~ppc_mav.control.attitude_law.smooth` on arrays."""
    return law.smooth(v, bound, np.tanh)


def residual(v, bound):
    """g(v) = sat(v) - h(v), eq. (58); ``|g_i| <= u_b (1 - tanh 1)`` (59)."""
    return saturate(v, bound) - smooth(v, bound)


def residual_bound(bound) -> float:
    """g_bar = u_b (1 - tanh 1), the per-channel bound of (59)."""
    return bound * (1.0 - TANH_1)


def gamma_rate(gamma, v, bound, b):
    """dgamma/dt = -gamma + b (h(v) - v), eq. (61), for a full ``(m, m)`` ``b``
    (:func:`~ppc_mav.control.attitude_law.compensator_rate` is the per-channel
    form for a diagonal b)."""
    return -gamma + (smooth(v, bound) - v) @ b.T
