"""The derived backstepping laws make dV_n/dt equal the right side of (49).

For random states inside the funnel, V_n (eq. 45) is differentiated by a
central difference along the closed-loop vector field, with the disturbance
known exactly (Delta_i_hat = Delta_i; Delta_1..Delta_{n-1} constant, so that
holding them in the jets is exact, Delta_n time- and state-varying). The
result must equal -sum k1 z1^2/(1 - z1^2) - sum_j z_j^T k_j z_j. The same check
with the printed (33), (39) or (48) fails, which shows the test discriminates.
With saturation the identity gains the two terms the derivation leaves,
z_n^T b g(v) (eq. 65) and c_n^T gamma (the cross term of step n-1 with the
gamma in z_n, which the paper's (63) drops).
"""

from __future__ import annotations

import numpy as np
import pytest

from ppc_mav.control import backstepping as bs
from ppc_mav.control import funnel, saturation
from ppc_mav.control.params import ObserverParams, PerformanceParams, PPCParams, SaturationParams
from ppc_mav.control.ppc import PPCController
from ppc_mav.trajectories import SumOfSines
from sitl.dynamics.chain3 import Chain3Model, Chain3Params
from sitl.dynamics.paper_attitude import AttitudeParams, PaperAttitudeModel

H = 1e-6  # central-difference step along the flow (s)


def make_controller(n, law="inverse", sat=False, gamma_in_error=True, closed_form=True):
    if n == 2:
        model = PaperAttitudeModel(AttitudeParams(rotor_speed_sum_rad_s=1.0))
        m = 3
        gains = ((3.0, 2.5, 4.0), (6.0, 5.5, 4.2))
        ref = SumOfSines(amplitude=((0.25,), (0.25,), (1.0, 0.5)), frequency_rad_s=((1.0,), (1.3,), (1.0, 10 / 7)))
    else:
        model = Chain3Model(Chain3Params())
        m = 2
        gains = ((2.0, 3.0), (4.0, 3.5), (5.0, 6.0))
        ref = SumOfSines(amplitude=((0.3,), (0.2, 0.1)), frequency_rad_s=((1.1,), (0.7, 2.0)))
    perf = PerformanceParams(
        rho0=(2.0,) * m,
        rho_inf=(0.3,) * m,
        decay_per_s=(0.8,) * m,
        # asymmetric, so that the printed (33) does not vanish by symmetry
        sigma_lower=(0.5,) * m,
        sigma_upper=(1.5,) * m,
    )
    obs = ObserverParams(
        observed=(False,) * n,
        nu=(1.0,) * m,
        k0=(0.1,) * m,
        learning_rate=(1.0,) * m,
        sigma_mod=(0.1,) * m,
    )
    params = PPCParams(
        gains=gains,
        performance=perf,
        observer=obs,
        law=law,
        saturation=SaturationParams(enabled=sat, bound=0.3, gamma_in_error=gamma_in_error),
    )
    return PPCController(params, model, closed_form=closed_form), ref


def lumped(n, m, t, X, consts):
    """Delta_1..Delta_{n-1} constant, Delta_n(t, X) varying."""
    d = np.vstack([consts, (0.3 * np.sin(2.0 * t) + 0.1 * np.tanh(X[-1]))[None, :]])
    return d


def closed_loop(ctrl, ref, state, consts, t, X, gamma):
    """(dX/dt, dgamma/dt, z, v, Delta) of the continuous-time closed loop."""
    n, m = ctrl.n, ctrl.m
    r = ref.derivatives(t, n)
    delta = lumped(n, m, t, X, consts)
    v, z, _ = ctrl.law(state, t, X, r, delta, gamma)
    u = saturation.saturate(v, ctrl.u_bound) if ctrl.saturated else v
    dX = np.empty_like(X)
    for i in range(n - 1):
        dX[i] = X[i + 1] + ctrl.model.drift(i + 1, X[i]) + delta[i]
    dX[-1] = ctrl.b @ u + ctrl.model.drift(n, X[-1]) + delta[-1]
    dgamma = saturation.gamma_rate(gamma, v, ctrl.u_bound, ctrl.b) if ctrl.saturated else np.zeros(m)
    return dX, dgamma, z, v


