"""Quadrotor attitude plant of Wang, Wang & Sun (FITEE 2021), eqs. (72)-(74).

State X = [phi, theta, psi, phi_dot, theta_dot, psi_dot] = [x1 (rad), x2 (rad/s)],
input u = [u_phi, u_theta, u_psi] (u_phi, u_theta in N, as l u is the torque; u_psi in N m):

    phi_dd   = (Iy - Iz)/Ix theta_d psi_d + l/Ix u_phi   + Jr/Ix Omega theta_d + d21(t)
    theta_dd = (Iz - Ix)/Iy psi_d phi_d   + l/Iy u_theta + Jr/Iy Omega phi_d   + d22(t)
    psi_dd   = (Ix - Iy)/Iz phi_d theta_d + 1/Iz u_psi                         + d23(t)   (72)

(both gyroscopic terms with a plus sign, as printed; ``AttitudeParams.gyroscopic_signs``
= (-1, +1) gives the physical signs instead). Strict-feedback form (73)-(74):

    x1' = x2 + f1 + Delta1,           f1 = 0, Delta1 = 0
    x2' = B u + f2(x2) + Delta2,      B = diag(l/Ix, l/Iy, 1/Iz)
    f2(x2) = [(Iy-Iz)/Ix x22 x23, (Iz-Ix)/Iy x23 x21, (Ix-Iy)/Iz x21 x22]
    Delta2 = [Jr/Ix Omega x22 + d21, Jr/Iy Omega x21 + d22, d23]

``known_drift`` and ``gyroscopic`` use only elementwise arithmetic and trailing-axis
fancy indexing, so they accept batched arrays (..., 3) and the controller's
Taylor-series jet objects as well as plain vectors.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from ..checks import positive_triple, readonly, real
from ..disturbances import (
    ConstantDisturbance,
    NoDisturbance,
    PaperDisturbance,
    SinusoidDisturbance,
    cosine,
    phased_sine,
    sine,
)
from ..integrators import rk4_substeps

__all__ = [
    "AttitudeParams",
    "control_matrix",
    "known_drift",
    "known_drift_axis",
    "acceleration_axis",
    "gyroscopic",
    "derivative",
    "lumped_disturbance",
    "PaperAttitudeModel",
    "PaperAttitudePlant",
    "strict_feedback_residual",
]

Disturbance = Callable[[float, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class AttitudeParams:
    """Physical parameters of eq. (72); paper values by default (except Omega).

    Attributes:
        inertia_kg_m2: (Ix, Iy, Iz), kg m^2, each > 0.
        arm_length_m: l, m, > 0.
        rotor_inertia_kg_m2: Jr, kg m^2, >= 0.
        rotor_speed_sum_rad_s: Omega, the signed rotor-speed combination
            (Omega2 + Omega4 - Omega1 - Omega3 in the usual convention), rad/s;
            0.0 here, the configuration supplies the flight value.
        gyroscopic_signs: signs of the roll and pitch gyroscopic terms,
            each +1 or -1. (+1, +1) is (72) as printed, which couples the
            roll and pitch rates into a real, unstable eigenvalue pair
            +-Jr Omega / Ix; (-1, +1) is the physical rotor gyroscopic
            torque (-Jr Omega theta_d on roll, +Jr Omega phi_d on pitch, as in
            the standard rigid-body quadrotor model), a rotation of the rate
            vector, eigenvalues +-i Jr Omega / Ix.
    """

    inertia_kg_m2: tuple[float, float, float] = (7.78e-3, 7.78e-3, 1.44e-2)
    arm_length_m: float = 0.33
    rotor_inertia_kg_m2: float = 6e-3
    rotor_speed_sum_rad_s: float = 0.0
    gyroscopic_signs: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "inertia_kg_m2", positive_triple("inertia_kg_m2", self.inertia_kg_m2))
        arm = real("arm_length_m", self.arm_length_m)
        if arm <= 0.0:
            raise ValueError(f"arm_length_m must be > 0, got {self.arm_length_m!r}")
        jr = real("rotor_inertia_kg_m2", self.rotor_inertia_kg_m2)
        if jr < 0.0:
            raise ValueError(f"rotor_inertia_kg_m2 must be >= 0, got {self.rotor_inertia_kg_m2!r}")
        omega = real("rotor_speed_sum_rad_s", self.rotor_speed_sum_rad_s)
        object.__setattr__(self, "arm_length_m", arm)
        object.__setattr__(self, "rotor_inertia_kg_m2", jr)
        object.__setattr__(self, "rotor_speed_sum_rad_s", omega)
        signs = tuple(float(x) for x in self.gyroscopic_signs)
        if len(signs) != 2 or any(x not in (-1.0, 1.0) for x in signs):
            raise ValueError(f"gyroscopic_signs must be two of +1 or -1, got {self.gyroscopic_signs!r}")
        object.__setattr__(self, "gyroscopic_signs", signs)

    def scaled(self, inertia_scale: tuple[float, float, float]) -> AttitudeParams:
        """Copy with (Ix, Iy, Iz) multiplied elementwise by ``inertia_scale`` (each > 0).

        Used to give the controller's model different inertias from the plant
        (parametric uncertainty).
        """
        s = positive_triple("inertia_scale", inertia_scale)
        return replace(self, inertia_kg_m2=tuple(i * k for i, k in zip(self.inertia_kg_m2, s)))

    # Derived coefficient vectors, read-only and cached: the plant evaluates
    # them four times per RK4 step.
    @cached_property
    def input_gains(self) -> np.ndarray:
        """diag(B) = [l/Ix, l/Iy, 1/Iz], shape (3,), 1/(kg m) resp. 1/(kg m^2)."""
        ix, iy, iz = self.inertia_kg_m2
        l = self.arm_length_m
        return readonly(np.array([l / ix, l / iy, 1.0 / iz]))

    @cached_property
    def drift_coefficients(self) -> np.ndarray:
        """[(Iy-Iz)/Ix, (Iz-Ix)/Iy, (Ix-Iy)/Iz], shape (3,), dimensionless."""
        ix, iy, iz = self.inertia_kg_m2
        return readonly(np.array([(iy - iz) / ix, (iz - ix) / iy, (ix - iy) / iz]))

    @cached_property
    def gyro_coefficients(self) -> np.ndarray:
        """[s1 Jr Omega/Ix, s2 Jr Omega/Iy, 0], shape (3,), 1/s (s: ``gyroscopic_signs``)."""
        ix, iy, _ = self.inertia_kg_m2
        jw = self.rotor_inertia_kg_m2 * self.rotor_speed_sum_rad_s
        s1, s2 = self.gyroscopic_signs
        return readonly(np.array([s1 * jw / ix, s2 * jw / iy, 0.0]))


_I120 = readonly(np.array([1, 2, 0]))
_I201 = readonly(np.array([2, 0, 1]))
_I102 = readonly(np.array([1, 0, 2]))


def control_matrix(p: AttitudeParams) -> np.ndarray:
    """B = diag(l/Ix, l/Iy, 1/Iz) of eq. (73), a new (3, 3) ndarray."""
    return np.diag(p.input_gains)


def known_drift(x2, p: AttitudeParams):
    """f2(x2) of eq. (74): [(Iy-Iz)/Ix x22 x23, (Iz-Ix)/Iy x23 x21, (Ix-Iy)/Iz x21 x22], rad/s^2.

    ``x2``: rates (..., 3) in rad/s, an ndarray or a jet (see module docstring).
    The coefficient vector multiplies last so the jet's own ``__mul__`` runs.
    """
    return known_drift_axis(x2[..., [1, 2, 0]], x2[..., [2, 0, 1]], p.drift_coefficients)


def known_drift_axis(rate_a, rate_b, coefficient):
    """One channel of f2, eq. (74): ``coefficient`` ((Iy-Iz)/Ix for roll) times
    the product of the other two rates (theta_d psi_d for roll), rad/s^2.
    Plain arithmetic: numpy, jets and the compiled kernels call it."""
    return rate_a * rate_b * coefficient


def acceleration_axis(gain, u, rate_a, rate_b, drift, rate_g, gyro, d):
    """One channel of x2' in eq. (72): B u + f2 + gyroscopic + d, added in that
    order (``gain`` = l/I, ``drift`` and ``gyro`` the coefficients of
    :class:`AttitudeParams`, ``rate_g`` the rate the gyroscopic term takes),
    rad/s^2. Plain arithmetic: :func:`derivative` calls it on arrays, the
    compiled lanes on floats."""
    return gain * u + known_drift_axis(rate_a, rate_b, drift) + rate_g * gyro + d


def gyroscopic(x2, p: AttitudeParams):
    """Gyroscopic part of Delta2, eq. (74): [s1 Jr/Ix Omega x22, s2 Jr/Iy Omega x21, 0], rad/s^2,
    with (s1, s2) = ``p.gyroscopic_signs`` ((+1, +1) as printed).

    ``x2``: rates (..., 3) in rad/s, an ndarray or a jet.
    """
    return x2[..., [1, 0, 2]] * p.gyro_coefficients


def lumped_disturbance(t: float, x: np.ndarray, p: AttitudeParams, disturbance: Disturbance) -> np.ndarray:
    """Delta2(t, x) of eq. (74) for params ``p``: gyroscopic(x2) + d(t, x), shape (3,), rad/s^2.

    This is the true Delta2 seen by a controller whose model has exactly ``p``.
    """
    x = np.asarray(x, dtype=float)
    return gyroscopic(x[3:], p) + disturbance(t, x)


def derivative(t: float, x: np.ndarray, u: np.ndarray, p: AttitudeParams, disturbance: Disturbance) -> np.ndarray:
    """X' of eqs. (72)-(74): [x2, B u + f2(x2) + Delta2(t, x)], a new (6,) ndarray.

    Args:
        t: time, s.
        x: state (6,), [rad, rad/s].
        u: input (3,).
        p: plant parameters.
        disturbance: ``d(t, x) -> (3,)``, rad/s^2.
    """
    x = np.asarray(x, dtype=float)
    x2 = x[3:]
    # Same terms as known_drift + lumped_disturbance, but with 1-D integer-array
    # indices: numpy's `[..., list]` path costs ~1.5 us per call and this runs
    # four times per RK4 step (tests check the two spellings agree).
    d = disturbance(t, x)
    out = np.empty(6)
    out[:3] = x2
    out[3:] = acceleration_axis(
        p.input_gains, u, x2[_I120], x2[_I201], p.drift_coefficients, x2[_I102], p.gyro_coefficients, d
    )
    return out


def _check_subsystem(i: int, order: int) -> None:
    if not 1 <= i <= order:
        raise ValueError(f"subsystem index i must be in 1..{order}, got {i!r}")


class PaperAttitudeModel:
    """Nominal strict-feedback description (73)-(74) that the controller uses.

    Subsystem i (1-based) has state x_i in R^3; f1 = 0, f2 = ``known_drift``,
    B = ``control_matrix``. Delta1, Delta2 are left for the observer.
    """

    order = 2
    width = 3
    #: Units of u_phi, u_theta, u_psi in (72): forces for roll and pitch
    #: (l u is the torque), a torque for yaw.
    input_units = ("N", "N", "N m")

    def __init__(self, params: AttitudeParams = AttitudeParams()) -> None:
        if not isinstance(params, AttitudeParams):
            raise TypeError(f"params must be AttitudeParams, got {type(params).__name__}")
        self.params = params
        self._b = readonly(control_matrix(params))

    def drift(self, i: int, x_i):
        """f_i(x_i): i = 1 -> 0 (as ``x_i * 0.0``, so jets stay jets), i = 2 -> f2(x2)."""
        _check_subsystem(i, self.order)
        if i == 1:
            return x_i * 0.0
        return known_drift(x_i, self.params)

    def drift_is_zero(self, i: int) -> bool:
        """True iff f_i is identically zero (i = 1)."""
        _check_subsystem(i, self.order)
        return i == 1

    def input_matrix(self) -> np.ndarray:
        """B, (3, 3), read-only and cached."""
        return self._b


def strict_feedback_residual(plant, t: float, x, u, model) -> np.ndarray:
    """Lumped disturbance of a strict-feedback plant relative to a nominal model, shape (n, m).

        Delta_i = x_i'(true) - (x_{i+1} + f_i,nom(x_i)),   i = 1..n-1
        Delta_n = x_n'(true) - (B_nom u + f_n,nom(x_n))

    Generic over order n and width m: ``plant`` needs ``order``, ``width`` and
    ``derivative(t, x, u)``; ``model`` needs ``order``, ``width``, ``drift`` and
    ``input_matrix``. The state is stacked as X = [x_1, ..., x_n].
    """
    n, m = plant.order, plant.width
    if (model.order, model.width) != (n, m):
        raise ValueError(f"model (order, width) = {(model.order, model.width)} does not match plant {(n, m)}")
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    xs = x.reshape(n, m)
    xd = plant.derivative(t, x, u).reshape(n, m)
    out = np.empty((n, m))
    for i in range(n - 1):
        out[i] = xd[i] - (xs[i + 1] + model.drift(i + 1, xs[i]))
    out[n - 1] = xd[n - 1] - (model.input_matrix() @ u + model.drift(n, xs[n - 1]))
    return out


class PaperAttitudePlant:
    """The true plant (72): params ``p`` and an external disturbance d(t, x) -> (3,).

    ``disturbance`` defaults to none; it is probed once at construction to check
    it returns shape (3,).
    """

    state_size = 6
    order = 2
    width = 3

    def __init__(self, p: AttitudeParams = AttitudeParams(), disturbance: Disturbance | None = None) -> None:
        if not isinstance(p, AttitudeParams):
            raise TypeError(f"p must be AttitudeParams, got {type(p).__name__}")
        if disturbance is None:
            disturbance = NoDisturbance(width=3)
        shape = np.shape(disturbance(0.0, np.zeros(self.state_size)))
        if shape != (self.width,):
            raise ValueError(f"disturbance must return shape ({self.width},), got {shape}")
        self.p = p
        self.disturbance = disturbance

    def derivative(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """X' (6,) of eq. (72); see :func:`derivative`."""
        return derivative(t, x, u, self.p, self.disturbance)

    def true_lumped(self, t: float, x: np.ndarray, u: np.ndarray, model: PaperAttitudeModel) -> np.ndarray:
        """Lumped disturbance a controller with nominal ``model`` sees, shape (2, 3).

        Row 0: x1' - (x2 + f1,nom) = 0. Row 1: x2'(true) - (B_nom u + f2,nom(x2)),
        which includes parametric mismatch between ``model.params`` and ``p``;
        with equal params it is the Delta2 of eq. (74).
        """
        return strict_feedback_residual(self, t, x, u, model)


