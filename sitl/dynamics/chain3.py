"""A third-order (n = 3), two-input (m = 2) strict-feedback example plant.

Shows that the controller is not tied to the attitude model's order. With
X = [x1 (2), x2 (2), x3 (2)] and u in R^2:

    x1' = x2 + f1(x1)
    x2' = x3 + f2(x2) + Delta2(t, x)
    x3' = b u + f3(x3) + Delta3(t, x) + d(t, x)

Known (nominal) parts, polynomials written with +, -, * and trailing-axis
indexing only so they accept the controller's jets (x[..., [1, 0]] swaps the
two channels):

    f1(x1) = -0.5 x1 + 0.1 x1 * swap(x1)
    f2(x2) =  0.2 swap(x2) - 0.1 x2^3
    f3(x3) = -0.3 x3 + 0.05 x3 * swap(x3)

b = [[2.0, 0.5], [-0.3, 1.5]] is not symmetric but its symmetric part is positive
definite (exercises a b = b1 + b2 split into symmetric and skew parts).

Unknown parts (only the plant evaluates them), bounded and smooth, scaled by
``disturbance_scale`` = s:

    Delta2 = s (0.2 sin(0.7 t) [1, -1] + 0.1 tanh(x2))                   |.|_inf <= 0.3 s
    Delta3 = s ([0.5 cos(1.3 t), -0.4 sin(t)] + 0.2 tanh(swap(x3)) + 0.1 sin(x1))
                                                                          |.|_inf <= 0.8 s

d(t, x) is an optional external disturbance (default none) of width 2.
Units are nominal (a dimensionless test system).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..checks import readonly
from ..disturbances import NoDisturbance
from .paper_attitude import Disturbance, strict_feedback_residual

__all__ = ["Chain3Params", "known_drift", "Chain3Model", "Chain3Plant"]


@dataclass(frozen=True)
class Chain3Params:
    """Parameters of the chain-of-three example.

    Attributes:
        b: input matrix, 2 x 2 rows of finite floats, symmetric part (b + b^T)/2
            positive definite.
        disturbance_scale: s >= 0 multiplying Delta2 and Delta3.
    """

    b: tuple[tuple[float, float], tuple[float, float]] = ((2.0, 0.5), (-0.3, 1.5))
    disturbance_scale: float = 1.0

    def __post_init__(self) -> None:
        try:
            rows = tuple(tuple(r) for r in self.b)
        except TypeError:
            raise ValueError(f"b must be 2 rows of 2 floats, got {self.b!r}") from None
        if len(rows) != 2 or any(len(r) != 2 for r in rows):
            raise ValueError(f"b must be 2 rows of 2 floats, got {self.b!r}")
        for v in (v for r in rows for v in r):
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise ValueError(f"b must contain finite floats, got {self.b!r}")
        rows = tuple(tuple(float(v) for v in r) for r in rows)
        a = np.array(rows)
        if np.linalg.eigvalsh(0.5 * (a + a.T)).min() <= 0.0:
            raise ValueError(f"b must have a positive definite symmetric part, got {self.b!r}")
        object.__setattr__(self, "b", rows)
        s = self.disturbance_scale
        if isinstance(s, bool) or not isinstance(s, numbers.Real) or not math.isfinite(s) or s < 0.0:
            raise ValueError(f"disturbance_scale must be a finite float >= 0, got {s!r}")
        object.__setattr__(self, "disturbance_scale", float(s))

    @cached_property
    def b_matrix(self) -> np.ndarray:
        """b as a read-only (2, 2) ndarray."""
        return readonly(np.array(self.b))


def _f1(x1):
    return x1 * -0.5 + x1 * x1[..., [1, 0]] * 0.1


def _f2(x2):
    return x2[..., [1, 0]] * 0.2 - x2 * x2 * x2 * 0.1


def _f3(x3):
    return x3 * -0.3 + x3 * x3[..., [1, 0]] * 0.05


_DRIFTS = (_f1, _f2, _f3)


def known_drift(i: int, x_i):
    """f_i(x_i) (module docstring), i = 1, 2, 3; ``x_i`` (..., 2) ndarray or jet."""
    if not 1 <= i <= 3:
        raise ValueError(f"subsystem index i must be in 1..3, got {i!r}")
    return _DRIFTS[i - 1](x_i)


def _unknown(t: float, x: np.ndarray, p: Chain3Params) -> tuple[np.ndarray, np.ndarray]:
    """(Delta2, Delta3), each (2,), for the stacked state ``x`` (6,)."""
    x1, x2, x3 = x[0:2], x[2:4], x[4:6]
    s = p.disturbance_scale
    d2 = 0.2 * math.sin(0.7 * t) * np.array([1.0, -1.0]) + 0.1 * np.tanh(x2)
    d3 = np.array([0.5 * math.cos(1.3 * t), -0.4 * math.sin(t)]) + 0.2 * np.tanh(x3[[1, 0]]) + 0.1 * np.sin(x1)
    return s * d2, s * d3


class Chain3Model:
    """Nominal model of the chain: f1, f2, f3 and b, no Deltas."""

    order = 3
    width = 2

    def __init__(self, params: Chain3Params = Chain3Params()) -> None:
        if not isinstance(params, Chain3Params):
            raise TypeError(f"params must be Chain3Params, got {type(params).__name__}")
        self.params = params

    def drift(self, i: int, x_i):
        """f_i(x_i), i = 1, 2, 3."""
        return known_drift(i, x_i)

    def drift_is_zero(self, i: int) -> bool:
        """False for every subsystem."""
        if not 1 <= i <= 3:
            raise ValueError(f"subsystem index i must be in 1..3, got {i!r}")
        return False

    def input_matrix(self) -> np.ndarray:
        """b, (2, 2), read-only and cached."""
        return self.params.b_matrix


class Chain3Plant:
    """The true chain plant: nominal parts plus Delta2, Delta3 and d(t, x)."""

    state_size = 6
    order = 3
    width = 2

    def __init__(self, params: Chain3Params = Chain3Params(), disturbance: Disturbance | None = None) -> None:
        if not isinstance(params, Chain3Params):
            raise TypeError(f"params must be Chain3Params, got {type(params).__name__}")
        if disturbance is None:
            disturbance = NoDisturbance(width=2)
        shape = np.shape(disturbance(0.0, np.zeros(self.state_size)))
        if shape != (self.width,):
            raise ValueError(f"disturbance must return shape ({self.width},), got {shape}")
        self.params = params
        self.disturbance = disturbance

    def lumped(self, t: float, x: np.ndarray) -> np.ndarray:
        """The plant's own Deltas, rows [Delta1 = 0, Delta2, Delta3 + d(t, x)], shape (3, 2)."""
        x = np.asarray(x, dtype=float)
        d2, d3 = _unknown(t, x, self.params)
        out = np.zeros((3, 2))
        out[1] = d2
        out[2] = d3 + self.disturbance(t, x)
        return out

    def derivative(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """X' (6,) of the chain (module docstring)."""
        x = np.asarray(x, dtype=float)
        xs = x.reshape(3, 2)
        delta = self.lumped(t, x)
        out = np.empty((3, 2))
        out[0] = xs[1] + _f1(xs[0])
        out[1] = xs[2] + _f2(xs[1]) + delta[1]
        out[2] = self.params.b_matrix @ u + _f3(xs[2]) + delta[2]
        return out.reshape(6)

    def true_lumped(self, t: float, x: np.ndarray, u: np.ndarray, model: Chain3Model) -> np.ndarray:
        """Lumped disturbance relative to nominal ``model``, rows Delta1..Delta3, shape (3, 2)."""
        return strict_feedback_residual(self, t, x, u, model)
