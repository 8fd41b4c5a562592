"""Floating-point operations per vehicle-step of the batch kernel, counted.

How they are counted, and why the count is honest: the kernel's own source
(the Python functions numba compiles, ``dispatcher.py_func``) is run on a
real packed scenario with every floating-point array element and scalar
replaced by :class:`Counted`, a float that counts each operation done on it.
Every numba function the kernel calls, transitively, is run the same way
(its globals rebound to the counting versions), including ``lanemath``'s
exp/log/pow/tanh, whose bit casts become plain ``struct`` casts; so what is
counted is each arithmetic operation the source asks for on the path this
flight takes -- not a guess from reading it, and not an instruction count
(this machine's hardware counters are not exposed: ``perf stat -e
instructions`` says "not supported"). Two runs of different lengths are
subtracted, so packing and start-up do not count.

What it is not: the compiled code may do fewer operations (LLVM folds
constants and shares common subexpressions) or more (spare lanes of a short
block, a vectorised remainder); so GFLOP/s from this count is the rate of the
source's arithmetic. Additions, subtractions, multiplications, divisions and
square roots count one flop each; a fused multiply-add the source asks for
(``lanemath.fma``, in the elementary functions' polynomials) counts two, a
multiply and an add, and is also counted apart; comparisons, min/max, abs
and negation are counted apart, as not arithmetic; a library call left in
the source (``math.sin`` of the reference when it is not tabulated) counts
as one call, apart.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import struct
import types
from collections import Counter

import numpy as np

from . import kernels
from .config import load_scenario

ARITHMETIC = ("add", "mul", "div", "sqrt")
COUNTS: Counter = Counter()


def _ieee_div(a: float, b: float) -> float:
    try:
        return a / b
    except ZeroDivisionError:
        return math.nan if a == 0 or math.isnan(a) else math.copysign(math.inf, a) * math.copysign(1.0, b)


def _pow(a: float, b: float) -> float:
    try:
        return math.pow(a, b)
    except (ValueError, OverflowError):
        return math.nan


def _v(x):
    return x.v if isinstance(x, Counted) else x


class Counted:
    """A float64 that counts every operation done on it into :data:`COUNTS`."""

    __slots__ = ("v",)

    def __init__(self, v):
        self.v = float(v)

    def _bin(self, other, kind, f, swap=False):
        if not isinstance(other, (Counted, float, int, np.floating, np.integer)) or isinstance(other, bool):
            return NotImplemented
        COUNTS[kind] += 1
        a, b = (_v(other), self.v) if swap else (self.v, _v(other))
        return Counted(f(float(a), float(b)))

    def __add__(self, o):
        return self._bin(o, "add", lambda a, b: a + b)

    def __radd__(self, o):
        return self._bin(o, "add", lambda a, b: a + b, True)

    def __sub__(self, o):
        return self._bin(o, "add", lambda a, b: a - b)

    def __rsub__(self, o):
        return self._bin(o, "add", lambda a, b: a - b, True)

    def __mul__(self, o):
        return self._bin(o, "mul", lambda a, b: a * b)

    def __rmul__(self, o):
        return self._bin(o, "mul", lambda a, b: a * b, True)

    def __truediv__(self, o):
        return self._bin(o, "div", _ieee_div)

    def __rtruediv__(self, o):
        return self._bin(o, "div", _ieee_div, True)

    def __pow__(self, o):
        return self._bin(o, "pow_call", _pow)

    def __rpow__(self, o):
        return self._bin(o, "pow_call", _pow, True)

    def __neg__(self):
        COUNTS["neg"] += 1
        return Counted(-self.v)

    def __abs__(self):
        COUNTS["abs"] += 1
        return Counted(abs(self.v))

    def _cmp(self, o, f):
        COUNTS["compare"] += 1
        return f(self.v, float(_v(o)))

    def __lt__(self, o):
        return self._cmp(o, lambda a, b: a < b)

    def __le__(self, o):
        return self._cmp(o, lambda a, b: a <= b)

    def __gt__(self, o):
        return self._cmp(o, lambda a, b: a > b)

    def __ge__(self, o):
        return self._cmp(o, lambda a, b: a >= b)

    def __eq__(self, o):
        return self._cmp(o, lambda a, b: a == b)

    def __ne__(self, o):
        return self._cmp(o, lambda a, b: a != b)

    __hash__ = None

    def __bool__(self):
        return self.v != 0.0

    def __float__(self):
        return self.v

    def __int__(self):
        return int(self.v)


def _counted_math():
    """``math`` with each function counted: sqrt as arithmetic, the rest as library calls."""
    ns = types.SimpleNamespace(**{k: getattr(math, k) for k in dir(math) if not k.startswith("_")})

    def call(name, kind):
        f = getattr(math, name)

        def g(*args):
            COUNTS[kind] += 1
            try:
                return Counted(f(*(float(_v(a)) for a in args)))
            except (ValueError, OverflowError):
                return Counted(math.nan)

        return g

    for name in ("exp", "log", "sin", "cos", "tanh", "pow", "atan2", "expm1", "log1p"):
        setattr(ns, name, call(name, f"{name}_call"))
    ns.sqrt = call("sqrt", "sqrt")

    def test(f):
        return lambda x: f(float(_v(x)))

    for name in ("isfinite", "isnan", "isinf"):
        setattr(ns, name, test(getattr(math, name)))
    ns.floor = lambda x: math.floor(float(_v(x)))
    return ns


def _object(a):
    """A float array as an object array of Counted; anything else unchanged."""
    if isinstance(a, np.ndarray) and a.dtype.kind == "f":
        out = np.empty(a.shape, dtype=object)
        flat = out.reshape(-1)
        for j, v in enumerate(a.reshape(-1).tolist()):
            flat[j] = Counted(v)
        return out
    if isinstance(a, float):
        return Counted(a)
    if isinstance(a, tuple):  # the kernel's grouped arguments
        return tuple(_object(x) for x in a)
    return a


class _CountedNumpy:
    """numpy whose new float arrays hold Counted zeros (integer arrays stay integer)."""

    def __getattr__(self, name):
        return getattr(np, name)

    @staticmethod
    def _make(shape, dtype=float):
        if np.dtype(dtype).kind != "f":
            return np.zeros(shape, dtype=dtype)
        return _object(np.zeros(shape))

    def zeros(self, shape, dtype=float):
        return self._make(shape, dtype)

    empty = zeros

    def zeros_like(self, a):
        return self._make(a.shape, float if a.dtype == object else a.dtype)

    empty_like = zeros_like


def _bits_to_float(i):
    return Counted(struct.unpack("<d", struct.pack("<q", int(i)))[0])


def _float_to_bits(x):
    return struct.unpack("<q", struct.pack("<d", float(_v(x))))[0]


def _fused(a, b, c):
    """``lanemath.fma`` counted: a multiply and an add, one FMA instruction."""
    COUNTS["fma"] += 1
    return a * b + c


@functools.cache
def counting(fn):
    """The pure-Python source of numba function ``fn``, with every numba
    function it calls replaced by its counting version, ``math`` and ``np`` by
    counting stand-ins."""
    py = getattr(fn, "py_func", fn)
    g = dict(py.__globals__)
    for name, value in list(g.items()):
        if name in ("_i2f",):
            g[name] = _bits_to_float
        elif name in ("_f2i",):
            g[name] = _float_to_bits
        elif name == "fma":  # lanemath.fma, an intrinsic with no Python source
            g[name] = _fused
        elif hasattr(value, "py_func"):
            g[name] = _Lazy(value, step_mark=name == STEP_FUNCTION)
        elif isinstance(value, types.ModuleType) and value.__name__.startswith("ppc_mav.kernels."):
            g[name] = _CountedModule(value)  # ``law.harmonic(...)``: the module's kernels, counted
    g["math"] = _counted_math()
    g["np"] = _CountedNumpy()
    return types.FunctionType(py.__code__, g, py.__name__, py.__defaults__, py.__closure__)


#: the kernel function called once at the start of each step, with the step
#: number first: where the counter takes its per-step snapshots
STEP_FUNCTION = "_reference"
MARKS: dict[int, Counter] = {}  # step k -> COUNTS when step k began


class _CountedModule:
    """A kernels module seen from counted code: its numba functions counted."""

    def __init__(self, module):
        self._module = module

    def __getattr__(self, name):
        value = getattr(self._module, name)
        return _Lazy(value) if hasattr(value, "py_func") else value


class _Lazy:
    """A numba function in a counted function's globals, counted at its first call
    (lazily, so mutually recursive modules resolve)."""

    def __init__(self, fn, step_mark: bool = False):
        self.fn = fn
        self.step_mark = step_mark

    def __call__(self, *args):
        if self.step_mark and args[0] not in MARKS:
            MARKS[args[0]] = Counter(COUNTS)
        return counting(self.fn)(*args)


def _kernel_modules():
    """The batch kernel's modules by their public names, wherever they live."""
    from .kernels import lanes
    from .sim import compiled

    return compiled, lanes


