"""External disturbance models d(t, x), added at the acceleration level.

Each model is a frozen dataclass holding its parameters; calling it,
``d(t, x) -> ndarray (m,)``, gives the disturbance in rad/s^2 (m = ``width``,
one entry per controlled axis) at time ``t`` (s) and plant state ``x``. The
models below depend on ``t`` only; ``x`` is part of the signature so that
state-dependent models fit the same slot.

Tuple fields accept any sequence of real numbers and are stored as tuples of
floats; ``__post_init__`` checks they are finite and of agreeing lengths.

``DISTURBANCES`` maps a configuration name to the class.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from .checks import floats, readonly

__all__ = [
    "NoDisturbance",
    "PaperDisturbance",
    "ConstantDisturbance",
    "SinusoidDisturbance",
    "DISTURBANCES",
]


def _float_tuple(obj: object, name: str) -> tuple[float, ...]:
    """Validate field ``name`` as a non-empty sequence of finite reals; store it as a tuple."""
    out = floats(name, getattr(obj, name))
    object.__setattr__(obj, name, out)
    return out


def _same_length(obj: object, names: tuple[str, ...]) -> None:
    lengths = {n: len(getattr(obj, n)) for n in names}
    if len(set(lengths.values())) != 1:
        raise ValueError(f"{', '.join(names)} must have the same length, got lengths {lengths}")


# ------------------------------------------------ one axis, plain arithmetic
# The classes below evaluate these, and so does the rig's compiled kernel
# (sitl.dynamics.paper_attitude.kernel_disturbance): its numbers are the
# classes' by construction.
def cosine(amplitude: float, frequency_rad_s: float, t: float) -> float:
    """a cos(w t), rad/s^2 (the paper's roll and yaw terms)."""
    return amplitude * math.cos(frequency_rad_s * t)


def sine(amplitude: float, frequency_rad_s: float, t: float) -> float:
    """a sin(w t), rad/s^2 (the paper's pitch term)."""
    return amplitude * math.sin(frequency_rad_s * t)


def phased_sine(amplitude: float, frequency_rad_s: float, phase_rad: float, t: float) -> float:
    """a sin(w t + p), rad/s^2 (one axis of :class:`SinusoidDisturbance`)."""
    return amplitude * math.sin(frequency_rad_s * t + phase_rad)


class Sinusoids(NamedTuple):
    """A time-only disturbance as ``d_j(t) = c_j + sum_h a_jh sin(w_jh t + p_jh)``.

    Models that can say so offer ``as_sinusoids()``; compiled engines use it
    instead of calling Python. Shapes: ``offset`` (m,), the others (m, h).
    """

    offset: np.ndarray
    amplitude: np.ndarray
    frequency_rad_s: np.ndarray
    phase_rad: np.ndarray


@dataclass(frozen=True)
class NoDisturbance:
    """d(t, x) = 0 in R^m, m = ``width``."""

    width: int = 3

    def __post_init__(self) -> None:
        w = self.width
        if isinstance(w, bool) or not isinstance(w, numbers.Integral) or w < 1:
            raise ValueError(f"width must be an integer >= 1, got {w!r}")
        object.__setattr__(self, "width", int(w))

    def as_sinusoids(self) -> Sinusoids:
        z = np.zeros((self.width, 1))
        return Sinusoids(np.zeros(self.width), z, z.copy(), z.copy())

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return np.zeros(self.width)


@dataclass(frozen=True)
class PaperDisturbance:
    """The disturbance of the paper's simulation (Wang, Wang, Sun, FITEE 2021, eq. 74).

        d21(t) = a1 cos(w1 t),  d22(t) = a2 sin(w2 t),  d23(t) = a3 cos(w3 t)   [rad/s^2]

    cos on roll, sin on pitch, cos on yaw, as printed; defaults a = (-0.1, 0.05, -0.4),
    w = (1/60, 1/60, 1/50) rad/s. Width 3 (the attitude axes phi, theta, psi).
    """

    amplitude: tuple[float, float, float] = (-0.1, 0.05, -0.4)
    frequency_rad_s: tuple[float, float, float] = (1.0 / 60.0, 1.0 / 60.0, 1.0 / 50.0)

    def __post_init__(self) -> None:
        for name in ("amplitude", "frequency_rad_s"):
            if len(_float_tuple(self, name)) != 3:
                # The cos/sin/cos pattern is defined for the three attitude axes only.
                raise ValueError(f"{name} must have 3 entries, got {getattr(self, name)!r}")

    @property
    def width(self) -> int:
        return 3

    def as_sinusoids(self) -> Sinusoids:
        """cos on roll and yaw: cos(w t) = sin(w t + pi/2)."""
        return Sinusoids(
            np.zeros(3),
            np.array(self.amplitude)[:, None],
            np.array(self.frequency_rad_s)[:, None],
            np.array([[math.pi / 2], [0.0], [math.pi / 2]]),
        )

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """d(t) in rad/s^2, shape (3,); ``t`` a scalar in s."""
        a1, a2, a3 = self.amplitude
        w1, w2, w3 = self.frequency_rad_s
        # Scalar math beats three numpy ufunc calls on a 3-vector in the hot path.
        return np.array((cosine(a1, w1, t), sine(a2, w2, t), cosine(a3, w3, t)))


@dataclass(frozen=True)
class ConstantDisturbance:
    """d(t, x) = c (rad/s^2), constant; width = len(value)."""

    value: tuple[float, ...]

    def __post_init__(self) -> None:
        _float_tuple(self, "value")

    @property
    def width(self) -> int:
        return len(self.value)

    @cached_property
    def _value(self) -> np.ndarray:
        return readonly(np.array(self.value))

    def as_sinusoids(self) -> Sinusoids:
        m = len(self.value)
        return Sinusoids(np.array(self.value), np.zeros((m, 1)), np.zeros((m, 1)), np.zeros((m, 1)))

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        # A copy, so a caller adding into the result cannot alter the model.
        return self._value.copy()


@dataclass(frozen=True)
class SinusoidDisturbance:
    """d_j(t) = a_j sin(w_j t + p_j) (rad/s^2), j = 1..m; a, w (rad/s), p (rad) of length m."""

    amplitude: tuple[float, ...]
    frequency_rad_s: tuple[float, ...]
    phase_rad: tuple[float, ...]

    def __post_init__(self) -> None:
        names = ("amplitude", "frequency_rad_s", "phase_rad")
        for name in names:
            _float_tuple(self, name)
        _same_length(self, names)

    @property
    def width(self) -> int:
        return len(self.amplitude)

    @cached_property
    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            readonly(np.array(self.amplitude)),
            readonly(np.array(self.frequency_rad_s)),
            readonly(np.array(self.phase_rad)),
        )

    def as_sinusoids(self) -> Sinusoids:
        a, w, p = self._arrays
        return Sinusoids(np.zeros(a.size), a[:, None].copy(), w[:, None].copy(), p[:, None].copy())

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return np.array(
            [phased_sine(a, w, p, t) for a, w, p in zip(self.amplitude, self.frequency_rad_s, self.phase_rad)]
        )


DISTURBANCES: dict[str, type] = {
    "none": NoDisturbance,
    "paper": PaperDisturbance,
    "constant": ConstantDisturbance,
    "sinusoid": SinusoidDisturbance,
}
