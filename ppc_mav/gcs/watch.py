"""``ppc-mav watch``: the funnel live in a terminal, from the vehicle's ground link.

Reads what the vehicle already streams (docs/sitl.md): ``DEBUG_FLOAT_ARRAY``
``PPC`` (layout :data:`ppc_mav.autopilot.telemetry.INTERNALS`, 50 Hz by
default) for the error, its prescribed bounds, z1, the observer estimate and
the inputs; ``HEARTBEAT`` for mode, armed state and system status (CRITICAL
while a failsafe holds); ``STATUSTEXT`` for what happened. Per axis a
scrolling chart of the error e = y - yd (``*``) between its bounds chi_lower
and chi_upper (``-``) over the last ``--window`` seconds, with the margin
1 - |z1|, the observer estimate, and whether the input is at its bound.

The screen is drawn with rich (the ``watch`` extra: ``pip install
ppc-mav[watch]``). :class:`WatchState` (messages in) and :func:`render`
(text out) hold no I/O; :func:`run` is the loop around them.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from dataclasses import dataclass, field

from ppc_mav.autopilot import modes
from ppc_mav.autopilot.telemetry import INTERNALS

AXES = ("roll", "pitch", "yaw")
_STATES = {
    0: "UNINIT",
    1: "BOOT",
    2: "CALIBRATING",
    3: "STANDBY",
    4: "ACTIVE",
    5: "CRITICAL",
    6: "EMERGENCY",
    7: "POWEROFF",
    8: "TERMINATION",
}
ARMED_FLAG = 128  #: MAV_MODE_FLAG_SAFETY_ARMED
_WATCHED = ("HEARTBEAT", "DEBUG_FLOAT_ARRAY", "STATUSTEXT", "NAMED_VALUE_FLOAT")


@dataclass
class Sample:
    t: float
    row: tuple[float, ...]

    def get(self, key: str, axis: int) -> float:
        return self.row[INTERNALS[key][0] + axis]


@dataclass
class WatchState:
    """What the screen shows, updated message by message (``feed``)."""

    window_s: float = 10.0
    samples: deque = field(default_factory=lambda: deque(maxlen=5000))
    armed: bool = False
    mode: str = "-"
    system_status: str = "-"
    heartbeats: int = 0
    texts: deque = field(default_factory=lambda: deque(maxlen=4))
    last_failsafe: str | None = None
    u_bound: float | None = None
    sat_fraction: float | None = None

    def feed(self, m) -> None:
        kind = m.get_type()
        if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.heartbeats += 1
            self.armed = bool(m.base_mode & ARMED_FLAG)
            self.mode = modes.name(m.custom_mode)
            self.system_status = _STATES.get(m.system_status, str(m.system_status))
        elif kind == "DEBUG_FLOAT_ARRAY" and m.name == "PPC" and m.get_srcComponent() == 1:
            t = m.time_usec * 1e-6
            if self.samples and t <= self.samples[-1].t:
                if t < self.samples[-1].t - 1.0:
                    self.samples.clear()  # the vehicle restarted its clock
                else:
                    return
            self.samples.append(Sample(t, tuple(m.data)))
            while self.samples and self.samples[0].t < t - self.window_s:
                self.samples.popleft()
        elif kind == "STATUSTEXT":
            text = m.text.rstrip("\0")
            self.texts.append(text)
            if text.lower().startswith("failsafe"):
                self.last_failsafe = text
        elif kind == "NAMED_VALUE_FLOAT" and m.name == "PPC_SAT":
            self.sat_fraction = float(m.value)

    @property
    def failsafe(self) -> bool:
        return self.system_status in ("CRITICAL", "EMERGENCY")


def _finite(x: float) -> bool:
    return x is not None and math.isfinite(x)


def chart(samples, axis: int, width: int, height: int) -> list[str]:
    """The error of ``axis`` (``*``) and its bounds (``-``) as ``height`` rows of ``width`` columns, deg.

    Columns are equal slices of the samples' time span, the newest on the
    right; rows span the widest bound in view, so the funnel's shape shows.
    """
    rows = [[" "] * width for _ in range(height)]
    pts = [s for s in samples if _finite(s.get("chi_lower", axis))]
    if not pts:
        return ["".join(r) for r in rows]
    t0, t1 = pts[0].t, pts[-1].t
    span = max(t1 - t0, 1e-9)
    lo = min(s.get("chi_lower", axis) for s in pts)
    hi = max(s.get("chi_upper", axis) for s in pts)
    errs = [s.get("e", axis) for s in pts]
    lo, hi = min(lo, min(errs)), max(hi, max(errs))
    pad = 0.05 * (hi - lo) or 1e-6
    lo, hi = lo - pad, hi + pad

    def row_of(v):
        return min(height - 1, max(0, round((hi - v) / (hi - lo) * (height - 1))))

    for s in pts:
        c = min(width - 1, int((s.t - t0) / span * (width - 1)))
        rows[row_of(s.get("chi_upper", axis))][c] = "-"
        rows[row_of(s.get("chi_lower", axis))][c] = "-"
    for s in pts:
        c = min(width - 1, int((s.t - t0) / span * (width - 1)))
        rows[row_of(s.get("e", axis))][c] = "*"
    return ["".join(r) for r in rows]


def _deg(x: float) -> str:
    return f"{math.degrees(x):+8.3f}" if _finite(x) else "       -"


def render(state: WatchState, width: int = 100, height: int = 50):
    """The whole screen as a rich renderable, its charts sized to fit ``height`` rows."""
    from rich.console import Group
    from rich.panel import Panel
    from rich.table import Table
    from rich.text import Text

    armed = Text("ARMED", style="bold red") if state.armed else Text("DISARMED", style="green")
    head = Text.assemble(
        "mode ",
        (state.mode, "bold"),
        "  ",
        armed,
        "  status ",
        (state.system_status, "bold red" if state.failsafe else "bold"),
        f"  heartbeats {state.heartbeats}",
    )
    if state.failsafe:
        head.append("  FAILSAFE", style="bold white on red")
    parts = [head]
    if state.last_failsafe:
        parts.append(Text(f"last: {state.last_failsafe}", style="red"))
    last = state.samples[-1] if state.samples else None
    if last is None or not _finite(last.get("chi_lower", 0)):
        parts.append(
            Text(
                "no PPC flight in view: waiting for DEBUG_FLOAT_ARRAY 'PPC' with finite bounds (armed, PPC law active)",
                style="yellow",
            )
        )
    else:
        table = Table(box=None, pad_edge=False)
        for col in ("axis", "e [deg]", "lower", "upper", "margin", "obs est", "u", "at bound"):
            table.add_column(col, justify="right")
        for j, name in enumerate(AXES):
            z1 = last.get("z1", j)
            margin = 1.0 - abs(z1) if _finite(z1) else math.nan
            mstyle = "red" if margin < 0.1 else ("yellow" if margin < 0.3 else "green")
            u, v = last.get("u", j), last.get("v", j)
            at_bound = "yes" if (_finite(u) and _finite(v) and abs(v) > abs(u) + 1e-9) else "no"
            table.add_row(
                name,
                _deg(last.get("e", j)),
                _deg(last.get("chi_lower", j)),
                _deg(last.get("chi_upper", j)),
                Text(f"{margin:.3f}", style=mstyle),
                f"{last.get('delta_hat', j):+.4g}",
                f"{u:+.4g}",
                at_bound,
            )
        parts.append(table)
        sat = "-" if state.sat_fraction is None else f"{100 * state.sat_fraction:.0f}%"
        parts.append(
            Text(
                f"t = {last.t:.2f} s   min margin {min(1 - abs(last.get('z1', j)) for j in range(3)):.3f}"
                f"   channels at the bound {sat}"
            )
        )
        cw = max(20, width - 14)
        # header, table and footer take about 13 rows; each chart 2 rows of frame
        chart_rows = max(3, min(9, (height - 13) // 3 - 2))
        for j, name in enumerate(AXES):
            rows = chart(state.samples, j, cw, chart_rows)
            parts.append(
                Panel(
                    "\n".join(rows),
                    title=f"{name}: e (*) within chi_lower..chi_upper (-), last {state.window_s:g} s",
                    title_align="left",
                    width=cw + 4,
                    padding=(0, 1),
                )
            )
    if state.texts:
        parts.append(Text("\n".join(f"> {t}" for t in state.texts), style="dim"))
    return Group(*parts)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "watch",
        help="live view of the funnel, margin, observer, saturation and mode (terminal UI)",
        description="Watch a flying vehicle from its ground link: per axis the error against its "
        "prescribed bounds, the margin, observer estimate, saturation, mode, armed state "
        "and failsafes. Needs the 'watch' extra (rich).",
    )
    p.add_argument("--url", help="pymavlink URL to listen on (default: udpin:0.0.0.0:14550+N)")
    p.add_argument("--instance", type=int, help="vehicle instance N (ground port 14550+N)")
    p.add_argument("--window", type=float, default=10.0, help="seconds of history in the charts (default 10)")
    p.add_argument("--seconds", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the vehicle's heartbeat")
    p.set_defaults(func=main)


def main(args) -> int:
    try:
        from rich.console import Console
        from rich.live import Live
    except ImportError:
        print("ppc-mav watch: needs rich: pip install 'ppc-mav[watch]'", file=sys.stderr)
        return 1
    from .client import GcsError, Vehicle, default_url

    if args.url and args.instance is not None:
        print("ppc-mav watch: give --url or --instance, not both", file=sys.stderr)
        return 2
    url = args.url or default_url(args.instance)
    console = Console()
    state = WatchState(window_s=args.window)
    console.print(f"waiting for a vehicle on {url} ...")
    try:
        v = Vehicle.connect(url, args.timeout)
    except GcsError as exc:
        print(f"ppc-mav watch: {exc}", file=sys.stderr)
        return 1
    state.feed(v.heartbeat)
    end = math.inf if args.seconds is None else time.monotonic() + args.seconds
    try:
        with (
            v,
            Live(
                render(state, console.width, console.height), console=console, screen=True, auto_refresh=False
            ) as live,
        ):
            next_draw = 0.0
            while time.monotonic() < end:
                m = v.wait_for(_WATCHED, timeout_s=0.05)
                if m is not None:
                    state.feed(m)
                now = time.monotonic()
                if now >= next_draw:
                    next_draw = now + 0.1
                    live.update(render(state, console.width, console.height), refresh=True)
    except KeyboardInterrupt:
        pass
    return 0
