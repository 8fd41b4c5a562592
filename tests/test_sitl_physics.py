"""Tests of the SITL physics ring: integrators, disturbances, plant models."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from sitl.disturbances import (
    DISTURBANCES,
    ConstantDisturbance,
    NoDisturbance,
    PaperDisturbance,
    SinusoidDisturbance,
)
from sitl.dynamics import PLANTS
from sitl.dynamics.chain3 import Chain3Model, Chain3Params, Chain3Plant
from sitl.dynamics.paper_attitude import (
    AttitudeParams,
    PaperAttitudeModel,
    PaperAttitudePlant,
    control_matrix,
    derivative,
    gyroscopic,
    known_drift,
    lumped_disturbance,
)
from sitl.integrators import rk4_step, zoh_step

# Omega is kept small on purpose: with both gyroscopic signs "+" (as printed in
# the paper) the roll/pitch rates couple through a real eigenvalue pair
# +-Jr Omega / Ix (0.77 1/s per rad/s of Omega), so a large Omega makes the
# open-loop test trajectory explode.
OMEGA = 2.0
X0 = np.array([0.1, -0.2, 0.3, 0.5, -0.4, 0.8])
U0 = np.array([0.002, -0.001, 0.003])
T_END = 2.0


def _rk4_trajectory(f, x0, u, dt, t_end):
    n = int(round(t_end / dt))
    xs = np.empty((n + 1, x0.size))
    xs[0] = x0
    x = x0
    for k in range(n):
        x = rk4_step(f, k * dt, x, u, dt)
        xs[k + 1] = x
    return xs


@pytest.fixture(scope="module")
def paper_plant():
    return PaperAttitudePlant(AttitudeParams(rotor_speed_sum_rad_s=OMEGA), PaperDisturbance())


@pytest.fixture(scope="module")
def reference(paper_plant):
    """DOP853 solution on the 1 kHz grid over [0, 2] s."""
    grid = np.arange(2001) * 1e-3
    sol = solve_ivp(
        paper_plant.derivative,
        (0.0, T_END),
        X0,
        method="DOP853",
        rtol=1e-11,
        atol=1e-12,
        t_eval=grid,
        args=(U0,),
    )
    assert sol.success
    return sol.y.T


# ---------------------------------------------------------------- integrators


def test_rk4_matches_dop853_at_1khz(paper_plant, reference):
    xs = _rk4_trajectory(paper_plant.derivative, X0, U0, 1e-3, T_END)
    # RK4's global error is ~C h^4 with C ~ 0.3 here (measured by the
    # convergence test below: 4e-8 at h = 0.02), i.e. ~3e-13 at h = 1e-3. What
    # remains is the reference's own error, ~10 rtol max|x| = 10 * 1e-11 * 2.7.
    # 3e-10 bounds the sum with margin; a lower-order bug would give >= 1e-6.
    assert np.max(np.abs(xs - reference)) < 3e-10


def test_rk4_is_fourth_order(paper_plant, reference):
    # Coarse steps, so RK4's error (>= 2e-9) dwarfs the reference's (~3e-11).
    errors = [
        np.max(np.abs(_rk4_trajectory(paper_plant.derivative, X0, U0, dt, T_END)[-1] - reference[-1]))
        for dt in (0.04, 0.02, 0.01)
    ]
    for coarse, fine in zip(errors, errors[1:]):
        assert 12.0 < coarse / fine < 20.0


@pytest.mark.parametrize("substeps", [1, 2, 5, 10])
def test_zoh_equals_successive_rk4_steps(paper_plant, substeps):
    f, t0, dt = paper_plant.derivative, 0.37, 1e-3
    x_in = X0.copy()
    h = dt / substeps
    expected = X0
    for i in range(substeps):
        expected = rk4_step(f, t0 + i * h, expected, U0, h)
    got = zoh_step(f, t0, x_in, U0, dt, substeps=substeps)
    assert np.array_equal(got, expected)
    assert np.array_equal(x_in, X0)  # input state untouched


@pytest.mark.parametrize(
    "dt, substeps, word",
    [
        (0.0, 1, "dt"),
        (-1e-3, 1, "dt"),
        (math.nan, 1, "dt"),
        (math.inf, 1, "dt"),
        (1e-3, 0, "substeps"),
        (1e-3, -2, "substeps"),
        (1e-3, 2.5, "substeps"),
        (1e-3, True, "substeps"),
    ],
)
def test_zoh_validation(paper_plant, dt, substeps, word):
    with pytest.raises(ValueError, match=word):
        zoh_step(paper_plant.derivative, 0.0, X0, U0, dt, substeps=substeps)


# ---------------------------------------------------------------- paper plant

_IX, _IZ, _L = 7.78e-3, 1.44e-2, 0.33
_C = (0.01, 0.02, 0.03)  # custom inertias, so that (Ix - Iy)/Iz != 0

DERIVATIVE_CASES = [
    pytest.param(
        AttitudeParams(),
        NoDisturbance(),
        0.0,
        [0.1, 0.2, 0.3, 0.0, 0.0, 0.0],
        [0.01, -0.02, 0.03],
        [0.0, 0.0, 0.0, _L / _IX * 0.01, _L / _IX * -0.02, 1.0 / _IZ * 0.03],
        id="inputs-only",
    ),
    pytest.param(
        AttitudeParams(),
        PaperDisturbance(),
        30.0,
        [0.0, 0.0, 0.0, 1.0, 2.0, 3.0],
        [0.0, 0.0, 0.0],
        [
            1.0,
            2.0,
            3.0,
            (_IX - _IZ) / _IX * 2.0 * 3.0 - 0.1 * math.cos(0.5),
            (_IZ - _IX) / _IX * 3.0 * 1.0 + 0.05 * math.sin(0.5),
            0.0 - 0.4 * math.cos(0.6),
        ],
        id="euler-coupling-paper-disturbance",
    ),
    pytest.param(
        AttitudeParams(_C, 0.25, 0.004, 100.0),
        ConstantDisturbance((0.1, 0.2, 0.3)),
        1.0,
        [0.0, 0.0, 0.0, 0.5, -0.2, 0.1],
        [0.001, 0.002, -0.003],
        [
            0.5,
            -0.2,
            0.1,
            (0.02 - 0.03) / 0.01 * (-0.2 * 0.1) + 0.25 / 0.01 * 0.001 + 0.004 / 0.01 * 100.0 * -0.2 + 0.1,
            (0.03 - 0.01) / 0.02 * (0.1 * 0.5) + 0.25 / 0.02 * 0.002 + 0.004 / 0.02 * 100.0 * 0.5 + 0.2,
            (0.01 - 0.02) / 0.03 * (0.5 * -0.2) + 1.0 / 0.03 * -0.003 + 0.3,
        ],
        id="all-terms",
    ),
]


@pytest.mark.parametrize("p, d, t, x, u, expected", DERIVATIVE_CASES)
def test_derivative_by_hand(p, d, t, x, u, expected):
    x, u = np.array(x), np.array(u)
    np.testing.assert_allclose(derivative(t, x, u, p, d), expected, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(PaperAttitudePlant(p, d).derivative(t, x, u), expected, rtol=1e-13, atol=1e-15)
    # The fast path in derivative() must agree with the jet-compatible pieces.
    x2 = x[3:]
    pieces = np.diag(control_matrix(p)) * u + known_drift(x2, p) + lumped_disturbance(t, x, p, d)
    np.testing.assert_allclose(derivative(t, x, u, p, d)[3:], pieces, rtol=1e-14, atol=1e-16)


def test_true_lumped_with_exact_model(paper_plant):
    model = PaperAttitudeModel(paper_plant.p)
    t = 12.3
    lumped = paper_plant.true_lumped(t, X0, U0, model)
    assert lumped.shape == (2, 3)
    assert np.array_equal(lumped[0], np.zeros(3))
    expected = gyroscopic(X0[3:], paper_plant.p) + PaperDisturbance()(t, X0)
    np.testing.assert_allclose(lumped[1], expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(
        lumped[1], lumped_disturbance(t, X0, paper_plant.p, paper_plant.disturbance), rtol=1e-12, atol=1e-15
    )


def test_true_lumped_with_scaled_inertia(paper_plant):
    nominal = paper_plant.p.scaled((1.2, 0.8, 1.1))
    model = PaperAttitudeModel(nominal)
    t = 4.0
    lumped = paper_plant.true_lumped(t, X0, U0, model)
    x2_dot_true = paper_plant.derivative(t, X0, U0)[3:]
    expected = x2_dot_true - (control_matrix(nominal) @ U0 + known_drift(X0[3:], nominal))
    np.testing.assert_allclose(lumped[1], expected, rtol=1e-13, atol=1e-16)
    assert np.array_equal(lumped[0], np.zeros(3))
    # The mismatch must show up, i.e. differ from the exact-model Delta2.
    exact = lumped_disturbance(t, X0, paper_plant.p, paper_plant.disturbance)
    assert np.max(np.abs(lumped[1] - exact)) > 1e-3


def test_scaled_multiplies_inertias():
    p = AttitudeParams(rotor_speed_sum_rad_s=3.0)
    q = p.scaled((2.0, 0.5, 1.5))
    assert q.inertia_kg_m2 == pytest.approx((2 * 7.78e-3, 0.5 * 7.78e-3, 1.5 * 1.44e-2))
    assert (q.arm_length_m, q.rotor_inertia_kg_m2, q.rotor_speed_sum_rad_s) == (0.33, 6e-3, 3.0)
    assert p.inertia_kg_m2 == (7.78e-3, 7.78e-3, 1.44e-2)


@given(
    x=st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6),
    u=st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3),
    scale=st.lists(st.floats(0.5, 2.0), min_size=3, max_size=3),
    t=st.floats(0.0, 100.0),
)
@settings(max_examples=60, deadline=None)
def test_nominal_plus_lumped_is_true_derivative(x, u, scale, t):
    plant = PaperAttitudePlant(AttitudeParams(rotor_speed_sum_rad_s=OMEGA), PaperDisturbance())
    model = PaperAttitudeModel(plant.p.scaled(scale))
    x, u = np.array(x), np.array(u)
    lumped = plant.true_lumped(t, x, u, model)
    nominal = np.concatenate((x[3:] + model.drift(1, x[:3]), model.input_matrix() @ u + model.drift(2, x[3:])))
    np.testing.assert_allclose(nominal + lumped.ravel(), plant.derivative(t, x, u), rtol=1e-12, atol=1e-12)


def test_model_interface():
    p = AttitudeParams()
    model = PaperAttitudeModel(p)
    assert (model.order, model.width) == (2, 3)
    assert model.drift_is_zero(1) and not model.drift_is_zero(2)
    x = np.array([0.3, -0.1, 2.0])
    assert np.array_equal(model.drift(1, x), np.zeros(3))
    assert np.array_equal(model.drift(2, x), known_drift(x, p))
    b = model.input_matrix()
    assert b is model.input_matrix()
    np.testing.assert_allclose(b, np.diag([_L / _IX, _L / _IX, 1.0 / _IZ]))
    with pytest.raises(ValueError):
        b[0, 0] = 1.0  # the cached B is read-only
    with pytest.raises(ValueError, match="subsystem"):
        model.drift(3, x)


@pytest.mark.parametrize("fn", [known_drift, gyroscopic])
def test_batched_evaluation_matches_rows(fn):
    p = AttitudeParams(rotor_speed_sum_rad_s=5.0)
    batch = np.random.default_rng(0).normal(size=(17, 3))
    out = fn(batch, p)
    assert out.shape == (17, 3)
    np.testing.assert_allclose(out, np.array([fn(row, p) for row in batch]), rtol=1e-15, atol=0.0)


class Dual:
    """Minimal first-order jet: value and a directional derivative, elementwise."""

    __array_ufunc__ = None  # make ndarray * Dual defer to Dual.__rmul__

    def __init__(self, v, d):
        self.v, self.d = np.asarray(v, dtype=float), np.asarray(d, dtype=float)

    @staticmethod
    def _lift(o):
        return o if isinstance(o, Dual) else Dual(o, np.zeros(np.shape(o)))

    def __getitem__(self, key):
        return Dual(self.v[key], self.d[key])

    def __add__(self, o):
        o = self._lift(o)
        return Dual(self.v + o.v, self.d + o.d)

    __radd__ = __add__

    def __sub__(self, o):
        o = self._lift(o)
        return Dual(self.v - o.v, self.d - o.d)

    def __rsub__(self, o):
        return self._lift(o) - self

    def __mul__(self, o):
        o = self._lift(o)
        return Dual(self.v * o.v, self.v * o.d + self.d * o.v)

    __rmul__ = __mul__


JET_CASES = [
    pytest.param(lambda z: known_drift(z, AttitudeParams()), 3, id="paper-f2"),
    pytest.param(lambda z: gyroscopic(z, AttitudeParams(rotor_speed_sum_rad_s=7.0)), 3, id="paper-gyro"),
    pytest.param(lambda z: PaperAttitudeModel().drift(1, z), 3, id="paper-f1"),
    pytest.param(lambda z: Chain3Model().drift(1, z), 2, id="chain3-f1"),
    pytest.param(lambda z: Chain3Model().drift(2, z), 2, id="chain3-f2"),
    pytest.param(lambda z: Chain3Model().drift(3, z), 2, id="chain3-f3"),
]


@pytest.mark.parametrize("fn, m", JET_CASES)
def test_known_parts_accept_jets(fn, m):
    rng = np.random.default_rng(1)
    x, v = rng.normal(size=m), rng.normal(size=m)
    out = fn(Dual(x, v))
    assert isinstance(out, Dual)
    np.testing.assert_allclose(out.v, fn(x), rtol=1e-15, atol=0.0)
    h = 1e-6
    np.testing.assert_allclose(out.d, (fn(x + h * v) - fn(x - h * v)) / (2 * h), rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"inertia_kg_m2": (-1e-3, 7.78e-3, 1.44e-2)}, "inertia_kg_m2"),
        ({"inertia_kg_m2": (7.78e-3, math.nan, 1.44e-2)}, "inertia_kg_m2"),
        ({"inertia_kg_m2": (7.78e-3, 1.44e-2)}, "inertia_kg_m2"),
        ({"inertia_kg_m2": (1.0, 1.0, 1.0, 1.0)}, "inertia_kg_m2"),
        ({"arm_length_m": 0.0}, "arm_length_m"),
        ({"arm_length_m": math.nan}, "arm_length_m"),
        ({"rotor_inertia_kg_m2": -1e-4}, "rotor_inertia_kg_m2"),
        ({"rotor_speed_sum_rad_s": math.inf}, "rotor_speed_sum_rad_s"),
        ({"rotor_speed_sum_rad_s": math.nan}, "rotor_speed_sum_rad_s"),
    ],
)
def test_attitude_params_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        AttitudeParams(**kwargs)


@pytest.mark.parametrize("scale", [(1.0, 1.0), (1.0, -1.0, 1.0), (1.0, math.nan, 1.0)])
def test_scaled_validation(scale):
    with pytest.raises(ValueError, match="inertia_scale"):
        AttitudeParams().scaled(scale)


def test_params_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        AttitudeParams().arm_length_m = 1.0  # type: ignore[misc]


def test_plant_rejects_wrong_width_disturbance():
    with pytest.raises(ValueError, match="shape"):
        PaperAttitudePlant(AttitudeParams(), NoDisturbance(width=2))
    with pytest.raises(ValueError, match="shape"):
        Chain3Plant(Chain3Params(), PaperDisturbance())


# ---------------------------------------------------------------- chain3

XC = np.array([0.4, -0.3, 0.2, 0.7, -0.5, 0.1])
UC = np.array([0.3, -0.2])


def _chain3_nominal(model, x, u):
    x1, x2, x3 = x[0:2], x[2:4], x[4:6]
    return np.concatenate(
        (x2 + model.drift(1, x1), x3 + model.drift(2, x2), model.input_matrix() @ u + model.drift(3, x3))
    )


@pytest.mark.parametrize(
    "disturbance", [None, ConstantDisturbance((0.1, -0.2))], ids=["no-external", "constant-external"]
)
def test_chain3_consistency(disturbance):
    params = Chain3Params()
    plant, model = Chain3Plant(params, disturbance), Chain3Model(params)
    t = 2.5
    xdot = plant.derivative(t, XC, UC)
    assert xdot.shape == (6,)
    lumped = plant.true_lumped(t, XC, UC, model)
    assert lumped.shape == (3, 2)
    np.testing.assert_allclose(lumped, plant.lumped(t, XC), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(_chain3_nominal(model, XC, UC) + lumped.ravel(), xdot, rtol=1e-13, atol=1e-14)
    assert np.array_equal(lumped[0], np.zeros(2))
    assert np.max(np.abs(lumped[1:])) > 0.01


def test_chain3_lumped_by_hand():
    t = 1.0
    x1, x2, x3 = XC[0:2], XC[2:4], XC[4:6]
    d2 = 0.2 * math.sin(0.7) * np.array([1.0, -1.0]) + 0.1 * np.tanh(x2)
    d3 = np.array([0.5 * math.cos(1.3), -0.4 * math.sin(1.0)]) + 0.2 * np.tanh(x3[::-1]) + 0.1 * np.sin(x1)
    plant = Chain3Plant(Chain3Params(disturbance_scale=0.5))
    np.testing.assert_allclose(plant.lumped(t, XC), [[0.0, 0.0], 0.5 * d2, 0.5 * d3], rtol=1e-14, atol=1e-16)
    assert np.array_equal(Chain3Plant(Chain3Params(disturbance_scale=0.0)).lumped(t, XC), np.zeros((3, 2)))


def test_chain3_true_lumped_sees_model_mismatch():
    plant = Chain3Plant(Chain3Params())
    model = Chain3Model(Chain3Params(b=((1.8, 0.4), (-0.2, 1.6))))
    lumped = plant.true_lumped(0.0, XC, UC, model)
    expected = plant.lumped(0.0, XC)[2] + (plant.params.b_matrix - model.input_matrix()) @ UC
    np.testing.assert_allclose(lumped[2], expected, rtol=1e-12, atol=1e-14)


def test_chain3_b_split():
    b = Chain3Model().input_matrix()
    assert not np.allclose(b, b.T)
    assert np.linalg.eigvalsh(0.5 * (b + b.T)).min() > 0.0


def test_chain3_model_interface():
    model = Chain3Model()
    assert (model.order, model.width) == (3, 2)
    assert not any(model.drift_is_zero(i) for i in (1, 2, 3))
    with pytest.raises(ValueError, match="subsystem"):
        model.drift(4, np.zeros(2))
    batch = np.random.default_rng(2).normal(size=(9, 2))
    for i in (1, 2, 3):
        np.testing.assert_allclose(
            model.drift(i, batch), np.array([model.drift(i, r) for r in batch]), rtol=1e-15, atol=0.0
        )


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"b": ((1.0, 0.0), (0.0, 1.0), (0.0, 0.0))}, "b"),
        ({"b": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))}, "b"),
        ({"b": ((1.0, math.nan), (0.0, 1.0))}, "b"),
        ({"b": ((1.0, 0.0), (0.0, -1.0))}, "b"),
        ({"disturbance_scale": -0.1}, "disturbance_scale"),
        ({"disturbance_scale": math.inf}, "disturbance_scale"),
    ],
)
def test_chain3_params_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Chain3Params(**kwargs)


# ---------------------------------------------------------------- registry


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_plant_registry_builds(name):
    entry = PLANTS[name]
    params = entry.params()
    plant, model = entry.plant(params, None), entry.model(params)
    n, m = plant.order, plant.width
    assert (model.order, model.width) == (n, m)
    assert plant.state_size == n * m
    x, u = np.full(plant.state_size, 0.1), np.full(m, 0.01)
    assert plant.derivative(0.0, x, u).shape == (n * m,)
    assert plant.true_lumped(0.0, x, u, model).shape == (n, m)
    assert model.input_matrix().shape == (m, m)


def test_plant_registry_names():
    assert set(PLANTS) == {"paper_attitude", "chain3"}


# ---------------------------------------------------------------- disturbances


@pytest.mark.parametrize(
    "t, expected",
    [
        (0.0, [-0.1, 0.0, -0.4]),
        (30.0, [-0.1 * math.cos(0.5), 0.05 * math.sin(0.5), -0.4 * math.cos(0.6)]),
    ],
)
def test_paper_disturbance_values(t, expected):
    d = PaperDisturbance()
    assert d.width == 3
    np.testing.assert_allclose(d(t, X0), expected, rtol=1e-15, atol=1e-17)


@pytest.mark.parametrize(
    "model, t, expected",
    [
        (NoDisturbance(), 5.0, [0.0, 0.0, 0.0]),
        (NoDisturbance(width=2), 5.0, [0.0, 0.0]),
        (ConstantDisturbance([0.1, -0.2]), 5.0, [0.1, -0.2]),
        (SinusoidDisturbance((1.0, 2.0), (0.5, 2.0), (0.0, 0.25)), 2.0, [math.sin(1.0), 2.0 * math.sin(4.25)]),
    ],
)
def test_other_disturbances(model, t, expected):
    out = model(t, X0)
    assert model.width == len(expected)
    np.testing.assert_allclose(out, expected, rtol=1e-15, atol=0.0)
    out += 1.0  # mutating a result must not change the model
    np.testing.assert_allclose(model(t, X0), expected, rtol=1e-15, atol=0.0)


def test_disturbance_fields_are_tuples():
    assert ConstantDisturbance([1, 2]).value == (1.0, 2.0)
    assert isinstance(SinusoidDisturbance([1.0], [1.0], [0.0]).phase_rad, tuple)


def test_disturbance_registry():
    assert DISTURBANCES == {
        "none": NoDisturbance,
        "paper": PaperDisturbance,
        "constant": ConstantDisturbance,
        "sinusoid": SinusoidDisturbance,
    }


@pytest.mark.parametrize(
    "cls, kwargs, field",
    [
        (NoDisturbance, {"width": 0}, "width"),
        (NoDisturbance, {"width": 2.5}, "width"),
        (PaperDisturbance, {"amplitude": (0.1, 0.2)}, "amplitude"),
        (PaperDisturbance, {"frequency_rad_s": (0.1, math.nan, 0.1)}, "frequency_rad_s"),
        (ConstantDisturbance, {"value": ()}, "value"),
        (ConstantDisturbance, {"value": (0.1, math.inf)}, "value"),
        (ConstantDisturbance, {"value": 0.1}, "value"),
        (
            SinusoidDisturbance,
            {"amplitude": (1.0,), "frequency_rad_s": (1.0, 2.0), "phase_rad": (0.0,)},
            "frequency_rad_s",
        ),
        (SinusoidDisturbance, {"amplitude": (1.0,), "frequency_rad_s": (1.0,), "phase_rad": (math.nan,)}, "phase_rad"),
    ],
)
def test_disturbance_validation(cls, kwargs, field):
    with pytest.raises(ValueError, match=field):
        cls(**kwargs)
