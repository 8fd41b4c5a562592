"""The attitude law per axis, in plain arithmetic: the one written form.

Every function here is one formula of Wang, Wang & Sun (FITEE 2021) for one
output channel, written with ``+ - * /`` only, so that the same source
serves three evaluators:

- the numpy reference (:mod:`ppc_mav.control.funnel`,
  :mod:`~ppc_mav.control.observer`, :mod:`~ppc_mav.control.ppc`) calls them
  on arrays of channels, and the Taylor jets of :mod:`~ppc_mav.control.jet`
  flow through the funnel's;
- the compiled single-vehicle step and the SIMD lanes
  (:mod:`ppc_mav.kernels`) compile them with numba and call them on floats,
  one channel (and one vehicle) at a time.

Where a formula needs an elementary function (``exp``, ``tanh``, the signed
power ``sig^a``), the caller passes it in: numpy's ufuncs for the reference,
``math``'s for the single-vehicle kernel, the branch-free polynomials of
:mod:`ppc_mav.kernels.lanemath` for the lanes, whose loops must vectorise.
Which one is used is a choice of evaluation, not of the law; so are the
order of the loops, the shared sine tables and the separable Gaussians of
the lanes. Branches here are on configuration flags only, never on a value
that could differ between the channels of an array.

The decisions on the printed equations (``docs/paper-decisions.md``) are
made here, each in the function named in that table; the module docstrings
of :mod:`funnel`, :mod:`backstepping`, :mod:`observer` and
:mod:`saturation` say why.

Symbols per channel: ``e`` tracking error (rad); ``lower, upper`` the bounds
chi_1 < 0 < chi_2 and ``*_d, *_dd`` their first two time derivatives;
``z1, z2`` the transformed errors; ``gain`` the diagonal entry of the known
input matrix b (the attitude model's ``l/I``); ``f2`` the known drift.
"""

from __future__ import annotations


# ------------------------------------------------------------------ the funnel
def performance(tau, rho0, rho_inf, decay, exp):
    """rho(tau) = (rho0 - rho_inf) exp(-l tau) + rho_inf and its first two
    derivatives (Sec. 2.3, the exponent's sign corrected: NOTES point 1).
    ``tau``: time since the funnel started, s; ``decay`` = l, 1/s."""
    gap = (rho0 - rho_inf) * exp(-decay * tau)
    return gap + rho_inf, -decay * gap, decay * decay * gap


def bounds(tau, rho0, rho_inf, decay, c_lower, c_upper, exp):
    """chi_1 = c_lower rho, chi_2 = c_upper rho (eqs. 24-25) and their first
    two derivatives: ``(lower, upper, lower_d, upper_d, lower_dd, upper_dd)``.
    ``c_lower, c_upper`` fixed by sign(e0) (``funnel.bound_scales``)."""
    rho, rho_d, rho_dd = performance(tau, rho0, rho_inf, decay, exp)
    return c_lower * rho, c_upper * rho, c_lower * rho_d, c_upper * rho_d, c_lower * rho_dd, c_upper * rho_dd


def transform(e, lower, upper):
    """z1 = (2e - (chi1 + chi2)) / (chi2 - chi1), eq. (26); |z1| < 1 iff chi1 < e < chi2 (27)."""
    return (2.0 * e - (lower + upper)) / (upper - lower)


def inverse_transform(z1, lower, upper):
    """e = z1 (chi2 - chi1)/2 + (chi1 + chi2)/2, the inverse of (26); the last
    line of (30)/(60) misses the second /2 (NOTES point 6)."""
    return 0.5 * z1 * (upper - lower) + 0.5 * (lower + upper)


def iota(e, lower, upper, lower_d, upper_d):
    """iota of eq. (29), so that dz1/dt = 2 de/dt / (chi2 - chi1) - iota (28)."""
    width = upper - lower
    return (lower_d + upper_d) / width + ((2.0 * e - (lower + upper)) * (upper_d - lower_d)) / (width * width)


# ------------------------------------------------------------- backstepping
def virtual_control_first(f1, delta1_hat, yd_dot, z1, iota_, width, k1):
    """alpha_1 of eq. (31): -f1 - Delta1_hat + yd' + (chi2 - chi1)(iota - k1 z1)/2."""
    return -f1 - delta1_hat + yd_dot + 0.5 * width * (iota_ - k1 * z1)


def first_step_coupling(z1, width):
    """Q = 2 z1 / ((chi2 - chi1)(1 - z1^2)): the term of step 1 that step 2
    cancels (eqs. 36, 46: the barrier's gradient times dz1/dx1)."""
    return 2.0 * z1 / (width * (1.0 - z1 * z1))


def first_step_rates(x1_rate, f1_rate, yd_dot, yd_ddot, z1, width, width_d, width_dd, sum_d, sum_dd, k1):
    """dz1/dt and d alpha_1/dt for n = 2, exactly, with Delta1_hat held
    (``backstepping``'s module docstring): ``(z1_rate, alpha1_rate)``.
    ``sum_d, sum_dd`` are chi1 + chi2 differentiated once and twice."""
    z1_rate = (2.0 * (x1_rate - yd_dot) - sum_d - z1 * width_d) / width
    alpha1_rate = (
        yd_ddot - f1_rate + 0.5 * sum_dd + 0.5 * z1_rate * (width_d - k1 * width) + 0.5 * z1 * (width_dd - k1 * width_d)
    )
    return z1_rate, alpha1_rate


