"""Attitude setpoint streams for ``ppc-mav gcs fly`` and ``hold``: pure functions of time.

A stream answers ``at(t_s) -> Setpoint``: the attitude (3-2-1 Euler angles,
rad, MAVLink's ATTITUDE convention) and the collective thrust (normalised
[0, 1], or None to leave it to the vehicle's hover thrust) to command ``t_s``
seconds after the stream started. ``t_s`` counts from the switch to OFFBOARD;
the second of setpoints streamed before the switch (PX4's rule) is ``at(0)``.

Degrees appear only in the CSV file format, whose columns say so; everything
else here is radians. Nothing here touches a socket or a clock, so the
streams are tested as plain functions.

Streams:

* :func:`paper` -- Sec. 5's reference y_d = [0.25 sin t, 0.25 sin t,
  sin t + 0.5 sin(10 t / 7)] rad (:func:`ppc_mav.trajectories.paper_reference`).
* :class:`Step` -- ``before`` until ``t0_s``, then a held attitude.
* :func:`sine` -- one sine per axis, amplitude (rad) and frequency (Hz) each.
* :class:`Table` / :func:`load_csv` -- a table of attitudes, linearly interpolated.
"""

from __future__ import annotations

import csv
import math
from bisect import bisect_right
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from ppc_mav.trajectories import SumOfSines, paper_reference

#: the CSV header, in order; ``thrust`` is optional
CSV_COLUMNS = ("t_s", "roll_deg", "pitch_deg", "yaw_deg")
CSV_THRUST = "thrust"


@dataclass(frozen=True)
class Setpoint:
    """One attitude setpoint: Euler angles in rad, thrust normalised or None."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust: float | None = None

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        return self.roll_rad, self.pitch_rad, self.yaw_rad


class Stream(Protocol):
    #: seconds the stream has something to say (the CSV's last time); None: unbounded
    duration_s: float | None

    def at(self, t_s: float) -> Setpoint: ...


def _check_thrust(thrust: float | None) -> None:
    if thrust is not None and not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
        raise ValueError(f"thrust must be in [0, 1] (normalised collective), got {thrust!r}")


def _check_angles(name: str, values) -> None:
    if len(values) != 3:
        raise ValueError(f"{name}: needs 3 values (roll, pitch, yaw), got {len(values)}")
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name}: must be finite, got {v!r}")


@dataclass(frozen=True)
class ReferenceStream:
    """Any 3-channel reference of :mod:`ppc_mav.trajectories` (rad) as a stream."""

    reference: object = field(metadata={"doc": "has width == 3 and derivatives(t, order)"})
    thrust: float | None = None
    duration_s: float | None = None

    def __post_init__(self):
        if getattr(self.reference, "width", None) != 3:
            raise ValueError("reference: needs 3 channels (roll, pitch, yaw)")
        _check_thrust(self.thrust)

    def at(self, t_s: float) -> Setpoint:
        roll, pitch, yaw = (float(v) for v in self.reference.derivatives(t_s, 0)[0])
        return Setpoint(roll, pitch, yaw, self.thrust)


def paper(thrust: float | None = None) -> ReferenceStream:
    """The paper's Sec. 5 reference, from t = 0."""
    return ReferenceStream(paper_reference(), thrust)


def sine(amplitude_rad, frequency_hz, thrust: float | None = None, offset_rad=(0.0, 0.0, 0.0)) -> ReferenceStream:
    """y_j(t) = c_j + a_j sin(2 pi f_j t) per axis j = roll, pitch, yaw.

    Args:
        amplitude_rad: (3,) amplitudes a_j, rad.
        frequency_hz: (3,) frequencies f_j, Hz (cycles per second, not rad/s).
        offset_rad: (3,) centres c_j, rad (the CLI centres yaw on the current heading).
    """
    a = tuple(float(v) for v in amplitude_rad)
    f = tuple(float(v) for v in frequency_hz)
    c = tuple(float(v) for v in offset_rad)
    _check_angles("amplitude_rad", a)
    _check_angles("frequency_hz", f)
    _check_angles("offset_rad", c)
    if any(v < 0.0 for v in f):
        raise ValueError(f"frequency_hz: must be >= 0, got {f}")
    ref = SumOfSines(amplitude=tuple((v,) for v in a), frequency_rad_s=tuple((2.0 * math.pi * v,) for v in f), offset=c)
    return ReferenceStream(ref, thrust)


@dataclass(frozen=True)
class Step:
    """``before`` (rad) for t < t0_s, then ``value`` (rad) held."""

    value: tuple[float, float, float] = field(metadata={"doc": "roll, pitch, yaw after the step, rad"})
    t0_s: float = field(default=0.0, metadata={"doc": "time of the step, s after the stream starts"})
    before: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), metadata={"doc": "rad, before t0_s"})
    thrust: float | None = None
    duration_s: float | None = None

    def __post_init__(self):
        _check_angles("value", self.value)
        _check_angles("before", self.before)
        if not (math.isfinite(self.t0_s) and self.t0_s >= 0.0):
            raise ValueError(f"t0_s: must be finite and >= 0, got {self.t0_s!r}")
        _check_thrust(self.thrust)

    def at(self, t_s: float) -> Setpoint:
        return Setpoint(*(self.value if t_s >= self.t0_s else self.before), self.thrust)


