"""First-use compiles, said out loud.

numba compiles a kernel the first time a process calls it and keeps the
machine code in its cache (``__pycache__`` beside the source, or
``NUMBA_CACHE_DIR``); later runs load it in a fraction of a second. A
process that flies in lockstep or answers a ground station must do this
before it starts (``ppc_mav.autopilot.process``, ``sitl.server``), and a
user waiting for it should be told why nothing moves: :func:`compiling`
prints one line when the work takes longer than a cache load does.

The estimates are wall seconds of a cold compile, measured:
``python scripts/first_run_times.py --estimates`` runs the README's commands
with an empty cache, reads back the "compiled in N s" lines their processes
print (:func:`compile_times`) and writes the longest of each kind into
``first_compile.json`` beside this module, with the machine they came from.
They only set the user's expectation; nothing waits on them.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import sys
import threading
import time
from pathlib import Path

#: seconds of work after which it is a compile, not a cache load, when the cache cannot be looked at
SAY_AFTER_S = 1.0
#: a cached kernel that takes this long is being compiled again (a load takes 0.1-3 s on a busy machine)
STALE_AFTER_S = 8.0

#: the measured cold-compile seconds of each kind (see the module docstring)
ESTIMATES_FILE = Path(__file__).with_name("first_compile.json")
#: the estimate of a kind the file does not hold, s
UNKNOWN_ESTIMATE_S = 30

#: the line :meth:`Announcer.done` prints after a compile; :func:`compile_times` reads it back
DONE_LINE = "{who}: {what} compiled in {seconds:.0f} s (cached for the next runs)"
_DONE = re.compile(r"^[^:\n]+: (?P<what>[^\n]+?) compiled in (?P<s>\d+) s \(cached for the next runs\)$", re.M)


def compile_times(text: str) -> dict[str, int]:
    """The compile seconds of each kind (``"controller"``, ...) in ``text``,
    the output of processes that print :data:`DONE_LINE`; the longest where
    a kind compiled more than once."""
    out: dict[str, int] = {}
    for m in _DONE.finditer(text):
        out[m["what"]] = max(out.get(m["what"], 0), int(m["s"]))
    return out


def estimate_s(what: str) -> int:
    """Seconds a cold compile of ``what`` takes, as last measured (``UNKNOWN_ESTIMATE_S`` if never)."""
    try:
        seconds = json.loads(ESTIMATES_FILE.read_text())["seconds"]
    except (OSError, ValueError, KeyError, TypeError):
        return UNKNOWN_ESTIMATE_S
    value = seconds.get(what) if isinstance(seconds, dict) else None
    return max(1, int(value)) if isinstance(value, (int, float)) else UNKNOWN_ESTIMATE_S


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
            f"{self.who}: compiling the {self.what}, first run only: about {estimate_s(self.what)} s",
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
                DONE_LINE.format(who=self.who, what=self.what, seconds=time.monotonic() - self.t0),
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
