"""Reference trajectories y_d(t) with analytic derivatives of any order.

Every reference is a frozen dataclass with ``width`` and
``derivatives(t, order) -> ndarray (order + 1, m)`` returning
``[y_d, y_d', ..., y_d^(order)]`` at time ``t`` (s), in rad for attitude.
Analytic derivatives are what the exact backstepping needs (Assumption 3).
New references register in :data:`REFERENCES`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _check(name: str, values, m: int | None = None):
    if m is not None and len(values) != m:
        raise ValueError(f"{name}: needs {m} values, got {len(values)}")
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name}: must be finite, got {v!r}")


def harmonic(amplitude, omega, sn, cs):
    """One harmonic ``a sin(w t + p)`` of a sum of sines and its first two
    time derivatives, ``(a sn, a w cs, -a w^2 sn)``, from ``sn, cs`` = the sine
    and cosine of ``w t + p``. Plain arithmetic, written once: numpy
    (:meth:`SumOfSines.derivatives`), the autopilot's mission reference and
    the compiled lanes call it."""
    return amplitude * sn, amplitude * omega * cs, -amplitude * omega * omega * sn


def harmonic_sums(rows, t, out):
    """``[y, y', y'']`` of sums of sines at ``t``, into ``out`` ((3, m)):
    channel ``i`` is ``rows[i] = (offset, n, a_1, w_1, p_1, ..., a_n, w_n,
    p_n)`` (a row may run on past its n terms), ``y_i = offset + sum_j a_j
    sin(w_j t + p_j)``. Each sum starts from +0.0 and adds its terms in order,
    the offset last. Plain arithmetic over indexable rows, written once: the
    autopilot's mission reference runs it compiled (lists as plain Python)."""
    for i in range(len(rows)):
        row = rows[i]
        s0 = s1 = s2 = 0.0
        for j in range(int(row[1])):
            a, w = row[2 + 3 * j], row[3 + 3 * j]
            arg = w * t + row[4 + 3 * j]
            d0, d1, d2 = harmonic(a, w, math.sin(arg), math.cos(arg))
            s0 += d0
            s1 += d1
            s2 += d2
        out[0][i] = s0 + row[0]
        out[1][i] = s1
        out[2][i] = s2


def _sine_derivatives(t, amplitude, frequency, phase, order):
    """d^k/dt^k a sin(w t + p) = a w^k sin(w t + p + k pi/2), rows k = 0..order."""
    k = np.arange(order + 1).reshape((-1,) + (1,) * np.ndim(amplitude))
    return amplitude * frequency**k * np.sin(frequency * t + phase + k * (math.pi / 2.0))


@dataclass(frozen=True)
class SumOfSines:
    """y_d,j = offset_j + sum_h a_jh sin(w_jh t + p_jh).

    ``amplitude``, ``frequency_rad_s``, ``phase_rad``: one row per channel,
    each row a tuple of harmonics (rows padded with zero amplitude).
    """

    amplitude: tuple[tuple[float, ...], ...] = field(metadata={"doc": "rad, per channel and harmonic"})
    frequency_rad_s: tuple[tuple[float, ...], ...] = field(metadata={"doc": "rad/s"})
    phase_rad: tuple[tuple[float, ...], ...] = field(default=(), metadata={"doc": "rad; empty means zeros"})
    offset: tuple[float, ...] = field(default=(), metadata={"doc": "rad; empty means zeros"})

    def __post_init__(self):
        m = len(self.amplitude)
        if m == 0:
            raise ValueError("amplitude: needs at least one channel")
        if len(self.frequency_rad_s) != m:
            raise ValueError(f"frequency_rad_s: needs {m} rows, got {len(self.frequency_rad_s)}")
        for j in range(m):
            if len(self.frequency_rad_s[j]) != len(self.amplitude[j]):
                raise ValueError(f"frequency_rad_s[{j}]: needs {len(self.amplitude[j])} values")
            _check(f"amplitude[{j}]", self.amplitude[j])
            _check(f"frequency_rad_s[{j}]", self.frequency_rad_s[j])
        if self.phase_rad:
            if len(self.phase_rad) != m or any(len(p) != len(a) for p, a in zip(self.phase_rad, self.amplitude)):
                raise ValueError("phase_rad: needs the shape of amplitude")
        if self.offset:
            _check("offset", self.offset, m)
        h = max(len(a) for a in self.amplitude)
        pad = lambda rows: np.array([list(r) + [0.0] * (h - len(r)) for r in rows], dtype=float)
        object.__setattr__(self, "_a", pad(self.amplitude))
        object.__setattr__(self, "_w", pad(self.frequency_rad_s))
        object.__setattr__(self, "_p", pad(self.phase_rad) if self.phase_rad else np.zeros((m, h)))
        object.__setattr__(self, "_c", np.array(self.offset, dtype=float) if self.offset else np.zeros(m))

    @property
    def width(self) -> int:
        return len(self.amplitude)

    def derivatives(self, t: float, order: int) -> np.ndarray:
        if order <= 3:
            # The autopilot asks for this every control step: two trig calls
            # and the rotation by k pi/2 written out, instead of 4 (order+1) sines.
            arg = self._w * t + self._p
            sn, cs = np.sin(arg), np.cos(arg)
            a, w = self._a, self._w
            rows = [*harmonic(a, w, sn, cs), -a * w * w * w * cs][: order + 1]
            out = np.array([r.sum(axis=-1) for r in rows])
            out[0] += self._c
            return out
        out = _sine_derivatives(t, self._a, self._w, self._p, order).sum(axis=-1)
        out[0] += self._c
        return out


def paper_reference() -> SumOfSines:
    """Sec. 5: y_d = [0.25 sin t, 0.25 sin t, sin t + 0.5 sin(10 t / 7)] rad."""
    return SumOfSines(
        amplitude=((0.25,), (0.25,), (1.0, 0.5)),
        frequency_rad_s=((1.0,), (1.0,), (1.0, 10.0 / 7.0)),
    )


@dataclass(frozen=True)
class Hold:
    """A constant attitude (a step when it differs from the initial state)."""

    value: tuple[float, ...] = field(metadata={"doc": "rad, per channel"})

    def __post_init__(self):
        if not self.value:
            raise ValueError("value: needs at least one channel")
        _check("value", self.value)

    @property
    def width(self) -> int:
        return len(self.value)

    def derivatives(self, t: float, order: int) -> np.ndarray:
        out = np.zeros((order + 1, len(self.value)))
        out[0] = self.value
        return out


REFERENCES = {"sum_of_sines": SumOfSines, "hold": Hold}
