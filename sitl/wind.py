"""Torque-level wind disturbance models for the 6-DOF quadrotor.

Each model is a frozen dataclass; calling it, ``d(t, x) -> ndarray (3,)``,
gives an external torque about the FRD body axes in N m at time ``t`` (s) and
state ``x`` (the quadrotor's (17,) state, unused by these models, present so
state-dependent models fit the same slot). ``width`` is 3. They plug into
``sitl.dynamics.quadrotor.derivative(..., torque_disturbance=d)``.

Models that are exactly sums of sinusoids (constant, sinusoid, turbulence)
offer ``as_sinusoids()`` in the form of :class:`sitl.disturbances.Sinusoids`
(with torques in N m instead of accelerations); the gust is not one and has
no such method.

``WIND`` maps a configuration name to the class.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .checks import floats, readonly
from .disturbances import Sinusoids

__all__ = ["ConstantTorque", "SinusoidTorque", "GustTorque", "TurbulenceTorque", "WIND"]


def _triple(obj: object, name: str) -> tuple[float, float, float]:
    """Validate field ``name`` as 3 finite reals (one per body axis); store it as a tuple."""
    out = floats(name, getattr(obj, name), 3, " (body x, y, z)")
    object.__setattr__(obj, name, out)
    return out  # type: ignore[return-value]


def _scalar(obj: object, name: str) -> float:
    value = getattr(obj, name)
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite float, got {value!r}")
    out = float(value)
    object.__setattr__(obj, name, out)
    return out


def _integer(obj: object, name: str, minimum: int) -> int:
    value = getattr(obj, name)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    out = int(value)
    object.__setattr__(obj, name, out)
    return out


@dataclass(frozen=True)
class ConstantTorque:
    """d(t, x) = tau_0, a constant body torque (e.g. a steady crosswind on an offset CoP).

    Attributes:
        torque_nm: (tau_x, tau_y, tau_z), N m.
    """

    torque_nm: tuple[float, float, float]

    def __post_init__(self) -> None:
        _triple(self, "torque_nm")

    @property
    def width(self) -> int:
        return 3

    @cached_property
    def _value(self) -> np.ndarray:
        return readonly(np.array(self.torque_nm))

    def as_sinusoids(self) -> Sinusoids:
        z = np.zeros((3, 1))
        return Sinusoids(np.array(self.torque_nm), z, z.copy(), z.copy())

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        # A copy, so a caller adding into the result cannot alter the model.
        return self._value.copy()


@dataclass(frozen=True)
class SinusoidTorque:
    """d_j(t) = a_j sin(w_j t + p_j), j = x, y, z, N m.

    Attributes:
        amplitude_nm: a (3,), N m.
        frequency_rad_s: w (3,), rad/s.
        phase_rad: p (3,), rad.
    """

    amplitude_nm: tuple[float, float, float]
    frequency_rad_s: tuple[float, float, float]
    phase_rad: tuple[float, float, float]

    def __post_init__(self) -> None:
        for name in ("amplitude_nm", "frequency_rad_s", "phase_rad"):
            _triple(self, name)

    @property
    def width(self) -> int:
        return 3

    def as_sinusoids(self) -> Sinusoids:
        a, w, p = (np.array(v)[:, None] for v in (self.amplitude_nm, self.frequency_rad_s, self.phase_rad))
        return Sinusoids(np.zeros(3), a, w, p)

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        (a1, a2, a3), (w1, w2, w3), (p1, p2, p3) = self.amplitude_nm, self.frequency_rad_s, self.phase_rad
        # Scalar math beats three numpy ufunc calls on a 3-vector in the hot path.
        return np.array((a1 * math.sin(w1 * t + p1), a2 * math.sin(w2 * t + p2), a3 * math.sin(w3 * t + p3)))


@dataclass(frozen=True)
class GustTorque:
    """A discrete "1 - cosine" gust, the shape of MIL-F-8785C's discrete gust, as a torque:

        d(t) = peak/2 (1 - cos(2 pi (t - t0) / T))   for t0 <= t <= t0 + T
        d(t) = 0                                     otherwise

    It rises from 0 to ``peak_nm`` at mid-window (t0 + T/2) and falls back to 0,
    smooth (C^1) at both ends. MIL-F-8785C writes the ramp as
    V_m/2 (1 - cos(pi x / d_m)) over the gust length d_m and then holds V_m;
    here the ramp length is T/2 and it is mirrored back down (the full-wave
    form of the same shape), so the gust is confined to its window.

    Attributes:
        start_s: t0, s.
        duration_s: T, s, > 0.
        peak_nm: torque at t0 + T/2 (3,), N m.
    """

    start_s: float
    duration_s: float
    peak_nm: tuple[float, float, float]

    def __post_init__(self) -> None:
        _scalar(self, "start_s")
        if _scalar(self, "duration_s") <= 0.0:
            raise ValueError(f"duration_s must be > 0, got {self.duration_s!r}")
        _triple(self, "peak_nm")

    @property
    def width(self) -> int:
        return 3

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        tau = t - self.start_s
        if not 0.0 <= tau <= self.duration_s:
            return np.zeros(3)
        s = 0.5 * (1.0 - math.cos(2.0 * math.pi * tau / self.duration_s))
        p1, p2, p3 = self.peak_nm
        return np.array((s * p1, s * p2, s * p3))


@dataclass(frozen=True)
class TurbulenceTorque:
    """Seeded band-limited random torque: a sum of N sinusoids per axis.

        d_j(t) = sum_k a_jk sin(w_jk t + phi_jk),   k = 1..N

    Frequencies: N bins of width dw = w_hi / N on (0, w_hi]; w_jk is drawn
    uniformly inside bin k (independently per axis), so the signal does not
    repeat with period 2 pi / dw. Phases phi_jk are uniform on [0, 2 pi).
    Amplitudes follow a first-order (Dryden-like) spectrum with corner w_c,

        S(w) ~ 1 / (1 + (w / w_c)^2),   a_jk = rms_j sqrt(2 S(w_jk) / sum_k S(w_jk)),

    scaled so the time-average RMS of axis j is exactly ``rms_nm[j]``
    (sum_k a_jk^2 / 2 = rms_j^2). All random numbers come from
    ``numpy.random.default_rng(seed)``, drawn once: the same seed always gives
    the same signal, and no global RNG state is read or changed.

    Attributes:
        rms_nm: RMS torque per body axis (3,), N m, each >= 0.
        corner_frequency_rad_s: w_c, rad/s, > 0. Default 2 pi (1 Hz), a
            round-number choice near a small multirotor's attitude bandwidth.
        seed: integer >= 0.
        components: N, integer >= 1. Default 64, a round number: smooth
            spectrum at ~3 us per evaluation.
        max_frequency_rad_s: w_hi, the band edge, rad/s, > 0; None means
            10 w_c (the spectrum is 1 % of its DC level there).
    """

    rms_nm: tuple[float, float, float]
    corner_frequency_rad_s: float = 2.0 * math.pi
    seed: int = 0
    components: int = 64
    max_frequency_rad_s: float | None = None

    def __post_init__(self) -> None:
        if min(_triple(self, "rms_nm")) < 0.0:
            raise ValueError(f"rms_nm must be >= 0, got {self.rms_nm!r}")
        if _scalar(self, "corner_frequency_rad_s") <= 0.0:
            raise ValueError(f"corner_frequency_rad_s must be > 0, got {self.corner_frequency_rad_s!r}")
        _integer(self, "seed", 0)
        _integer(self, "components", 1)
        if self.max_frequency_rad_s is not None and _scalar(self, "max_frequency_rad_s") <= 0.0:
            raise ValueError(f"max_frequency_rad_s must be > 0 (or None), got {self.max_frequency_rad_s!r}")

    @property
    def width(self) -> int:
        return 3

    @cached_property
    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(a, w, phi), each (3, N), read-only."""
        n = self.components
        w_c = self.corner_frequency_rad_s
        w_hi = 10.0 * w_c if self.max_frequency_rad_s is None else self.max_frequency_rad_s
        rng = np.random.default_rng(self.seed)
        # One draw order, fixed here, defines the signal of a seed.
        jitter = rng.random((3, n))
        phase = rng.uniform(0.0, 2.0 * math.pi, size=(3, n))
        bw = w_hi / n
        freq = (np.arange(n) + jitter) * bw
        # A jitter of exactly 0 would give a DC component in bin 1; keep the
        # bin's open lower edge.
        freq[:, 0] = np.maximum(freq[:, 0], 1e-9 * bw)
        spectrum = 1.0 / (1.0 + (freq / w_c) ** 2)
        amp = np.sqrt(2.0 * spectrum / spectrum.sum(axis=1, keepdims=True)) * np.array(self.rms_nm)[:, None]
        return readonly(amp), readonly(freq), readonly(phase)

    def as_sinusoids(self) -> Sinusoids:
        a, w, p = self._arrays
        return Sinusoids(np.zeros(3), a.copy(), w.copy(), p.copy())

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        a, w, p = self._arrays
        s = w * t
        s += p
        np.sin(s, out=s)
        s *= a
        return s.sum(axis=1)


WIND: dict[str, type] = {
    "constant": ConstantTorque,
    "sinusoid": SinusoidTorque,
    "gust": GustTorque,
    "turbulence": TurbulenceTorque,
}