def count(config: str, n_vehicles: int = 1, steps: int = 1000, windows=None) -> dict:
    """Operations per vehicle-step of the batch kernel flying ``n_vehicles``
    copies of ``config`` (initial attitudes spread as ``bench.batch_throughput``
    does) for ``steps`` steps: one counted flight, snapshots of the count at
    the start of every step, and per window ``(k0, k1)`` of ``windows`` (by
    default the whole flight) the operations of steps k0..k1-1 per vehicle.
    The per-step work changes as the flight settles (fewer Gaussians of the
    observer fall far out of range), so a window says which steps it means."""
    compiled, lanes = _kernel_modules()
    base = load_scenario(config)
    every = base.run.record_every
    windows = windows or [(0, steps)]
    dt = 1.0 / base.run.control_rate_hz
    x0 = np.array(base.initial_state)
    scenarios = [
        dataclasses.replace(base, initial_state=tuple(np.concatenate([x0[:3] * c, x0[3:]])))
        for c in np.linspace(0.5, 1.0, n_vehicles)
    ]
    packed = compiled.pack(scenarios)
    COUNTS.clear()
    MARKS.clear()
    with counted_kernels():
        # the metrics window from t = 0: every step folds its metrics, the most work a step does
        compiled.run(
            packed,
            steps=steps,
            dt=dt,
            substeps=base.run.physics_substeps,
            record_every=every,
            record=False,
            transient_s=0.0,
        )
    if len(MARKS) != steps + 1:
        raise RuntimeError(
            f"the counter saw {len(MARKS)} step starts of {steps + 1}: "
            f"is {STEP_FUNCTION} still the kernel's once-per-step call?"
        )
    # the sine tables are counted before step 0 and belong to the whole flight
    tables = MARKS[0]
    out = []
    for k0, k1 in windows:
        end = COUNTS if k1 >= steps else MARKS[k1]
        n = (k1 - k0) * n_vehicles
        per = {k: (end[k] - MARKS[k0].get(k, 0) + tables.get(k, 0) * (k1 - k0) / steps) / n for k in end}
        flops = sum(per.get(k, 0.0) for k in ARITHMETIC)
        out.append(
            {
                "n_vehicles": n_vehicles,
                "window_steps": [k0, k1],
                "flops_per_vehicle_step": flops,
                "by_kind": {k: per.get(k, 0.0) for k in ARITHMETIC},
                "fused": per.get("fma", 0.0),  # multiply-adds among them, each one instruction
                "library_calls": {k: v for k, v in per.items() if k.endswith("_call")},
                "not_arithmetic": {k: per.get(k, 0.0) for k in ("compare", "neg", "abs")},
                "method": "kernel source run on counting floats (ppc_mav/bench_flops.py)",
            }
        )
    return out[0] if len(out) == 1 and windows == [(0, steps)] else out


