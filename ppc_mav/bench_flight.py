"""A benchmark flight's processes: autopilots first, the SITL once they listen.

Both the pair bench and the swarm bench fly real processes, as the launcher
does. A lockstep SITL waits for its autopilot without end (PX4's simulator
does too), so a flight whose autopilot never started or died would otherwise
hang the benchmark until some outer timeout with nothing said. Here the SITL
starts only once every autopilot has printed that it listens, and the flight
ends early, with what every process printed, when an autopilot exits first or
the SITL runs past its allowance.
"""

from __future__ import annotations

import contextlib
import subprocess
import tempfile
import time

READY = "autopilot sysid"  #: the line an autopilot prints once its ports are bound (Autopilot.describe)
READY_S = 180.0  #: an autopilot compiles (first run only) and binds its ports within this long


class FlightError(RuntimeError):
    """A benchmark flight that did not run: why, and what its processes printed."""


def free_instance(config: str, instance: int, count: int = 1) -> int:
    """The first instance from ``instance`` on whose ``count`` vehicles' ports are all free
    (a pair or another bench may hold the wanted ones), as ``ppc-mav sitl`` checks them."""
    from .config import load_scenario
    from .ports import free_instance as first_free
    from .ports import pair_ports

    ap = load_scenario(config).autopilot
    found = first_free(lambda i: pair_ports(ap.for_instance(i)), instance, count)
    if found is None:
        raise FlightError(f"no free UDP ports for {count} vehicle(s) at instances {instance} to {instance + 63}")
    return found


def _text(f, n: int | None = None) -> str:
    f.seek(0)
    text = f.read()
    return text if n is None else text[-n:]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _watch(aps: list[subprocess.Popen], done, within_s: float, exited: str, late: str) -> str | None:
    """Wait until ``done()``; why not (an autopilot exited ``exited``, or ``late`` after ``within_s``), or None."""
    deadline = time.monotonic() + within_s
    while not done():
        if any(ap.poll() is not None for ap in aps):
            return f"an autopilot exited {exited}"
        if time.monotonic() > deadline:
            return late
        time.sleep(0.05)
    return None


def fly(autopilots: list[list[str]], sim: list[str], allowance_s: float, what: str) -> tuple[str, str]:
    """Run the ``autopilots`` commands, then ``sim`` to its end; return (the
    SITL's output, the autopilots' error output). Raise :class:`FlightError`
    naming ``what`` when an autopilot is not listening within
    :data:`READY_S`, exits while the SITL runs, or the SITL runs longer than
    ``allowance_s``."""
    with contextlib.ExitStack() as files:
        outs = [
            (files.enter_context(tempfile.TemporaryFile("w+")), files.enter_context(tempfile.TemporaryFile("w+")))
            for _ in autopilots
        ]
        sim_out = files.enter_context(tempfile.TemporaryFile("w+"))
        aps = [
            subprocess.Popen(cmd, stdout=out, stderr=err, text=True)
            for cmd, (out, err) in zip(autopilots, outs, strict=True)
        ]
        proc, failure = None, None
        try:
            failure = _watch(
                aps,
                lambda: all(READY in _text(out) for out, _ in outs),
                READY_S,
                "before it was listening",
                f"an autopilot was not listening after {READY_S:.0f} s",
            )
            if failure is None:
                proc = subprocess.Popen(sim, stdout=sim_out, stderr=subprocess.STDOUT, text=True)
                failure = _watch(
                    aps,
                    lambda: proc.poll() is not None,
                    allowance_s,
                    "while the SITL ran",
                    f"the SITL ran past its allowance of {allowance_s:.0f} s",
                )
                if failure is None and proc.returncode != 0:
                    failure = f"the SITL exited with code {proc.returncode}"
        finally:
            if proc is not None:
                _stop(proc)
            for ap in aps:
                _stop(ap)
        sim_text = _text(sim_out)
        ap_text = "".join(_text(err) for _, err in outs)
    if failure is not None:
        raise FlightError(f"{what} did not run: {failure}\nsitl: {sim_text[-1500:]}\nautopilot: {ap_text[-1500:]}")
    return sim_text, ap_text