def last_error(x_n, alpha, gamma, gamma_in_error):
    """z_n = x_n - alpha_{n-1} (eq. 46), or x_n - alpha_{n-1} - gamma with the
    compensator in the error (eq. 60)."""
    return x_n - alpha - gamma if gamma_in_error else x_n - alpha


def last_step(coupling, k_n, z_n, f_n, delta_hat_n, alpha_rate, gamma, saturated):
    """w = -Q - k_n z_n - f_n - Delta_n_hat + alpha_{n-1}', minus gamma with
    saturation: the input the final law must produce, b v = w (eqs. 46, 62)."""
    w = -coupling - k_n * z_n - f_n - delta_hat_n + alpha_rate
    return w - gamma if saturated else w


def projection_terms(z_n, w, gain):
    """One channel's share of z^T z, z^T w and z^T b z (eq. 48, b diagonal)."""
    return z_n * z_n, z_n * w, z_n * gain * z_n


def final_command(z_n, w, gain, ratio, projecting):
    """v of the final law for a diagonal b: ``z_n (z^T w)/(z^T b z)`` (the
    projection, eq. 48, ``ratio`` the fraction) while projecting, else the
    inverse law ``b^-1 w`` (the reading under which Case 1 stops chattering)."""
    return z_n * ratio if projecting else w / gain


def projects(zz, threshold, projection_law):
    """The printed law (48) applies while |z_n| (``zz`` = |z_n|^2) exceeds the
    threshold; nearer z_n = 0 the ratio tends to 0/0 and the inverse law
    b^-1 w, which satisfies the same identity (49), takes over (NOTES point 9)."""
    return projection_law and zz > threshold * threshold


# --------------------------------------------------------------- saturation
def clip(v, bound, minimum, maximum):
    """sat(v) = min(max(v, -u_b), u_b), per channel (eq. 56 read per channel:
    ``saturation``'s module docstring). ``minimum, maximum`` are the caller's
    two-argument min and max: numpy's ufuncs on arrays, the builtins on floats."""
    return minimum(maximum(v, -bound), bound)


def smooth(v, bound, tanh):
    """h(v) = u_b tanh(v / u_b), eq. (57)."""
    return bound * tanh(v / bound)


def compensator_rate(gamma, gain, bound, v, tanh):
    """gamma' = -gamma + b (h(v) - v), eq. (61), b diagonal."""
    return -gamma + gain * (smooth(v, bound, tanh) - v)


# ------------------------------------------------------------------ observer
def elapsed(t, t_prev, max_dt, minimum, maximum):
    """The step the states are propagated over: t - t_prev clamped to
    [0, max_dt], s (``ppc``'s module docstring: a late or repeated update
    does not integrate a long or negative step). ``minimum, maximum`` as in
    :func:`clip`."""
    return minimum(maximum(t - t_prev, 0.0), max_dt)


def propagate(value, rate, dt):
    """Forward Euler over the time since the last step (``ppc``'s module docstring)."""
    return value + dt * rate


def signed_power(s, alpha, power, sign):
    """sig^alpha(s) = sign(s) |s|^alpha, the real odd root for alpha = a/b with
    a < b odd (NOTES point 3: ``np.power`` of a negative base is NaN);
    ``power(x, a)`` is x^a for x >= 0, ``sign`` gives -1, 0 or 1."""
    return sign(s) * power(abs(s), alpha)


def gaussian(squared_distance, scale, exp):
    """A neuron's Gaussian activation, eq. (11): S = exp(-|varsigma - c|^2 / b^2)
    of the squared distance |varsigma - c|^2, as ``exp(squared_distance scale)``
    with ``scale = -1/b^2`` (the division made once, not per neuron)."""
    return exp(squared_distance * scale)


def rbf_factor(x, centre, scale, exp):
    """One input's factor of an observer neuron's Gaussian (11): the neuron on
    the grid point ``(c0_p, c1_r)`` is the product of two,

        S_q = exp(-|varsigma - c_q|^2 / b^2)
            = exp(-(varsigma_0 - c0_p)^2 / b^2) exp(-(varsigma_1 - c1_r)^2 / b^2),

    with ``scale = -1/b^2``: :func:`gaussian` of one input's squared offset.
    On the centre grid a grid of L x L neurons then takes 2 L exponentials,
    not L^2: the compiled kernels evaluate the product, each with its own
    ``exp``; the numpy reference (``observer.rbf``) takes :func:`gaussian` of
    the whole squared distance. The two agree to rounding, a few
    ``|exponent|`` ulp (``tests/test_lanes.py`` measures it)."""
    d = x - centre
    return gaussian(d * d, scale, exp)


def disturbance_estimate(nn, s, nu, theta, k0, alpha, tanh, sig):
    """Delta_hat = W^T S + nu tanh(s / theta) + k0 sig^alpha(s), eq. (14) read
    as (15) (``observer``'s module docstring); ``nn`` = W^T S, ``sig(s, alpha)``."""
    return nn + nu * tanh(s / theta) + k0 * sig(s, alpha)


def observer_rate(next_state, f, delta_hat):
    """x_hat' = x_{i+1} (or b u for the last subsystem) + f_i(x_i) + Delta_hat, eq. (14)."""
    return next_state + f + delta_hat


def weight_rate(learning_rate, activation, s, sigma_mod, weight):
    """W_hat' = Gamma (S s - sigma W_hat), eq. (16), one weight."""
    return learning_rate * (activation * s - sigma_mod * weight)