@contextlib.contextmanager
def counted_kernels():
    """The batch kernel's entry points run counted, on one thread (the
    per-step snapshots follow one flight in step order, and each counted call
    writes back whole arrays), while the block lasts."""
    compiled, lanes = _kernel_modules()
    saved = {name: getattr(lanes, name) for name in ("fly", "sine_tables")}
    threads = kernels.threads()
    kernels.set_threads(1)
    try:
        for name, fn in saved.items():
            setattr(lanes, name, _counted_entry(fn))
        yield
    finally:
        kernels.set_threads(threads)
        for name, fn in saved.items():
            setattr(lanes, name, fn)


def _counted_entry(fn):
    """``fn`` run counted on object-array copies of its float arguments, the
    counted results written back where the caller reads them."""

    def run(*args):
        conv = [_object(a) for a in args]
        counting(fn)(*conv)
        _write_back(args, conv)

    return run


def _write_back(args, conv) -> None:
    """The counted results put back into the float arrays (in tuples too) they came from."""
    for a, c in zip(args, conv):
        if isinstance(a, tuple):
            _write_back(a, c)
        elif isinstance(a, np.ndarray) and a.dtype.kind == "f" and a.size:
            a[...] = np.vectorize(lambda v: float(_v(v)), otypes=[float])(c)