# ---------------------------------------------------------------- compiled RK4
# The SITL steps this plant a thousand times per simulated second. The numpy
# path (derivative + integrators.zoh_step) costs about 25 us a step, nearly
# all of it numpy's per-call overhead on 6-vectors; the same integrator with
# a scalar right-hand side, compiled by numba where it is installed
# (ppc_mav.kernels.rig_step does that: this ring imports only numpy), costs
# about 1 us.

DISTURBANCE_CONSTANT, DISTURBANCE_SIN_PHASE, DISTURBANCE_COS, DISTURBANCE_SIN = 0.0, 1.0, 2.0, 3.0
KERNEL_ROWS = (
    "input_gains",
    "drift_coefficients",
    "gyro_coefficients",
    "disturbance_kind",
    "disturbance_offset",
    "disturbance_amplitude",
    "disturbance_frequency_rad_s",
    "disturbance_phase_rad",
)


def kernel_coefficients(plant) -> np.ndarray | None:
    """The (8, 3) coefficient table of :func:`rk4_zoh_kernel` for ``plant``,
    rows as :data:`KERNEL_ROWS`; None when its disturbance has no kernel form.

    Per axis j the disturbance is ``offset_j`` (kind 0), ``a_j sin(w_j t +
    p_j)`` (1), ``a_j cos(w_j t)`` (2) or ``a_j sin(w_j t)`` (3): each the
    expression its class evaluates, so the kernel's numbers are the numpy
    path's bit for bit.
    """
    if not isinstance(plant, PaperAttitudePlant):
        return None
    d = plant.disturbance
    coef = np.zeros((8, 3))
    coef[0], coef[1], coef[2] = plant.p.input_gains, plant.p.drift_coefficients, plant.p.gyro_coefficients
    if isinstance(d, NoDisturbance) and d.width == 3:
        pass  # kind 0, offset 0
    elif isinstance(d, ConstantDisturbance) and d.width == 3:
        coef[4] = d.value
    elif isinstance(d, PaperDisturbance):
        coef[3] = (DISTURBANCE_COS, DISTURBANCE_SIN, DISTURBANCE_COS)
        coef[5], coef[6] = d.amplitude, d.frequency_rad_s
    elif isinstance(d, SinusoidDisturbance) and d.width == 3:
        coef[3] = DISTURBANCE_SIN_PHASE
        coef[5], coef[6], coef[7] = d.amplitude, d.frequency_rad_s, d.phase_rad
    else:
        return None
    return coef


