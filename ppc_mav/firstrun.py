"""First-use compiles, said out loud.

numba compiles a kernel the first time a process calls it and keeps the
machine code in its cache (``__pycache__`` beside the source, or
``NUMBA_CACHE_DIR``); later runs load it in a fraction of a second. A
process that flies in lockstep or answers a ground station must do this
before it starts (``ppc_mav.autopilot.process``, ``sitl.server``), and a
user waiting for it should be told why nothing moves: :func:`compiling`
prints one line when the work takes longer than a cache load does.

The estimates are wall seconds of a cold compile on a 2-core machine,
measured with ``scripts/first_run_times.py`` (they only set the user's
expectation; nothing waits on them).
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time

#: seconds of work after which it is a compile, not a cache load (a load takes 0.05-0.3 s)
SAY_AFTER_S = 1.0

#: cold-compile estimates, s, 2 cores (scripts/first_run_times.py)
ESTIMATE_S = {
    "controller": 20,
    "rig physics": 10,
    "offline engine": 60,
}


@contextlib.contextmanager
def compiling(who: str, what: str, stream=None):
    """Run the block; if it takes longer than :data:`SAY_AFTER_S`, print
    ``"<who>: compiling the <what>, first run only: about N s"`` once (to
    stderr unless ``stream``), and when it ends how long it took."""
    out = stream if stream is not None else sys.stderr
    said = threading.Event()
    line = f"{who}: compiling the {what}, first run only: about {ESTIMATE_S.get(what, 30)} s"

    def say():
        said.set()
        print(line, file=out, flush=True)

    timer = threading.Timer(SAY_AFTER_S, say)
    timer.daemon = True
    t0 = time.monotonic()
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        if said.is_set():
            print(f"{who}: {what} compiled in {time.monotonic() - t0:.0f} s (cached for the next runs)",
                  file=out, flush=True)