COUNT_STEPS = 1000  #: length of the counted flight (pure Python: about 10 ms a step)


def report(
    config: str,
    batch_rows: list[dict],
    peak_gflops: float | None,
    steps: int = COUNT_STEPS,
    measured_gflops: float | None = None,
) -> list[dict]:
    """For each batch size measured (``bench.batch_throughput`` rows, same
    run): the counted flops per vehicle-step, the GFLOP/s that makes at the
    measured vehicle-steps/s, and its fraction of the machine's peak: of the
    textbook formula (``peak_gflops``) and of the FMA throughput measured in
    the same run (``measured_gflops``, :func:`ppc_mav.bench_machine.measured_peak`).

    One counted flight of one vehicle, ``steps`` long. A measured flight at
    most that long is matched by the count over its own steps; a longer one
    by the last half of the counted flight (the settled work per step, which
    a long flight spends nearly all its steps in). Lanes do the same
    arithmetic per vehicle whatever the batch (only the shared sine tables
    are shared by more vehicles)."""
    lengths = {r["n_vehicles"]: r.get("compiled_steps", steps) for r in batch_rows}
    windows = sorted({(0, n) if n <= steps else (steps // 2, steps) for n in lengths.values()})
    counted = dict(zip(windows, count(config, 1, steps=steps, windows=windows)))
    rows = []
    for r in batch_rows:
        rate = r.get("compiled_vehicle_steps_per_s")
        if not rate:
            continue
        n = lengths[r["n_vehicles"]]
        w = (0, n) if n <= steps else (steps // 2, steps)
        c = counted[w]
        gflops = c["flops_per_vehicle_step"] * rate / 1e9
        rows.append(
            {
                "n_vehicles": r["n_vehicles"],
                "flight_steps": n,
                "counted_window": list(w),
                "vehicle_steps_per_s": rate,
                "flops_per_vehicle_step": c["flops_per_vehicle_step"],
                "by_kind": c["by_kind"],
                "fused_per_vehicle_step": c["fused"],
                "library_calls_per_vehicle_step": c["library_calls"],
                "gflops": gflops,
                "of_peak": gflops / peak_gflops if peak_gflops else None,
                "of_measured_peak": gflops / measured_gflops if measured_gflops else None,
            }
        )
    return rows


def format_report(rows: list[dict]) -> str:
    head = (
        f"{'N':>6s} {'counted steps':>14s} {'flops/vehicle-step':>19s} {'(add mul div fma)':>24s} {'GFLOP/s':>9s} "
        f"{'of formula':>10s} {'of measured':>11s}  libm calls/step at N = 1"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        k = r["by_kind"]
        calls = ", ".join(
            f"{n.removesuffix('_call')} {v:.1f}" for n, v in sorted(r["library_calls_per_vehicle_step"].items())
        )
        peak = f"{100 * r['of_peak']:9.1f}%" if r["of_peak"] is not None else "         -"
        got = r.get("of_measured_peak")
        measured = f"{100 * got:10.1f}%" if got is not None else "          -"
        w = "{}-{}".format(*r["counted_window"])
        lines.append(
            f"{r['n_vehicles']:6d} {w:>14s} {r['flops_per_vehicle_step']:19.1f} "
            f"{k['add']:6.0f} {k['mul']:5.0f} {k['div']:5.0f} {r.get('fused_per_vehicle_step', 0.0):5.0f} "
            f"{r['gflops']:9.3f} {peak} {measured}  {calls or '-'}"
        )
    lines.append(
        "flops counted by running the kernel's source on counting floats (not hardware counters: none here); "
        "see ppc_mav/bench_flops.py"
    )
    lines.append(
        "of formula: of the textbook peak above; of measured: of the fused multiply-adds measured in this run "
        "(fma: the multiply-adds among them fused into one instruction, in the elementary functions' "
        "polynomials; the law's own multiplies and adds are each rounded, as in the numpy reference)"
    )
    lines.append(
        "(the libm calls fill the sine tables, one per run and shared by every vehicle that flies the same "
        "reference: per vehicle they shrink as 1/N)"
    )
    return "\n".join(lines)
