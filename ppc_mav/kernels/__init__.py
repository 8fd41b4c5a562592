"""Compiled kernels: the one package that imports numba (the ``fast`` extra).

The mathematics lives in the inner ring as plain arithmetic
(:mod:`ppc_mav.control.attitude_law`, :mod:`sitl.dynamics.paper_attitude`,
the per-sample metrics of :mod:`ppc_mav.analysis.metrics`);
this package compiles it:

- :mod:`.law`: the inner ring's per-axis functions compiled for inlining,
  with the elementary functions each evaluator passes them;
- :mod:`.layout`: the layouts of the parameter, scalar, state and output
  arrays the kernels read, each declared once as a table of names;
- :mod:`.controller`: :class:`~.controller.CompiledPPC`, one vehicle's
  controller, the autopilot's hot path;
- :mod:`.lanes`, :mod:`.lanemath`: the SIMD batch kernel and the
  vectorisable exp, log, pow and tanh it needs;
- :func:`rig_step`, :func:`rig_step_within`: the SITL's RK4 of the paper's plant (the
  second with its divergence test and the next ATTITUDE's values).

numba caches compiled code beside each kernel's source and checks only that
file's time stamp, not those of the inner-ring functions inlined into it; so
the cache is dropped here whenever any source compiled into a kernel changed
(:func:`_drop_stale_cache`), and an edit of the law takes effect at once.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

try:  # optional: the `fast` extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None


class NotCompilable(Exception):
    """The scenario or controller is outside what the compiled kernels cover (says why)."""


def available() -> bool:
    """True when numba is installed."""
    return numba is not None


def require() -> None:
    """Raise :class:`NotCompilable` when numba is not installed."""
    if numba is None:
        raise NotCompilable("numba is not installed (pip install 'ppc-mav[fast]')")


_THREADS = [0]  # set_threads' choice; 0: every core numba is configured for


def set_threads(n: int) -> None:
    """Threads the batch kernel flies its blocks on (at most numba's configured
    maximum, NUMBA_NUM_THREADS: every core unless set); no-op without numba."""
    if numba is not None:
        _THREADS[0] = max(1, min(n, numba.config.NUMBA_NUM_THREADS))


def threads() -> int:
    """Threads the batch kernel flies its blocks on (1 without numba)."""
    if numba is None:
        return 1
    return _THREADS[0] or numba.config.NUMBA_NUM_THREADS


def _plain(f=None, **_):
    """Stand-in decorator without numba: the function stays plain Python."""
    return f if f is not None else (lambda g: g)


if numba is not None:
    #: a kernel entered from Python (cached on disk)
    scalar_kernel = numba.njit(cache=True, nogil=True)
    #: a lane kernel: division without Python's zero check, so its loops vectorise
    lane_kernel = numba.njit(cache=True, error_model="numpy", nogil=True)
    #: an inner-ring function compiled into its callers (never cached alone)
    inline = numba.njit(inline="always")
else:  # pragma: no cover
    scalar_kernel = lane_kernel = inline = _plain


def callable_both_ways(f):
    """Let compiled code call the plain function ``f`` (its own source, compiled
    and inlined where it is called), while ``f`` stays plain Python for
    Python callers: for an inner-ring function whose callers are compiled and
    also run as Python (a compiled function's ``py_func``, given numpy's
    ``exp``). No-op without numba."""
    if numba is not None:
        from numba.extending import overload

        @functools.wraps(f)  # the typing function takes f's arguments by f's names
        def implementation(*args):
            return f

        overload(f, inline="always")(implementation)
    return f


# ---------------------------------------------------------------- the cache
_HERE = Path(__file__).resolve().parent


def _compiled_sources() -> list[Path]:
    """Every source file whose code is compiled into a kernel of this package."""
    root = _HERE.parent.parent
    return sorted(_HERE.glob("*.py")) + [
        root / "ppc_mav" / "control" / "attitude_law.py",
        root / "sitl" / "dynamics" / "paper_attitude.py",
        root / "ppc_mav" / "analysis" / "metrics.py",
        root / "ppc_mav" / "trajectories.py",
        root / "sitl" / "integrators.py",
        root / "sitl" / "disturbances.py",
        root / "sitl" / "frames.py",
    ]


def _cache_dir() -> Path:
    """Where numba caches this package's kernels: the first of numba's own
    cache locators that applies, as numba picks it (``NUMBA_CACHE_DIR`` when it
    is set, else ``__pycache__`` beside the source when writable, else the
    user-wide cache); the in-tree ``__pycache__`` if numba's internals moved."""
    try:
        from numba.core import caching

        impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # its name in older numba
        for locator in impl._locator_classes:
            found = locator.from_function(_cache_dir, str(_HERE / "lanes.py"))
            if found is not None:
                return Path(found.get_cache_path())
    except (ImportError, AttributeError, OSError):
        pass
    return _HERE / "__pycache__"


def _drop_stale_cache() -> None:
    """Remove this package's numba cache when a compiled source changed since
    it was written. numba itself checks only the hash of the file a kernel is
    written in, not of the sources inlined into it (the law, lanemath)."""
    cache = _cache_dir()
    digest = hashlib.sha256()
    for path in _compiled_sources():
        digest.update(path.read_bytes() if path.exists() else b"")
    stamp = cache / "kernels-sources.sha256"
    want = digest.hexdigest()
    try:
        if stamp.exists() and stamp.read_text() == want:
            return
        for old in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
            old.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        stamp.write_text(want)
    except OSError:  # a read-only install: numba then caches elsewhere, or not at all
        pass


if numba is not None:
    _drop_stale_cache()


@functools.cache
def rig_step():
    """``sitl.dynamics.paper_attitude.rk4_zoh_kernel`` compiled (with the
    integrator of ``sitl.integrators`` it calls), or None without numba."""
    if numba is None:
        return None
    from .rig import rig_step as kernel

    return kernel


@functools.cache
def rig_step_within():
    """:func:`.rig.rig_step_within` (the rig's step, its divergence test and
    its ATTITUDE values in one call), or None without numba."""
    if numba is None:
        return None
    from .rig import rig_step_within as kernel

    return kernel