def kernel_disturbance(t, coef, j):
    """Axis ``j`` of the disturbance at ``t`` from the table of
    :func:`kernel_coefficients`, rad/s^2: the per-axis function of
    :mod:`sitl.disturbances` that the plant's disturbance class evaluates, so
    the kernel's numbers are the class's by construction. For the compiled kernel."""
    kind = coef[3, j]
    if kind == DISTURBANCE_SIN_PHASE:
        return phased_sine(coef[5, j], coef[6, j], coef[7, j], t)
    if kind == DISTURBANCE_COS:
        return cosine(coef[5, j], coef[6, j], t)
    if kind == DISTURBANCE_SIN:
        return sine(coef[5, j], coef[6, j], t)
    return coef[4, j]


def kernel_derivative(t, x, held):
    """:func:`derivative` for a plant with a kernel form, a new (6,) ndarray:
    ``held`` = (u, coef), what :func:`rk4_zoh_kernel` holds over the step.
    Each acceleration is :func:`acceleration_axis` with the rates
    :func:`derivative` gives it."""
    u, coef = held
    r0, r1, r2 = x[3], x[4], x[5]
    out = np.empty(6)
    out[0], out[1], out[2] = r0, r1, r2
    out[3] = acceleration_axis(coef[0, 0], u[0], r1, r2, coef[1, 0], r1, coef[2, 0], kernel_disturbance(t, coef, 0))
    out[4] = acceleration_axis(coef[0, 1], u[1], r2, r0, coef[1, 1], r0, coef[2, 1], kernel_disturbance(t, coef, 1))
    out[5] = acceleration_axis(coef[0, 2], u[2], r0, r1, coef[1, 2], r2, coef[2, 2], kernel_disturbance(t, coef, 2))
    return out


def rk4_zoh_kernel(t, x, u, dt, substeps, coef, out):
    """``integrators.zoh_step(derivative, t, x, u, dt, substeps)`` for this
    plant: ``out`` (6,) becomes the state at ``t + dt``; ``x`` is not changed.

    ``coef`` from :func:`kernel_coefficients`. The integrator is
    ``integrators.rk4_substeps`` itself (the loop of ``zoh_step``, with
    :func:`kernel_derivative` as the right-hand side), so the result is the
    numpy path's bit for bit (numba without fastmath does not reorder the
    operations). The caller checks ``dt`` and ``substeps`` as ``zoh_step``
    does. ``ppc_mav.kernels.rig_step`` compiles it with its callees.
    """
    out[:] = rk4_substeps(kernel_derivative, t, x, (u, coef), dt, substeps)
