"""Sensor imperfections of the SITL: gyro noise and transport delay.

Both are deterministic: a run with the same seeds is the same run, at any
speed-up and whatever else draws random numbers.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .checks import integer

__all__ = ["RateNoise", "TransportDelay"]


@dataclass(frozen=True)
class RateNoise:
    """White Gaussian gyro noise n_k ~ N(0, std^2 I_3), rad/s, addressed by step index.

    ``sample(k)`` is a pure function of (seed, k): it builds a counter-based
    Philox generator whose 128-bit key is derived from ``seed`` (through
    ``numpy.random.SeedSequence``) and whose 256-bit counter starts at
    k * 2^64. Each step thus owns a disjoint block of the Philox stream, so
    samples do not depend on call order, on skipped steps or on any global
    RNG state, and samples of different steps are independent.

    Attributes:
        std_rad_s: standard deviation per axis, rad/s, >= 0.
        seed: integer in [0, 2^63).
    """

    std_rad_s: float
    seed: int

    def __post_init__(self) -> None:
        s = self.std_rad_s
        if isinstance(s, bool) or not isinstance(s, numbers.Real) or not math.isfinite(s) or s < 0.0:
            raise ValueError(f"std_rad_s must be a finite float >= 0, got {s!r}")
        object.__setattr__(self, "std_rad_s", float(s))
        k = self.seed
        if isinstance(k, bool) or not isinstance(k, numbers.Integral) or not 0 <= k < 2**63:
            raise ValueError(f"seed must be an integer in [0, 2**63), got {k!r}")
        object.__setattr__(self, "seed", int(k))

    @cached_property
    def _key(self) -> np.ndarray:
        # Hashing the seed spreads nearby seeds (0, 1, 2, ...) over the key space.
        return np.random.SeedSequence(self.seed).generate_state(2, dtype=np.uint64)

    def sample(self, step_index: int) -> np.ndarray:
        """Noise of control step ``step_index`` (integer >= 0), a new (3,) ndarray, rad/s (~9 us)."""
        k = integer("step_index", step_index, 0, 2**64)
        bits = np.random.Philox(key=self._key, counter=np.array([0, k, 0, 0], dtype=np.uint64))
        out = np.random.Generator(bits).standard_normal(3)
        out *= self.std_rad_s
        return out


class TransportDelay:
    """A fixed delay of N control steps on a vector signal (a FIFO of length N).

    ``push(x_k)`` returns x_{k-N}. Before N samples have gone in, the missing
    history is taken to be the first sample: outputs k = 0..N-1 all equal x_0
    (a sensor that has been reading x_0 forever, rather than a jump from
    zeros, which would kick the controller at start-up). N = 0 passes the
    input through. The state is this object (mutable, unlike the models);
    ``reset()`` empties it.

    Args:
        steps: N, integer >= 0.
    """

    def __init__(self, steps: int) -> None:
        if isinstance(steps, bool) or not isinstance(steps, numbers.Integral) or steps < 0:
            raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
        self.steps = int(steps)
        self._buffer: np.ndarray | None = None
        self._head = 0

    def reset(self) -> None:
        """Forget the history; the next push is treated as the first sample."""
        self._buffer = None
        self._head = 0

    def push(self, x) -> np.ndarray:
        """Put in x_k (any fixed shape); return x_{k-N} (x_0 while k < N), a new ndarray.

        Raises:
            ValueError: if the shape of ``x`` differs from that of the first sample.
        """
        x = np.array(x, dtype=float)
        if self.steps == 0:
            return x
        buf = self._buffer
        if buf is None:
            buf = self._buffer = np.empty((self.steps,) + x.shape)
            buf[...] = x
        elif x.shape != buf.shape[1:]:
            raise ValueError(f"x must have shape {buf.shape[1:]} (that of the first sample), got {x.shape}")
        i = self._head
        out = buf[i].copy()
        buf[i] = x
        self._head = i + 1 if i + 1 < self.steps else 0
        return out
