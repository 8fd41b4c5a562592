"""What a flight log says was flown: modes, failsafes and fallbacks.

A flight's metrics judge the controller against its funnel; they cannot tell
whether the vehicle flew the mode it was meant to. This module reads the
vehicle's own account from the .tlog (pymavlink's tlog reader, as
:mod:`ppc_mav.analysis.from_log`):

- modes: each change of (armed, PX4 mode) in the autopilot's HEARTBEAT
  (component 1; ``custom_mode`` decoded as :mod:`ppc_mav.autopilot.modes`);
- failsafes: the vehicle's STATUSTEXTs that start with "Failsafe" or say a
  link was lost (SITL link, ground station, offboard setpoints);
- fallbacks: "PPC fault: ...; baseline engaged" (or "Controller fault: ..." for a
  user's law), the law handing over to the baseline controller;
- other errors: any further STATUSTEXT of severity CRITICAL or worse.

Each event carries the simulation time of the vehicle's last timed message
before it (``time_usec`` / ``time_boot_ms``, s), or None before the first.
:func:`check_flew` turns the account into the one line a demo fails with.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from pymavlink import mavutil

from ..autopilot import modes

M = mavutil.mavlink
AUTOPILOT_COMPONENT = 1
ARMED_FLAG = M.MAV_MODE_FLAG_SAFETY_ARMED

#: what a log's errors are measured against (the PPC internals' yd), said wherever they are printed
REFERENCE_NOTE = (
    "errors e = attitude - yd, yd the reference the law tracked (the vehicle's filtered setpoint "
    "in OFFBOARD and HOLD and, on the quadrotor, the position loop's in its modes; the scenario's "
    "reference in AUTO.MISSION without a mission uploaded), not the raw setpoint stream"
)


@dataclass(frozen=True)
class Event:
    t_s: float | None  #: simulation time (s) of the vehicle's last timed message before it
    text: str

    def __str__(self) -> str:
        at = "before the first state" if self.t_s is None else f"t = {self.t_s:.2f} s"
        return f"{at}: {self.text}"


@dataclass
class FlightEvents:
    """The vehicle's account of a flight, in log order."""

    modes: list[tuple[float | None, bool, str]] = field(default_factory=list)  #: (t_s, armed, mode) per change
    failsafes: list[Event] = field(default_factory=list)
    fallbacks: list[Event] = field(default_factory=list)
    errors: list[Event] = field(default_factory=list)

    def modes_flown(self) -> list[str]:
        """The modes flown while armed, in order, each run of one mode once."""
        out: list[str] = []
        for k, (t, armed, mode) in enumerate(self.modes):
            later = self.modes[k + 1][0] if k + 1 < len(self.modes) else "end"
            if t is None and later is None:
                continue  # left before the first state (autostart arms, then switches): not flown
            if armed and (not out or out[-1] != mode):
                out.append(mode)
        return out

    def lines(self) -> list[str]:
        """The account for a person: modes flown, then every failsafe, fallback and error."""
        flown = self.modes_flown()
        out = [f"modes flown (armed): {' -> '.join(flown) if flown else 'none (never armed)'}"]
        for label, events in (("failsafe", self.failsafes), ("fallback", self.fallbacks), ("error", self.errors)):
            out += [f"{label}: {e}" for e in events]
        if not (self.failsafes or self.fallbacks or self.errors):
            out.append("failsafes and fallbacks: none")
        return out

    def as_dict(self) -> dict:
        return {
            "modes_flown": self.modes_flown(),
            "mode_changes": [{"t_s": t, "armed": a, "mode": m} for t, a, m in self.modes],
            "failsafes": [{"t_s": e.t_s, "text": e.text} for e in self.failsafes],
            "fallbacks": [{"t_s": e.t_s, "text": e.text} for e in self.fallbacks],
            "errors": [{"t_s": e.t_s, "text": e.text} for e in self.errors],
        }


def classify(text: str, severity: int) -> str | None:
    """ "failsafe", "fallback", "error" or None (an ordinary message) for one STATUSTEXT."""
    low = text.lower()
    if low.startswith("failsafe") or " lost" in low:
        return "failsafe"
    if low.startswith(("ppc fault", "controller fault")) or "baseline engaged" in low:
        return "fallback"
    if severity <= M.MAV_SEVERITY_CRITICAL:
        return "error"
    return None


def autopilot_messages(path: str | Path):
    """The messages the autopilot component sent, in the tlog at ``path``, in
    order; a garbled record ends them there (as ``read_log`` stops at one)."""
    conn = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    try:
        while True:
            try:
                m = conn.recv_match()
            except Exception:  # noqa: BLE001  (a garbled record: the account stops there)
                return
            if m is None:
                return
            if m.get_srcComponent() == AUTOPILOT_COMPONENT:
                yield m
    finally:
        conn.close()


def read_events(path: str | Path) -> FlightEvents:
    """The modes, failsafes and fallbacks in the tlog at ``path`` (see the module docstring)."""
    ev = FlightEvents()
    t = None
    last = None
    for m in autopilot_messages(path):
        kind = m.get_type()
        if kind == "DEBUG_FLOAT_ARRAY":
            t = m.time_usec * 1e-6
        elif kind == "ATTITUDE":
            t = m.time_boot_ms * 1e-3
        elif kind == "HEARTBEAT" and m.autopilot != M.MAV_AUTOPILOT_INVALID:
            now = (bool(m.base_mode & ARMED_FLAG), modes.name(int(m.custom_mode)))
            if now != last:
                ev.modes.append((t, *now))
                last = now
        elif kind == "STATUSTEXT":
            what = classify(m.text, int(m.severity))
            if what is not None:
                getattr(ev, what + "s").append(Event(t, m.text))
    return ev


def check_flew(ev: FlightEvents, mode: str | list[str]) -> str | None:
    """None when the flight flew ``mode`` from arming to the end (or, given a
    list, those modes in that order) with no failsafe, fallback or error;
    otherwise one line saying what it flew instead."""
    flown = ev.modes_flown()
    wanted = [mode] if isinstance(mode, str) else list(mode)
    problems = []
    if flown != wanted:
        claim = f"{mode} throughout" if isinstance(mode, str) else " -> ".join(wanted)
        problems.append(f"flew {' -> '.join(flown) if flown else 'nothing (never armed)'} instead of {claim}")
    problems += [f"failsafe at {e}" for e in ev.failsafes]
    problems += [f"fallback at {e}" for e in ev.fallbacks]
    problems += [f"error at {e}" for e in ev.errors]
    return "; ".join(problems) if problems else None