class TrajectoryFileError(ValueError):
    """A malformed trajectory file; ``line`` is 1-based (0: the file as a whole)."""

    def __init__(self, path, line: int, reason: str):
        self.path, self.line, self.reason = str(path), line, reason
        super().__init__(f"{self.path}:{line}: {reason}" if line else f"{self.path}: {reason}")


@dataclass(frozen=True)
class Table:
    """Attitudes at increasing times, linearly interpolated; held beyond both ends.

    Angles interpolate as the numbers given, so a yaw across +-180 deg is
    written unwrapped (170, 190, not 170, -170); the vehicle unwraps its yaw
    setpoint against its own state anyway.
    """

    t_s: np.ndarray = field(metadata={"doc": "(n,) strictly increasing, s"})
    euler_rad: np.ndarray = field(metadata={"doc": "(n, 3) roll, pitch, yaw, rad"})
    thrust: np.ndarray | None = field(default=None, metadata={"doc": "(n,) normalised, or None"})

    def __post_init__(self):
        t = np.asarray(self.t_s, dtype=float)
        e = np.asarray(self.euler_rad, dtype=float)
        if t.ndim != 1 or len(t) < 1 or e.shape != (len(t), 3):
            raise ValueError(f"t_s (n,) and euler_rad (n, 3) with n >= 1, got {t.shape} and {e.shape}")
        if np.any(np.diff(t) <= 0.0):
            raise ValueError("t_s: must be strictly increasing")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "euler_rad", e)
        if self.thrust is not None:
            object.__setattr__(self, "thrust", np.asarray(self.thrust, dtype=float))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    def at(self, t_s: float) -> Setpoint:
        t = self.t_s
        if t_s <= t[0] or len(t) == 1:
            i, w = 0, 0.0
        elif t_s >= t[-1]:
            i, w = len(t) - 2, 1.0
        else:
            i = bisect_right(t, t_s) - 1
            w = (t_s - t[i]) / (t[i + 1] - t[i])
        j = min(i + 1, len(t) - 1)
        lerp = lambda a: float((1.0 - w) * a[i] + w * a[j])
        e = self.euler_rad
        thrust = None if self.thrust is None else lerp(self.thrust)
        return Setpoint(lerp(e[:, 0]), lerp(e[:, 1]), lerp(e[:, 2]), thrust)


def parse_csv(text: str, path="<text>") -> Table:
    """A :class:`Table` from CSV text with the header ``t_s,roll_deg,pitch_deg,yaw_deg[,thrust]``.

    Blank lines and lines starting with ``#`` are skipped. Times must be
    finite, >= 0 and strictly increasing; angles finite (deg); thrust in
    [0, 1]. Any other content raises :class:`TrajectoryFileError` naming
    the line.
    """
    rows = csv.reader(text.splitlines())
    header = None
    times, angles, thrusts = [], [], []
    for fields in rows:
        line = rows.line_num
        if not fields or not "".join(fields).strip() or fields[0].lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in fields]
        if header is None:
            header = tuple(cells)
            if header not in (CSV_COLUMNS, CSV_COLUMNS + (CSV_THRUST,)):
                raise TrajectoryFileError(
                    path, line, f"header must be {','.join(CSV_COLUMNS)}[,{CSV_THRUST}], got {','.join(cells)}"
                )
            continue
        if len(cells) != len(header):
            raise TrajectoryFileError(path, line, f"{len(cells)} columns, the header has {len(header)}")
        values = []
        for name, cell in zip(header, cells):
            try:
                v = float(cell)
            except ValueError:
                raise TrajectoryFileError(path, line, f"{name}: {cell!r} is not a number") from None
            if not math.isfinite(v):
                raise TrajectoryFileError(path, line, f"{name}: {cell!r} is not finite")
            values.append(v)
        t = values[0]
        if t < 0.0:
            raise TrajectoryFileError(path, line, f"t_s: {t:g} is negative")
        if times and t <= times[-1]:
            raise TrajectoryFileError(path, line, f"t_s: {t:g} does not increase (previous {times[-1]:g})")
        if len(values) == 5 and not 0.0 <= values[4] <= 1.0:
            raise TrajectoryFileError(path, line, f"thrust: {values[4]:g} outside [0, 1]")
        times.append(t)
        angles.append([math.radians(v) for v in values[1:4]])
        if len(values) == 5:
            thrusts.append(values[4])
    if header is None:
        raise TrajectoryFileError(path, 0, f"empty: needs the header {','.join(CSV_COLUMNS)}[,{CSV_THRUST}]")
    if not times:
        raise TrajectoryFileError(path, 0, "no rows after the header")
    return Table(np.array(times), np.array(angles), np.array(thrusts) if thrusts else None)


def load_csv(path) -> Table:
    """:func:`parse_csv` of a file; an unreadable file is a :class:`TrajectoryFileError` too."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryFileError(
            path, 0, f"cannot read: {exc.strerror if isinstance(exc, OSError) else exc}"
        ) from None
    return parse_csv(text, path)


@dataclass(frozen=True)
class WithThrust:
    """``stream`` with its thrust replaced where it has none (a CSV without a thrust column)."""

    stream: object
    thrust: float | None

    def __post_init__(self):
        _check_thrust(self.thrust)

    @property
    def duration_s(self):
        return self.stream.duration_s

    def at(self, t_s: float) -> Setpoint:
        sp = self.stream.at(t_s)
        return sp if sp.thrust is not None else Setpoint(*sp.euler_rad, self.thrust)
