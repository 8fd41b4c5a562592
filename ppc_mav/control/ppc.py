"""The prescribed-performance controller as a step function with explicit state.

``PPCController(params, model)`` holds constants only. ``init`` returns the
first state; ``step(state, t, x, ref)`` returns ``(u, new_state, diagnostics)``
and never mutates its inputs. No clock, I/O or randomness inside: time is the
``t`` it is given.

Inputs of ``step``: ``x`` the measured state, shape ``(n, m)`` (row ``i`` is
``x_{i+1}`` of eq. 1); ``ref`` the reference and its derivatives, shape
``(n + 1, m)`` (``y_d, y_d', ..., y_d^(n)``; Assumption 3 asks for n - 1,
the exact ``d alpha_{n-1}/dt`` needs n).

The model is any object with ``order``, ``width``, ``drift(i, x_i)`` (the
known ``f_i``, written with plain arithmetic so it also accepts jets),
``drift_is_zero(i)`` and ``input_matrix()`` (the known ``b``).

Discrete-time realisation: the observer and the saturation compensator are
continuous-time systems; between two steps their states advance by forward
Euler over the elapsed time, clamped to ``max_dt_s``, using the rates computed
at the previous step (the control is held in between, as the actuators hold it).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import attitude_law as law
from . import backstepping as bs
from . import funnel, observer, saturation
from .jet import Jet
from .params import PPCParams


class PPCState(NamedTuple):
    """Controller state. Shapes: n subsystems, m channels, K neurons."""

    t: float  #: time of the last step, s
    t0: float  #: time the funnel started, s
    c_lower: np.ndarray  #: (m,) chi1 = c_lower rho, fixed by sign(e0) (eq. 25)
    c_upper: np.ndarray  #: (m,) chi2 = c_upper rho
    x_hat: np.ndarray  #: (n, m) observer state estimates
    x_hat_rate: np.ndarray  #: (n, m) their rates at the last step
    weights: np.ndarray  #: (n, m, K) NN weights W_hat
    weight_rate: np.ndarray  #: (n, m, K)
    gamma: np.ndarray  #: (m,) saturation compensator, eq. (61)
    gamma_rate: np.ndarray  #: (m,)


class Diagnostics(NamedTuple):
    """What one step computed, for telemetry and analysis."""

    e: np.ndarray  #: (m,) tracking error y - y_d
    lower: np.ndarray  #: (m,) chi1
    upper: np.ndarray  #: (m,) chi2
    z: np.ndarray  #: (n, m) transformed errors z1..zn
    delta_hat: np.ndarray  #: (n, m) disturbance estimates, NaN if not observed
    w_norm: np.ndarray  #: (n, m) |W_hat| per channel, NaN if not observed
    v: np.ndarray  #: (m,) commanded input
    u: np.ndarray  #: (m,) applied input, sat(v) with saturation
    gamma: np.ndarray  #: (m,) compensator state


class PPCController:
    """Prescribed-performance backstepping with the NN disturbance observer."""

    def __init__(self, params: PPCParams, model, *, closed_form: bool = True):
        if model.order != params.order or model.width != params.width:
            raise ValueError(
                f"model has order {model.order} and width {model.width}, "
                f"the controller gains are for order {params.order} and width {params.width}"
            )
        self.params = params
        self.model = model
        p, o = params.performance, params.observer
        self.n, self.m = params.order, params.width
        self.b = np.asarray(model.input_matrix(), dtype=float)
        self.b_inv = np.linalg.inv(self.b)
        self.b_sym = 0.5 * (self.b + self.b.T)  # b1 of eq. (2)
        if params.law == "projection" and np.any(np.linalg.eigvalsh(self.b_sym) <= 0.0):
            raise ValueError("law: 'projection' needs b + b^T positive definite (phi > 0 in eq. 47)")
        self.gains = np.asarray(params.gains, dtype=float)
        self.rho0, self.rho_inf = np.asarray(p.rho0), np.asarray(p.rho_inf)
        self.decay = np.asarray(p.decay_per_s)
        self.sigma_lower, self.sigma_upper = np.asarray(p.sigma_lower), np.asarray(p.sigma_upper)
        self.observed = [i for i, flag in enumerate(o.observed) if flag]
        self.centres = observer.rbf_centres(o.centres, 2)
        self.nu, self.k0 = np.asarray(o.nu), np.asarray(o.k0)
        self.learning_rate, self.sigma_mod = np.asarray(o.learning_rate), np.asarray(o.sigma_mod)
        s = params.saturation
        self.saturated = s.enabled
        self.u_bound = s.bound if s.enabled else np.inf
        self.gamma_in_error = s.enabled and s.gamma_in_error
        self.f1_zero = model.drift_is_zero(1)
        # n = 2 has a closed-form step 1; the jet path is the reference for any n.
        self.closed_form = closed_form and self.n == 2

    # ------------------------------------------------------------------
    def init(self, t: float, x, ref) -> PPCState:
        """State at the start of the funnel: bounds chosen by sign(e0) (eq. 25),
        observer started at the measured state (s = 0), weights zero."""
        x = np.asarray(x, dtype=float)
        ref = np.asarray(ref, dtype=float)
        e0 = x[0] - ref[0]
        c_lower, c_upper = funnel.bound_scales(e0, self.sigma_lower, self.sigma_upper)
        z10 = funnel.transform(e0, c_lower * self.rho0, c_upper * self.rho0)
        bad = np.flatnonzero(~(np.abs(z10) < 1.0))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"initial error {e0[i]:.6g} on channel {i} is outside the initial bound "
                f"({c_lower[i] * self.rho0[i]:.6g}, {c_upper[i] * self.rho0[i]:.6g}); "
                "raise rho0 or start closer to the reference"
            )
        k = self.centres.shape[0]
        zeros = np.zeros((self.n, self.m))
        return PPCState(
            t=float(t),
            t0=float(t),
            c_lower=c_lower,
            c_upper=c_upper,
            x_hat=x.copy(),
            x_hat_rate=zeros.copy(),
            weights=np.zeros((self.n, self.m, k)),
            weight_rate=np.zeros((self.n, self.m, k)),
            gamma=np.zeros(self.m),
            gamma_rate=np.zeros(self.m),
        )

    def restart_funnel(self, state: PPCState, t: float, x, ref) -> PPCState:
        """A new funnel from the error at ``t`` (a new reference source, say),
        keeping the observer and compensator: their estimates stay valid.
        Raises ValueError, like :meth:`init`, if the error is outside rho0."""
        fresh = self.init(t, x, ref)
        return state._replace(t0=fresh.t0, c_lower=fresh.c_lower, c_upper=fresh.c_upper)

    # ------------------------------------------------------------------
    def step(self, state: PPCState, t: float, x, ref):
        """One control update; see the module docstring."""
        x = np.asarray(x, dtype=float)
        ref = np.asarray(ref, dtype=float)
        dt = law.elapsed(t, state.t, self.params.max_dt_s, min, max)
        x_hat = state.x_hat + dt * state.x_hat_rate
        weights = state.weights + dt * state.weight_rate
        gamma = state.gamma + dt * state.gamma_rate

        delta_hat, s_err, acts = self._estimate(x, x_hat, state.x_hat_rate, weights)
        v, z, b = self.law(state, t, x, ref, delta_hat, gamma)
        u = saturation.saturate(v, self.u_bound) if self.saturated else v

        # Rates for the next propagation: observer (14), adaptive law (16), (61).
        x_hat_rate = np.zeros_like(x)
        weight_rate = np.zeros_like(weights)
        for i in self.observed:
            nxt = self.b @ u if i == self.n - 1 else x[i + 1]
            x_hat_rate[i] = nxt + self.model.drift(i + 1, x[i]) + delta_hat[i]
            weight_rate[i] = observer.weight_rate(weights[i], acts[i], s_err[i], self.learning_rate, self.sigma_mod)
        gamma_rate = saturation.gamma_rate(gamma, v, self.u_bound, self.b) if self.saturated else state.gamma_rate

        new_state = state._replace(
            t=float(t),
            x_hat=x_hat,
            x_hat_rate=x_hat_rate,
            weights=weights,
            weight_rate=weight_rate,
            gamma=gamma,
            gamma_rate=gamma_rate,
        )
        w_norm = np.full((self.n, self.m), np.nan)
        dh = np.full((self.n, self.m), np.nan)
        for i in self.observed:
            w_norm[i] = np.sqrt(np.sum(weights[i] ** 2, axis=-1))
            dh[i] = delta_hat[i]
        diag = Diagnostics(
            e=x[0] - ref[0],
            lower=b.lower,
            upper=b.upper,
            z=z,
            delta_hat=dh,
            w_norm=w_norm,
            v=v,
            u=u,
            gamma=gamma,
        )
        return u, new_state, diag

    def law(self, state: PPCState, t: float, x, ref, delta_hat, gamma):
        """The control law alone: ``(v, z, bounds)`` for given estimates.

        ``delta_hat``: ``(n, m)`` disturbance estimates; ``gamma``: ``(m,)``
        compensator state (ignored without saturation). Only ``t0``,
        ``c_lower`` and ``c_upper`` of ``state`` are used. This is the map the
        Lyapunov tests differentiate along the closed loop.
        """
        b = funnel.bounds(t - state.t0, self.rho0, self.rho_inf, self.decay, state.c_lower, state.c_upper)
        if self.closed_form:
            z_lead, alpha, alpha_dot, c_n = self._chain_two(b, x, ref, delta_hat)
        else:
            z_lead, alpha, alpha_dot, c_n = self.chain_jet(state.t0, state.c_lower, state.c_upper, t, x, ref, delta_hat)
        # Last step (46)-(48), or (60)-(64) with saturation.
        x_n = x[-1]
        z_n = law.last_error(x_n, alpha, gamma, self.gamma_in_error)
        w = law.last_step(
            c_n, self.gains[-1], z_n, self.model.drift(self.n, x_n), delta_hat[-1], alpha_dot, gamma, self.saturated
        )
        v = bs.final_law(w, z_n, self.b_inv, self.b_sym, self.params.law, self.params.projection_threshold)
        return v, np.vstack([z_lead, z_n[None, :]]), b

    # ------------------------------------------------------------------
    def _estimate(self, x, x_hat, x_hat_rate, weights):
        """Delta_hat for every subsystem (zero where unobserved), eq. (14)."""
        o = self.params.observer
        delta_hat = np.zeros((self.n, self.m))
        s_err = x - x_hat
        acts = {}
        for i in self.observed:
            varsigma = np.stack([x[i], x_hat_rate[i]], axis=-1)
            acts[i] = observer.rbf(varsigma, self.centres, o.centre_width)
            delta_hat[i] = observer.estimate(s_err[i], weights[i], acts[i], self.nu, o.tanh_width, self.k0, o.alpha)
        return delta_hat, s_err, acts

    def _chain_two(self, b, x, ref, delta_hat):
        """Step 1 for n = 2 in closed form: alpha1, its exact rate, z1 and Q."""
        x1, x2 = x[0], x[1]
        yd, yd_dot, yd_ddot = ref[0], ref[1], ref[2]
        k1 = self.gains[0]
        f1 = self.model.drift(1, x1)
        width = b.upper - b.lower
        width_dot = b.upper_dot - b.lower_dot
        width_ddot = b.upper_ddot - b.lower_ddot
        e = x1 - yd
        z1 = funnel.transform(e, b.lower, b.upper)
        iota = funnel.iota(e, b)
        alpha1 = bs.virtual_control_first(f1, delta_hat[0], yd_dot, z1, iota, width, k1)
        x1_rate = x2 + f1 + delta_hat[0]
        if self.f1_zero:
            f1_rate = 0.0
        else:
            f1_rate = self.model.drift(1, Jet.variable(x1, x1_rate, 1)).c[1]
        # d/dt of alpha1 = yd' - f1 - Delta1_hat + (S' + z1 D')/2 - k1 z1 D/2,
        # Delta1_hat held (see backstepping's module docstring).
        _, alpha1_rate = law.first_step_rates(
            x1_rate,
            f1_rate,
            yd_dot,
            yd_ddot,
            z1,
            width,
            width_dot,
            width_ddot,
            b.lower_dot + b.upper_dot,
            b.lower_ddot + b.upper_ddot,
            k1,
        )
        q = bs.first_step_coupling(z1, width)
        return z1[None, :], alpha1, alpha1_rate, q

    def chain_jet(self, t0, c_lower, c_upper, t, x, ref, delta_hat):
        """Virtual controls alpha_1..alpha_{n-1} and their rates for any n, on jets.

        Returns ``(z_lead, alpha_{n-1}, d alpha_{n-1}/dt, c_n)`` where
        ``z_lead`` stacks z1..z_{n-1} and ``c_n`` is the coupling term the last
        step must cancel.
        """
        n = self.n
        orders = [n - 1 - i for i in range(n)]  # x_{i+1} needs order n-1-i
        xs = [Jet.constant(x[i], orders[i]) for i in range(n)]
        # Taylor coefficients along x_i' = x_{i+1} + f_i(x_i) + Delta_i_hat.
        for k in range(n - 1):
            for i in range(n - 1):
                if orders[i] >= k + 1:
                    rate = xs[i + 1].truncate(k) + self.model.drift(i + 1, xs[i].truncate(k)) + delta_hat[i]
                    xs[i].c[k + 1] = rate.c[k] / (k + 1)
        tau = Jet.variable(t - t0, 1.0, n - 1)
        yd = Jet.from_derivatives(ref[: n + 1])
        b = funnel.bounds(tau, self.rho0, self.rho_inf, self.decay, c_lower, c_upper)
        width = b.upper - b.lower
        e = xs[0] - yd.truncate(n - 1)
        z1 = funnel.transform(e, b.lower, b.upper)
        iota = funnel.iota(e, b)
        alpha = bs.virtual_control_first(
            self.model.drift(1, xs[0]), delta_hat[0], yd.derivative(), z1, iota, width, self.gains[0]
        )
        zs = [z1.value]
        z_prev = z1
        for step in range(2, n):
            z_i = xs[step - 1] - alpha
            c_i = bs.coupling(step, z1, width, z_prev)
            alpha = bs.virtual_control(
                c_i,
                self.gains[step - 1],
                z_i,
                self.model.drift(step, xs[step - 1]),
                delta_hat[step - 1],
                alpha.derivative(),
            )
            zs.append(z_i.value)
            z_prev = z_i
        c_n = bs.coupling(n, z1, width, z_prev)
        c_n = c_n.value if isinstance(c_n, Jet) else c_n
        return np.array(zs), alpha.value, alpha.derivative().value, c_n
