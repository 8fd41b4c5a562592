"""exp, log, pow, tanh written in plain arithmetic, so loops over vehicles vectorise.

The batch kernel (:mod:`ppc_mav.sim.lanes`) evaluates each operation for a
block of vehicles in a loop over the block. LLVM turns such a loop into SIMD
code only when every call in it has a vector form, and the C library's
``exp`` has none in the numba this project installs (its SVML support needs a
differently built llvmlite). These functions are range reduction plus a
polynomial, branch-free, so the loop vectorises; on one core they cost a
quarter of the library's ``exp``.

Accuracy: ``tests/test_lanes.py`` measures it against numpy, and the worst
errors in its samples are exp 2, log 1, tanh 3 and pow 29 ulp (``vpow(x, a) =
vexp(a vlog x)``, whose error grows with ``|a log x|``). ``vtanh`` takes one
division: ``m / (m + 2)`` with ``m = exp(2|x|) - 1``. Outside [-708, 709]
``vexp`` returns 0 below and the value at 709 above (the kernel never asks
for more: its arguments are negative Gaussians, funnel decays and fractional
powers); NaN in gives NaN out.

Every lane computes exactly the same operations whether it lands in a vector
register or in the scalar remainder, so a vehicle's trajectory does not
depend on its position in the batch.

The polynomials are evaluated with fused multiply-adds (:func:`fma`, one
rounding for ``a * b + c``), asked for by name, operation by operation: an
explicit ``llvm.fma`` is one instruction in a vector register and in a lane
alike, and the worst errors against the library are what they were unfused.
The law's own arithmetic, written in the inner ring, is not fused. Letting
the compiler fuse everywhere instead (``fastmath={"contract"}``) made 4096 vehicles about a
quarter faster, but it rounds the law differently from the numpy reference it
is held to: on the saturated case the observer's estimate left the
reference's tolerance (``tests/test_batch_numpy.py``: 1.02e-5 relative against
1e-5; the loop's signals 3.7e-9 against 1.8e-11 unfused).
"""

from __future__ import annotations

import math

try:
    import llvmlite.ir
    import numba
    from numba import types
    from numba.extending import intrinsic
except ImportError:  # pragma: no cover - the compiled engine is then unavailable
    numba = None

_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_MAGIC = 6755399441055744.0  # 1.5 * 2**52: adding it rounds to an integer held in the low mantissa bits
_MAGIC_BITS = 0x4338000000000000
_SQRT2 = 1.4142135623730951
_TINY = 2.2250738585072014e-308  # smallest normal double
_EXP_LO, _EXP_HI = -708.0, 709.0

if numba is not None:

    @intrinsic
    def _i2f(typingctx, src):
        """The float64 whose bits are the int64 ``src``."""

        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], context.get_value_type(types.float64))

        return types.float64(types.int64), codegen

    @intrinsic
    def _f2i(typingctx, src):
        """The int64 holding the bits of the float64 ``src``."""

        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], context.get_value_type(types.int64))

        return types.int64(types.float64), codegen

    @intrinsic
    def fma(typingctx, a, b, c):
        """``a * b + c`` rounded once: ``llvm.fma.f64``, the machine's FMA instruction
        (vectorised with the loop around it)."""

        def codegen(context, builder, signature, args):
            double = context.get_value_type(types.float64)
            fnty = llvmlite.ir.FunctionType(double, [double, double, double])
            return builder.call(builder.module.declare_intrinsic("llvm.fma", [double], fnty), args)

        return types.float64(types.float64, types.float64, types.float64), codegen

    _inline = numba.njit(inline="always", cache=True)
else:  # pragma: no cover

    def _inline(f):
        return f

    def _i2f(x):
        raise RuntimeError("numba is not installed")

    _f2i = fma = _i2f