def random_point(ctrl, ref, rng):
    """A time, a state with |z1| < 0.9 and a compensator state; and the funnel."""
    n, m = ctrl.n, ctrl.m
    e0_sign = rng.choice([-1.0, 1.0], size=m)
    c_lower, c_upper = funnel.bound_scales(e0_sign, ctrl.sigma_lower, ctrl.sigma_upper)
    x0 = np.zeros((n, m))
    state = ctrl.init(0.0, x0 + np.vstack([ref.derivatives(0.0, 0)[:1], np.zeros((n - 1, m))]), ref.derivatives(0.0, n))
    state = state._replace(c_lower=c_lower, c_upper=c_upper)
    t = rng.uniform(0.0, 3.0)
    b = funnel.bounds(t, ctrl.rho0, ctrl.rho_inf, ctrl.decay, c_lower, c_upper)
    z1 = rng.uniform(-0.9, 0.9, size=m)
    X = rng.normal(0.0, 0.5, size=(n, m))
    X[0] = ref.derivatives(t, 0)[0] + funnel.inverse_transform(z1, b.lower, b.upper)
    gamma = rng.normal(0.0, 0.2, size=m) if ctrl.saturated else np.zeros(m)
    consts = rng.normal(0.0, 0.3, size=(n - 1, m))
    return state, t, X, gamma, consts


def flow_derivative_of_v(ctrl, ref, state, consts, t, X, gamma):
    dX, dgamma, z, v = closed_loop(ctrl, ref, state, consts, t, X, gamma)

    def V(s):
        _, _, zz, _ = closed_loop(ctrl, ref, state, consts, t + s, X + s * dX, gamma + s * dgamma)
        return bs.barrier_lyapunov(zz)

    return (V(H) - V(-H)) / (2 * H), z, v


def expected_rate(ctrl, z, v, gamma, t, X):
    rhs = bs.lyapunov_rate_bound(z, ctrl.gains)
    if ctrl.saturated:
        g = saturation.residual(v, ctrl.u_bound)
        b = funnel.bounds(t, ctrl.rho0, ctrl.rho_inf, ctrl.decay, *_scales(ctrl))
        rhs += z[-1] @ ctrl.b @ g
        rhs += _coupling(ctrl, z, b) @ gamma
    return rhs


_SCALES = {}


def _scales(ctrl):
    return _SCALES[id(ctrl)]


def _coupling(ctrl, z, b):
    if ctrl.n == 2:
        return bs.first_step_coupling(z[0], b.upper - b.lower)
    return z[-2]


def check_identity(ctrl, ref, seed, points=12):
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(points):
        state, t, X, gamma, consts = random_point(ctrl, ref, rng)
        _SCALES[id(ctrl)] = (state.c_lower, state.c_upper)
        measured, z, v = flow_derivative_of_v(ctrl, ref, state, consts, t, X, gamma)
        expected = expected_rate(ctrl, z, v, gamma, t, X)
        scale = max(1.0, abs(expected))
        worst = max(worst, abs(measured - expected) / scale)
    return worst


CASES = [
    pytest.param(2, "inverse", True, id="n2-inverse-closed-form"),
    pytest.param(2, "inverse", False, id="n2-inverse-jets"),
    pytest.param(2, "projection", True, id="n2-projection"),
    pytest.param(3, "inverse", False, id="n3-inverse"),
    pytest.param(3, "projection", False, id="n3-projection"),
]


@pytest.mark.parametrize("n,law,closed_form", CASES)
def test_rate_of_v_equals_right_side_of_49(n, law, closed_form):
    ctrl, ref = make_controller(n, law=law, closed_form=closed_form)
    assert check_identity(ctrl, ref, seed=n) < 1e-5


@pytest.mark.parametrize("n", [2, 3])
def test_rate_of_v_with_saturation_has_the_two_residual_terms(n):
    ctrl, ref = make_controller(n, law="inverse", sat=True, closed_form=False)
    assert check_identity(ctrl, ref, seed=10 + n) < 1e-5


def test_other_gamma_definition_breaks_the_saturation_identity():
    ctrl, ref = make_controller(2, law="inverse", sat=True, gamma_in_error=False, closed_form=False)
    assert check_identity(ctrl, ref, seed=21) > 1e-2


