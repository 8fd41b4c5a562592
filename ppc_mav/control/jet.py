"""Truncated Taylor series ("jets") for exact time derivatives of the laws.

Backstepping of order ``n`` needs ``d alpha_{i-1}/dt`` for every virtual
control, and ``alpha_i`` itself contains ``d alpha_{i-1}/dt``, so step ``i``
needs derivatives of order ``n - i`` of everything before it (NOTES point 11).
Rather than differentiating each law by hand for every order, the laws are
written once with ordinary arithmetic and evaluated on jets: a value
``x(t + tau) = sum_k c_k tau^k`` truncated at a fixed order, with arithmetic
following the rules of Taylor-mode automatic differentiation. The derivative
``d^k x/dt^k`` is ``k! c_k``.

A jet's coefficients have shape ``(order + 1,) + shape``; operations broadcast
over ``shape`` like numpy arrays. Supported: ``+ - * /``, unary minus, numpy
``exp`` and ``tanh`` via ``__array_ufunc__``, indexing of the trailing axes,
and :meth:`Jet.derivative`. Mixed with plain arrays or floats, those act as
constants.
"""

from __future__ import annotations

import numpy as np


class Jet:
    """A truncated Taylor series in time; see the module docstring."""

    __slots__ = ("c",)
    __array_priority__ = 100.0

    def __init__(self, coefficients):
        self.c = np.asarray(coefficients, dtype=float)

    # -- construction -------------------------------------------------------
    @classmethod
    def constant(cls, value, order: int) -> Jet:
        value = np.asarray(value, dtype=float)
        c = np.zeros((order + 1,) + value.shape)
        c[0] = value
        return cls(c)

    @classmethod
    def variable(cls, value, rate, order: int) -> Jet:
        """A jet for ``value + rate * tau`` (time itself: rate 1)."""
        jet = cls.constant(value, order)
        if order >= 1:
            jet.c[1] = rate
        return jet

    @classmethod
    def from_derivatives(cls, derivatives) -> Jet:
        """From ``[x, x', x'', ...]`` (shape ``(order + 1,) + shape``)."""
        d = np.asarray(derivatives, dtype=float)
        fact = np.cumprod(np.r_[1.0, np.arange(1, d.shape[0])])
        return cls(d / fact.reshape((-1,) + (1,) * (d.ndim - 1)))

    # -- access -------------------------------------------------------------
    @property
    def order(self) -> int:
        return self.c.shape[0] - 1

    @property
    def value(self) -> np.ndarray:
        return self.c[0]

    def derivatives(self) -> np.ndarray:
        """``[x, x', x'', ...]`` from the normalised coefficients."""
        fact = np.cumprod(np.r_[1.0, np.arange(1, self.order + 1)])
        return self.c * fact.reshape((-1,) + (1,) * (self.c.ndim - 1))

    def derivative(self) -> Jet:
        """The jet of dx/dt, one order lower."""
        k = np.arange(1, self.order + 1).reshape((-1,) + (1,) * (self.c.ndim - 1))
        return Jet(self.c[1:] * k)

    def truncate(self, order: int) -> Jet:
        return Jet(self.c[: order + 1])

    def __getitem__(self, index) -> Jet:
        if not isinstance(index, tuple):
            index = (index,)
        return Jet(self.c[(slice(None),) + index])

    def __repr__(self) -> str:
        return f"Jet(order={self.order}, value={self.value!r})"

    # -- arithmetic ---------------------------------------------------------
    def __add__(self, other):
        if isinstance(other, Jet):
            return Jet(_pad(self.c, other.c, np.add))
        # A constant only moves the zeroth coefficient.
        other = np.asarray(other, dtype=float)
        c = np.array(_with_element_ndim(self.c, other.ndim))
        c = c + np.zeros(other.shape)
        c[0] += other
        return Jet(c)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.c)

    def __sub__(self, other):
        return self + (-other)

    def __rsub__(self, other):
        return (-self) + other

    def __mul__(self, other):
        if not isinstance(other, Jet):
            other = np.asarray(other, dtype=float)
            return Jet(_with_element_ndim(self.c, other.ndim) * other)
        return Jet(_cauchy(*_align(self.c, other.c)))

    __rmul__ = __mul__

    def __truediv__(self, other):
        if not isinstance(other, Jet):
            other = np.asarray(other, dtype=float)
            return Jet(_with_element_ndim(self.c, other.ndim) / other)
        return self * other.reciprocal()

    def __rtruediv__(self, other):
        return self.reciprocal() * other

    def __pow__(self, exponent):
        if isinstance(exponent, int) and exponent >= 0:
            result = Jet.constant(np.ones(self.c.shape[1:]), self.order)
            for _ in range(exponent):
                result = result * self
            return result
        return NotImplemented

    def reciprocal(self) -> Jet:
        """1/x: q_k = -(sum_{j=1..k} x_j q_{k-j}) / x_0."""
        x = self.c
        q = np.empty_like(x)
        q[0] = 1.0 / x[0]
        for k in range(1, x.shape[0]):
            q[k] = -np.sum(x[1 : k + 1] * q[k - 1 :: -1][:k], axis=0) * q[0]
        return Jet(q)

    def exp(self) -> Jet:
        """exp(x): y_k = (1/k) sum_{j=1..k} j x_j y_{k-j}."""
        x = self.c
        y = np.empty_like(x)
        y[0] = np.exp(x[0])
        for k in range(1, x.shape[0]):
            j = np.arange(1, k + 1).reshape((-1,) + (1,) * (x.ndim - 1))
            y[k] = np.sum(j * x[1 : k + 1] * y[k - 1 :: -1][:k], axis=0) / k
        return Jet(y)

    def tanh(self) -> Jet:
        """tanh(x) = 1 - 2 / (exp(2x) + 1)."""
        return 1.0 - 2.0 / ((2.0 * self).exp() + 1.0)

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs:
            return NotImplemented
        unary = {np.exp: Jet.exp, np.tanh: Jet.tanh, np.negative: Jet.__neg__}
        binary = {
            np.add: lambda a, b: _as_jet(a, b) + b,
            np.subtract: lambda a, b: _as_jet(a, b) - b,
            np.multiply: lambda a, b: _as_jet(a, b) * b,
            np.true_divide: lambda a, b: _as_jet(a, b) / b,
        }
        if ufunc in unary and len(inputs) == 1:
            return unary[ufunc](inputs[0])
        if ufunc in binary and len(inputs) == 2:
            return binary[ufunc](*inputs)
        return NotImplemented