@_inline
def vexp(x):
    xc = min(max(x, _EXP_LO), _EXP_HI)
    kf = fma(xc, _INV_LN2, _MAGIC)
    n = kf - _MAGIC  # round(x / ln 2), exactly
    r = fma(-n, _LN2_LO, fma(-n, _LN2_HI, xc))  # |r| <= ln2 / 2 (n ln2_hi is exact)
    # 1 + r + r^2/2 + r^3 T(r): Horner for the three leading terms (they set the
    # rounding), Estrin's scheme for the tail T, so the dependency chain is five
    # multiply-adds deep instead of twelve and the loop over lanes is not
    # latency-bound
    r2 = r * r
    r4 = r2 * r2
    t01 = fma(r, 4.1666666666666664e-02, 1.6666666666666666e-01)
    t23 = fma(r, 1.3888888888888889e-03, 8.3333333333333332e-03)
    t45 = fma(r, 2.4801587301587302e-05, 1.9841269841269841e-04)
    t67 = fma(r, 2.7557319223985888e-07, 2.7557319223985893e-06)
    t89 = fma(r, 2.0876756987868100e-09, 2.5052108385441720e-08)
    tail = fma(r4, fma(r4, t89, fma(r2, t67, t45)), fma(r2, t23, t01))
    p = fma(r, fma(r, fma(r, tail, 0.5), 1.0), 1.0)
    y = p * _i2f((_f2i(kf) - _MAGIC_BITS + 1023) << 52)
    y = 0.0 if x < _EXP_LO else y
    return x if x != x else y  # noqa: PLR0124 - NaN test that vectorises


@_inline
def vlog(x):
    """Natural log of ``x > 0``; NaN for negative or NaN, -inf for 0."""
    small = x < _TINY
    xs = x * 18014398509481984.0 if small else x  # 2**54 lifts subnormals into the normals
    bits = _f2i(xs)
    e = ((bits >> 52) & 0x7FF) - 1023
    m = _i2f((bits & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000)  # mantissa in [1, 2)
    big = m > _SQRT2
    m = 0.5 * m if big else m
    ef = float(e) + (1.0 if big else 0.0) - (54.0 if small else 0.0)
    s = (m - 1.0) / (m + 1.0)  # |s| <= 0.1716
    s2 = s * s
    # 2 atanh(s) = 2 (s + s^3/3 + s^5/5 + ...): q = s^2/3 + s^4/5 + ... + s^20/21, by Horner
    h = fma(s2, 1.0 / 21.0, 1.0 / 19.0)
    h = fma(s2, h, 1.0 / 17.0)
    h = fma(s2, h, 1.0 / 15.0)
    h = fma(s2, h, 1.0 / 13.0)
    h = fma(s2, h, 1.0 / 11.0)
    h = fma(s2, h, 1.0 / 9.0)
    h = fma(s2, h, 1.0 / 7.0)
    h = fma(s2, h, 1.0 / 5.0)
    h = fma(s2, h, 1.0 / 3.0)
    q = s2 * h
    y = fma(ef, _LN2_HI, 2.0 * s + fma(2.0 * s, q, ef * _LN2_LO))
    y = -math.inf if x == 0.0 else y
    y = math.nan if x < 0.0 else y
    y = math.inf if x == math.inf else y
    return x if x != x else y  # noqa: PLR0124 - NaN test that vectorises


@_inline
def vpow(x, a):
    """``x ** a`` for ``x >= 0`` (0 at 0 for ``a > 0``)."""
    y = vexp(a * vlog(x))
    return 0.0 if x == 0.0 else y


# 1/k! for k = 4 .. 18, the tail of expm1's series (numba reads them as constants)
_F4, _F5, _F6, _F7, _F8, _F9, _F10, _F11, _F12, _F13, _F14, _F15, _F16, _F17, _F18 = (
    1.0 / math.factorial(k) for k in range(4, 19)
)


@_inline
def vexpm1_small(y):
    """``exp(y) - 1`` for ``|y| <= 1``: the Taylor series to y^18, the three
    leading terms by Horner's rule and the tail by Estrin's scheme (a short
    dependency chain, as in :func:`vexp`)."""
    y2 = y * y
    y4 = y2 * y2
    y8 = y4 * y4
    d0 = fma(y4, fma(y2, fma(y, _F11, _F10), fma(y, _F9, _F8)), fma(y2, fma(y, _F7, _F6), fma(y, _F5, _F4)))
    d1 = fma(y4, fma(y2, _F18, fma(y, _F17, _F16)), fma(y2, fma(y, _F15, _F14), fma(y, _F13, _F12)))
    tail = fma(y8, d1, d0)
    return y * fma(y, fma(y, fma(y, tail, 1.6666666666666666e-01), 0.5), 1.0)


@_inline
def vtanh(x):
    ax = abs(x)
    # tanh |x| = m / (m + 2) with m = exp(2|x|) - 1: from the series where the
    # subtraction would cancel, from exp beyond (there m >= e - 1); one division
    near = vexpm1_small(min(2.0 * ax, 1.0))
    far = vexp(2.0 * ax) - 1.0
    m = near if ax < 0.5 else far
    t = m / (m + 2.0)
    t = -t if x < 0.0 else t
    return x if x != x else t  # noqa: PLR0124 - NaN test that vectorises