@pytest.mark.parametrize("n", [2, 3])
def test_printed_virtual_control_33_fails(monkeypatch, n):
    ctrl, ref = make_controller(n, closed_form=False)
    original = bs.virtual_control_first
    holder = {}

    def printed(f1, delta1_hat, yd_dot, z1, iota, width, k1):
        b = holder["bounds"]
        return -f1 - delta1_hat + yd_dot + 0.5 * k1 * z1 * (b.lower + b.upper) + 0.5 * iota * width

    original_bounds = funnel.bounds

    def capturing_bounds(*args, **kwargs):
        b = original_bounds(*args, **kwargs)
        holder["bounds"] = b
        return b

    monkeypatch.setattr(funnel, "bounds", capturing_bounds)
    monkeypatch.setattr(bs, "virtual_control_first", printed)
    assert check_identity(ctrl, ref, seed=30 + n) > 1e-2
    monkeypatch.setattr(bs, "virtual_control_first", original)
    assert check_identity(ctrl, ref, seed=30 + n) < 1e-5


@pytest.mark.parametrize(
    "printed_q",
    [
        pytest.param(lambda z1, width: z1 / (width * (1.0 - z1 * z1)), id="Q-without-factor-2"),
        pytest.param(lambda z1, width: z1, id="minus-z1-in-48"),
    ],
)
@pytest.mark.parametrize("n", [2, 3])
def test_printed_coupling_fails(monkeypatch, printed_q, n):
    ctrl, ref = make_controller(n, closed_form=False)
    monkeypatch.setattr(bs, "first_step_coupling", printed_q)
    assert check_identity(ctrl, ref, seed=40 + n) > 1e-2