def _as_jet(a, b) -> Jet:
    if isinstance(a, Jet):
        return a
    return Jet.constant(a, b.order)


def _with_element_ndim(c: np.ndarray, ndim: int) -> np.ndarray:
    """Coefficients viewed with at least ``ndim`` element axes (ones inserted
    after the coefficient axis), so that numpy broadcasting lines elements up
    and never mixes an element axis with the coefficient axis."""
    missing = ndim - (c.ndim - 1)
    if missing <= 0:
        return c
    return c.reshape((c.shape[0],) + (1,) * missing + c.shape[1:])


def _align(a: np.ndarray, b: np.ndarray):
    """Truncate to the common order and broadcast the element shapes, so that
    coefficient axis 0 lines up (a scalar jet times a vector jet)."""
    k = min(a.shape[0], b.shape[0])
    element = np.broadcast_shapes(a.shape[1:], b.shape[1:])
    shape = (k,) + element

    def lined_up(c):
        c = c[:k]
        return np.broadcast_to(c.reshape((k,) + (1,) * (len(element) - c.ndim + 1) + c.shape[1:]), shape)

    return lined_up(a), lined_up(b)


def _pad(a: np.ndarray, b: np.ndarray, op):
    a, b = _align(a, b)
    return op(a, b)


def _cauchy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Coefficients of the product: c_k = sum_{j=0..k} a_j b_{k-j}."""
    c = np.empty(a.shape)
    for k in range(a.shape[0]):
        c[k] = np.sum(a[: k + 1] * b[k::-1], axis=0)
    return c


def lift(x, order: int):
    """``x`` as a jet of ``order`` (unchanged if it already is one)."""
    if isinstance(x, Jet):
        return x.truncate(order) if x.order > order else x
    return Jet.constant(x, order)
