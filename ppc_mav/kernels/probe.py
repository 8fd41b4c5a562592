"""The machine's double-precision FMA throughput, measured: the benchmarks' limit.

A textbook peak (cores x SIMD width x 2 x clock) misses how many FMA pipes a
core has and the clock it really runs at: on a 2-core AMD EPYC of family 26
(Zen 5: two 512-bit FMA pipes a core, boosting well past the clock
``/proc/cpuinfo`` lists) the cores did 2.2 to 3 times that. So the batch
kernel's GFLOP/s are also given as a fraction of what this loop achieves in
the same run: independent chains of multiply-adds on arrays that stay in the
L1 cache, fused (``fastmath={"contract"}``: a * x + b becomes one FMA; no
other fast-math licence), one thread per core.

Nothing here is the law's arithmetic: the kernels themselves are compiled
without contraction (the law's every multiply and add rounded, as the numpy
reference rounds them); only the polynomials of their exp and log ask for
FMAs, by name (``lanemath.fma``).
"""

from __future__ import annotations

from . import numba

CHAINS = 4  #: independent arrays, so each index holds four chains in flight
DEPTH = 8  #: multiply-adds per chain per visit (a load and a store per DEPTH FMAs)
FLOPS_PER_VISIT = 2 * CHAINS * DEPTH  #: an FMA is two flops

if numba is not None:

    @numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
    def fma_chains(x, y, z, w, reps, a, b):
        """``reps`` passes over the four arrays, each element through DEPTH
        multiply-adds ``v = v a + b`` (with ``|a| < 1`` the values stay finite)."""
        n = x.shape[0]
        for _ in range(reps):
            for i in range(n):
                p, q, r, s = x[i], y[i], z[i], w[i]
                for _k in range(DEPTH):
                    p = p * a + b
                    q = q * a + b
                    r = r * a + b
                    s = s * a + b
                x[i], y[i], z[i], w[i] = p, q, r, s
        return x[0] + y[0] + z[0] + w[0]

else:  # pragma: no cover - without numba there is no compiled limit to measure
    fma_chains = None
