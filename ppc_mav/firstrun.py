"""First-use compiles, said out loud.

numba compiles a kernel the first time a process calls it and keeps the
machine code in its cache (``__pycache__`` beside the source, or
``NUMBA_CACHE_DIR``); later runs load it in a fraction of a second. A
process that flies in lockstep or answers a ground station must do this
before it starts (``ppc_mav.autopilot.process``, ``sitl.server``), and a
user waiting for it should be told why nothing moves: :func:`compiling`
prints one line when the work takes longer than a cache load does.

The estimates are wall seconds of a cold compile on the 2-core development
machine, from the "compiled in N s" lines these processes print (they only
set the user's expectation; nothing waits on them): the controller 6-24 s
and the rig 3-6 s (shared machine, light to heavy load), the offline engine
33 CPU seconds for its one-vehicle kernel.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time

#: seconds of work after which it is a compile, not a cache load, when the cache cannot be looked at
SAY_AFTER_S = 1.0
#: a cached kernel that takes this long is being compiled again (a load takes 0.1-3 s on a busy machine)
STALE_AFTER_S = 8.0

#: cold-compile estimates, s, 2 cores (see the module docstring)
ESTIMATE_S = {
    "controller": 15,
    "rig physics": 5,
    "offline engine": 40,
}


def cached(kernels) -> bool | None:
    """True when every numba dispatcher in ``kernels`` has a cache index on
    disk (the next call loads it), False when one has none (it compiles),
    None when this numba does not say (its cache internals differ)."""
    try:
        return all(os.path.exists(k._cache._cache_file._index_path) for k in kernels)
    except AttributeError:
        return None


class Announcer:
    """:func:`compiling` as two calls, for work whose end is seen elsewhere
    (a progress callback's first call): :meth:`start` before, :meth:`done` after."""

    def __init__(self, who: str, what: str, kernels=(), stream=None):
        self.out = stream if stream is not None else sys.stderr
        self.who, self.what, self.kernels = who, what, tuple(kernels)
        self.said = threading.Event()
        self.timer = None
        self.t0 = None

    def _say(self) -> None:
        self.said.set()
        print(
            f"{self.who}: compiling the {self.what}, first run only: about {ESTIMATE_S.get(self.what, 30)} s",
            file=self.out,
            flush=True,
        )

    def start(self) -> Announcer:
        state = cached(self.kernels) if self.kernels else None
        self.t0 = time.monotonic()
        if state is False:
            self._say()
        else:
            self.timer = threading.Timer(SAY_AFTER_S if state is None else STALE_AFTER_S, self._say)
            self.timer.daemon = True
            self.timer.start()
        return self

    def done(self) -> None:
        if self.t0 is None:
            return
        if self.timer is not None:
            self.timer.cancel()
        if self.said.is_set():
            print(
                f"{self.who}: {self.what} compiled in {time.monotonic() - self.t0:.0f} s (cached for the next runs)",
                file=self.out,
                flush=True,
            )
        self.t0 = None


@contextlib.contextmanager
def compiling(who: str, what: str, kernels=(), stream=None):
    """Run the block, which compiles or loads ``kernels`` (numba dispatchers).

    When one of them has no cache yet, print ``"<who>: compiling the <what>,
    first run only: about N s"`` (to stderr unless ``stream``) at once, and
    at the end how long it took. When all are cached, stay silent unless the
    load takes longer than a compile would start to (the cache no longer
    matches: another numba, changed sources); with no ``kernels`` to look at,
    say it once the block has run :data:`SAY_AFTER_S`."""
    a = Announcer(who, what, kernels, stream).start()
    try:
        yield a
    finally:
        a.done()