def test_closed_form_and_jets_agree_for_n2():
    fast, ref = make_controller(2, closed_form=True)
    slow, _ = make_controller(2, closed_form=False)
    rng = np.random.default_rng(5)
    for _ in range(20):
        state, t, X, gamma, consts = random_point(fast, ref, rng)
        delta = lumped(2, 3, t, X, consts)
        r = ref.derivatives(t, 2)
        v1, z1, _ = fast.law(state, t, X, r, delta, gamma)
        v2, z2, _ = slow.law(state, t, X, r, delta, gamma)
        np.testing.assert_allclose(v1, v2, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(z1, z2, rtol=1e-10, atol=1e-12)


# ---------------------------------------------------------------------------
# The terms the proofs drop. (49)/(51) are written with Delta_hat = Delta; with
# an observer error eps_i = Delta_i - Delta_i_hat the exact rate gains
#   Q^T eps_1 + z_2^T (eps_2 - (d alpha_1 / d x_1) eps_1)        (n = 2)
# where Q = 2 z1 / (D (1 - z1^2)) (step 1 sees 2 eps_1 / D in dz1/dt) and
# d alpha_1 / d x_1 = diag(D'/D - k1) (alpha_1' is computed along the model
# flow x_1' = x_2 + f_1 + Delta_1_hat, not the true one). Neither term has a
# sign, so (51)'s bound needs the observer error bounded as well (Theorem 2).


def _rate_with_observer_error(ctrl, ref, state, consts, t, X, eps):
    """dV/dt along the true flow (Delta) when the law is given Delta - eps."""

    def flow(s, dX=None):
        tt = t + s
        XX = X if dX is None else X + s * dX
        delta = lumped(ctrl.n, ctrl.m, tt, XX, consts)
        v, z, _ = ctrl.law(state, tt, XX, ref.derivatives(tt, ctrl.n), delta - eps, np.zeros(ctrl.m))
        out = np.empty_like(XX)
        for i in range(ctrl.n - 1):
            out[i] = XX[i + 1] + ctrl.model.drift(i + 1, XX[i]) + delta[i]
        out[-1] = ctrl.b @ v + ctrl.model.drift(ctrl.n, XX[-1]) + delta[-1]
        return out, z

    dX, z = flow(0.0)
    rate = (bs.barrier_lyapunov(flow(H, dX)[1]) - bs.barrier_lyapunov(flow(-H, dX)[1])) / (2 * H)
    return rate, z


@pytest.mark.parametrize("which", ["eps2", "eps1", "both"])
def test_the_observer_error_terms_that_49_and_51_drop(which):
    ctrl, ref = make_controller(2, law="inverse", closed_form=False)
    rng = np.random.default_rng(77)
    worst_with = worst_without = 0.0
    for _ in range(12):
        state, t, X, _, consts = random_point(ctrl, ref, rng)
        eps = np.zeros((2, 3))
        if which in ("eps1", "both"):
            eps[0] = rng.normal(0.0, 0.3, size=3)
        if which in ("eps2", "both"):
            eps[1] = rng.normal(0.0, 0.3, size=3)
        measured, z = _rate_with_observer_error(ctrl, ref, state, consts, t, X, eps)
        b = funnel.bounds(t, ctrl.rho0, ctrl.rho_inf, ctrl.decay, state.c_lower, state.c_upper)
        width, width_d = b.upper - b.lower, b.upper_dot - b.lower_dot
        k1 = np.asarray(ctrl.gains[0])
        printed = bs.lyapunov_rate_bound(z, ctrl.gains)  # (49) as the paper writes it
        dropped = bs.first_step_coupling(z[0], width) @ eps[0] + z[1] @ (eps[1] - (width_d / width - k1) * eps[0])
        scale = max(1.0, abs(printed + dropped))
        worst_with = max(worst_with, abs(measured - printed - dropped) / scale)
        worst_without = max(worst_without, abs(measured - printed) / scale)
    assert worst_with < 1e-5  # the identity with the dropped terms is exact
    assert worst_without > 1e-2  # and without them it is not


def test_the_set_of_55_needs_plus_c_over_rho():
    """A V that meets dV/dt = -rho V + C with equality (the worst case Lemma 4
    allows), started below C/rho: V rises to C/rho, and z1 with it. The
    corrected (55) contains that z1 at every time; the printed V(0) - C/rho
    gives no real bound at all, and with V(0) just above C/rho it gives one
    that the same trajectory breaks."""
    rho, c = 2.0, 1.0
    t = np.linspace(0.0, 10.0, 2001)
    for v0 in (0.1, 0.6):
        v = (v0 - c / rho) * np.exp(-rho * t) + c / rho
        z1 = np.sqrt(1.0 - np.exp(-2.0 * v))  # the z1 with V = (1/2) ln(1/(1 - z1^2))
        assert np.all(z1 <= bs.z1_ultimate_bound(v0, c, rho) + 1e-15)
        with np.errstate(invalid="ignore"):
            printed = np.sqrt(1.0 - np.exp(-2.0 * (v0 - c / rho)))
        assert np.isnan(printed) if v0 < c / rho else np.max(z1) > printed


@pytest.mark.parametrize("e0_sign", [1.0, -1.0])
@pytest.mark.parametrize("sigma", [(0.5, 1.5), (1.5, 0.5), (1.0, 1.0)])
def test_the_printed_33_term_is_the_derived_one_scaled_by_r(sigma, e0_sign):
    """What exactly is wrong with (33)'s ``+k1 z1 (chi1 + chi2)/2``: it is the
    derived ``-k1 z1 (chi2 - chi1)/2`` times r = (sigma_1 - sigma_2)/(sigma_1 +
    sigma_2) sign(e0); |r| < 1 always, and r > 0 (the stabilising sign) only
    for one ordering of sigma_1, sigma_2 given sign(e0)."""
    s1, s2 = sigma
    c_lower, c_upper = funnel.bound_scales(np.array([e0_sign]), np.array([s1]), np.array([s2]))
    b = funnel.bounds(0.7, np.array([2.0]), np.array([0.3]), np.array([0.8]), c_lower, c_upper)
    k1, z1 = 3.0, 0.4
    zero = np.zeros(1)
    derived = bs.virtual_control_first(zero, zero, zero, z1, zero, b.upper - b.lower, k1) - bs.virtual_control_first(
        zero, zero, zero, 0.0, zero, b.upper - b.lower, k1
    )  # its k1 term alone
    printed = 0.5 * k1 * z1 * (b.lower + b.upper)
    r = (s1 - s2) / (s1 + s2) * e0_sign
    np.testing.assert_allclose(printed, r * derived, rtol=1e-12, atol=1e-15)
    assert abs(r) < 1.0
